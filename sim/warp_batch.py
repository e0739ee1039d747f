"""The same trials as one MuJoCo Warp batch (`mujoco-warp`, optional: `pip install -e ".[gpu]"`).

Design (docs/gpu.md): every trial is a world of one `mjw.Data(nworld=B)`. The trials are
prepared exactly as for `mujoco.rollout` (sim/rollout.py `prepare_trial`: a model copy with the
trial's hand orientation, friction and mass, its initial state, its per-step controls), then:
- the model fields that differ between trials (found by comparing the prepared copies, so the
  derived constants `mj_setConst` computed on the host come along) become batched `mjw.Model`
  fields (leading dimension B, MJWarp's per-world model parameters);
- all worlds step together; each phase has one control (and applied force) per world; on a CUDA
  device each sampling chunk (5 or 25 steps) is one captured CUDA graph;
- at every sample the sensors (the same contact and frame sensors as the rollout), qpos and time
  are copied to the host, and `rollout.record_from_samples` + `outcome.classify` judge them.
MJWarp runs in float32 and has no autoreset (the scene's disable bit is cleared for it); a world
whose contact or constraint arrays overflowed is `unstable`.
"""
from __future__ import annotations

import copy
import dataclasses

import numpy as np

from opgrasp.errors import OpgraspError

from .outcome import classify
from .rollout import prepare_trial, record_from_samples, start_pose
from .scene import Scene


def _import():
    try:
        import mujoco_warp as mjw
        import warp as wp
    except ImportError as exc:
        raise OpgraspError("the Warp engine needs the [gpu] extra; pip install -e \".[gpu]\" "
                           "(mujoco-warp and warp-lang)") from exc
    return mjw, wp


def _batched_fields(mjw, models) -> dict:
    """{field: (B, ...) array} for the batchable mjw.Model fields whose values differ between trials."""
    out = {}
    specs = {f.name: f.type for f in dataclasses.fields(mjw.Model)}
    for name, spec in specs.items():
        shape = getattr(spec, "shape", ())
        if not shape or shape[0] != "*" or not hasattr(models[0], name):
            continue
        values = [np.asarray(getattr(m, name)) for m in models]
        if any(not np.array_equal(values[0], v) for v in values[1:]):
            out[name] = np.stack(values)
    return out


def run_trials_warp(scene: Scene, poses, *, friction=None, mass_scale=None, openings=None, device: str | None = None,
                    nconmax: int = 48, njmax: int = 192, progress=None) -> list[dict]:
    """Execute and classify trials like `rollout.run_trials`, as one Warp batch on `device`
    (None: Warp's default, a GPU when there is one). Returns `classify` dicts in order."""
    mjw, wp = _import()
    import mujoco
    poses = np.asarray(poses, dtype=float).reshape(-1, 4, 4)
    n = len(poses)
    friction = [None] * n if friction is None else np.asarray(friction, dtype=float)
    mass_scale = np.ones(n) if mass_scale is None else np.asarray(mass_scale, dtype=float)
    openings = [None] * n if openings is None else np.asarray(openings, dtype=float).reshape(n)
    obj_q = start_pose(scene)
    if obj_q is None:
        from .batch import unstable_result
        return [unstable_result("object diverged while settling on the table") for _ in range(n)]
    scratch = mujoco.MjData(scene.model)
    trials = [prepare_trial(scene, poses[i], friction[i], float(mass_scale[i]), scratch, obj_q, openings[i])
              for i in range(n)]
    host = copy.copy(trials[0].model)     # trial 0's values; the fields that differ are batched below
    host.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)   # unsupported; MJWarp never resets
    host.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_MIDPHASE)    # a CPU collider choice (scene.py)
    for t in trials:
        t.model.opt.disableflags = host.opt.disableflags
    fields = _batched_fields(mjw, [t.model for t in trials])
    with wp.ScopedDevice(device):
        m = mjw.put_model(host, batch_sizes={k: n for k in fields})
        for name, value in fields.items():
            arr = getattr(m, name)
            arr.assign(wp.array(value, dtype=arr.dtype, device=arr.device))
        if hasattr(m.opt, "contact_sensor_maxmatch"):
            m.opt.contact_sensor_maxmatch = max(int(m.opt.contact_sensor_maxmatch), 64)
        d = mjw.make_data(host, nworld=n, nconmax=nconmax, njmax=njmax)
        nq, nu = host.nq, host.nu
        state0 = np.array([t.state0 for t in trials])
        d.qpos.assign(state0[:, 1:1 + nq])
        d.qvel.assign(state0[:, 1 + nq:1 + nq + host.nv])
        d.act.assign(state0[:, 1 + nq + host.nv:1 + nq + host.nv + host.na])
        samples_t, samples_q, samples_s = [], [], []
        ends = trials[0].sample_ends
        ctrl = np.array([t.ctrl for t in trials])                     # (n, nstep, nu)
        force = None if trials[0].force is None else np.array([t.force for t in trials])
        xfrc = np.zeros((n, host.nbody, 6))
        cuda = wp.get_device().is_cuda
        graphs: dict = {}
        if cuda:   # load every kernel before the first graph capture, on a throwaway one-world Data
            mjw.step(m, mjw.make_data(host, nworld=1, nconmax=nconmax, njmax=njmax))

        def advance(steps):
            if not cuda:
                for _ in range(steps):
                    mjw.step(m, d)
                return
            if steps not in graphs:
                with wp.ScopedCapture() as cap:
                    for _ in range(steps):
                        mjw.step(m, d)
                graphs[steps] = cap.graph
            wp.capture_launch(graphs[steps])

        prev = 0
        for end, _phase in ends:
            d.ctrl.assign(ctrl[:, prev, :nu])          # constant within a phase, so within a chunk
            if force is not None:
                xfrc[:, scene.object_body, :3] = force[:, prev]
                d.xfrc_applied.assign(xfrc)
            advance(end - prev)
            samples_t.append(d.time.numpy().copy())
            samples_q.append(d.qpos.numpy().copy())
            samples_s.append(d.sensordata.numpy().copy())
            prev = end
        flags = getattr(d, "overflow", None)
        overflow = np.zeros(n, bool) if flags is None else np.asarray(flags.numpy()).reshape(-1)[:n] != 0
    phase = np.array([0] + [ph for _, ph in ends], dtype=np.int8)
    out = []
    table = scene.protocol == "table"
    for i, t in enumerate(trials):
        time = np.concatenate([[t.state0[0]], [s[i] for s in samples_t]])
        qpos = np.vstack([t.state0[None, 1:1 + nq], np.array([s[i] for s in samples_q])])
        sens = np.vstack([t.sens0[None], np.array([s[i] for s in samples_s])])
        rec = record_from_samples(scene, time, qpos, sens, phase, t.hand_rot, scene.object_com.copy(), table)
        if overflow[i] if overflow.size > 1 else overflow.any():
            rec = dataclasses.replace(rec, diverged=True, diverge_reason="MJWarp contact arrays overflowed")
        out.append(classify(rec, scene.physics))
    if progress:
        progress(n)
    return out


__all__ = ["run_trials_warp"]
