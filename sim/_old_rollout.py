"""Many trials of one object as threaded C++ rollouts (`mujoco.rollout`), no Python loop per step.

The same protocols as `trial.run_trial` (the per-step reference), written as open-loop control
sequences: every phase has a constant command, so a trial is a (nstep, ncontrol) array fixed in
advance. Trials of one object share one compiled scene; each trial gets a cheap copy of its model
(0.2 ms) because the hand orientation (`body_quat`), and under validation the friction and the
object's mass, are model parameters.

What `run_trial` reads from MjData after each chunk, rollout records per step: the state (qpos,
time) and contact sensors added to the scene here (pad/object, palm/object, hand/table counts;
the normals of hand/object contacts for the blocking test). Sensors are computed in the step's
forward pass, as `d.xpos` and `d.contact` are when `run_trial` samples them, so the recorded
samples are those of the reference at the same steps and `outcome.classify` judges them
unchanged. The hand and object poses that pass saw are the state one step earlier (the object's
free-joint qpos; the hand's slides turned by its fixed orientation), which rollout records too,
so they are read from there rather than from frame sensors (issue 12: the three frame sensors
cost 3 % of a mesh trial's CPU): validation builds its rollout scene without them
(`frame_sensors=False`); the Warp engine, which samples only after each chunk, reads them.

`float`: gravity is switched off while closing in the reference (`model.opt.gravity`), which no
rollout input can change per step; here gravity stays on and an applied force of +m g at the
object's centre of mass cancels it until the hold (the hand and pads are gravity-compensated, so
the object is the only body that feels it). Pulls are applied forces too (`xfrc_applied`).

Divergence: non-finite state or time that stops advancing marks a trial `unstable`, as in the
reference. Per-trial MuJoCo warning counters are not visible through rollout (they live in the
per-thread MjData); a warning that does not end in a non-finite state is missed here.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from .config import PhysicsConfig
from .outcome import classify
from .scene import GRAVITY, Scene, build_scene, set_pregrasp
from .trial import (APPROACH, CLOSE, HOLD, LIFT, PULL, SQUEEZE, START, TrialRecord, _quat_to_mat, perturb_model,
                    set_hand_orientation, settle)

_BLOCK_SLOTS = 8        # hand/object contact normals recorded per step (nearest first) for blocking
_FOUND = int(mujoco.mjtConDataField.mjCONDATA_FOUND)
_NORMAL = int(mujoco.mjtConDataField.mjCONDATA_NORMAL)
_MINDIST = 1            # contact sensor reduce="mindist"
_STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS
# Sensor layout (added in this order; each a slice of sensordata).
_SENSORS = (("pad_neg", 1), ("pad_pos", 1), ("palm", 1), ("hand_table", 1),
            ("block", _BLOCK_SLOTS * 4), ("hand_pos", 3), ("obj_pos", 3), ("obj_quat", 4))
_FRAMES = ("hand_pos", "obj_pos", "obj_quat")


def _add_sensors(spec: mujoco.MjSpec, frames: bool = True) -> None:
    obj, geom, body, sub = (mujoco.mjtObj.mjOBJ_BODY, mujoco.mjtObj.mjOBJ_GEOM, mujoco.mjtObj.mjOBJ_BODY,
                            mujoco.mjtObj.mjOBJ_XBODY)

    def contact(name, t1, n1, t2, n2, data, num=1, reduce=0):
        spec.add_sensor(name=f"rollout_{name}", type=mujoco.mjtSensor.mjSENS_CONTACT, objtype=t1, objname=n1,
                        reftype=t2, refname=n2, intprm=[data, reduce, num])
    # a pad is its body: the box and the contact points standing proud of its face (sim/scene.py)
    contact("pad_neg", body, "pad_neg", obj, "object", 1 << _FOUND)
    contact("pad_pos", body, "pad_pos", obj, "object", 1 << _FOUND)
    contact("palm", geom, "palm", obj, "object", 1 << _FOUND)
    contact("hand_table", sub, "hand", geom, "table", 1 << _FOUND)
    contact("block", sub, "hand", body, "object", (1 << _FOUND) | (1 << _NORMAL), _BLOCK_SLOTS, _MINDIST)
    if not frames:
        return
    xbody = mujoco.mjtObj.mjOBJ_XBODY   # the body frame (xpos, xquat), not its inertial frame
    for name, kind, target in (("hand_pos", mujoco.mjtSensor.mjSENS_FRAMEPOS, "hand"),
                               ("obj_pos", mujoco.mjtSensor.mjSENS_FRAMEPOS, "object"),
                               ("obj_quat", mujoco.mjtSensor.mjSENS_FRAMEQUAT, "object")):
        spec.add_sensor(name=f"rollout_{name}", type=kind, objtype=xbody, objname=target)


def _strip_table_sensor(spec: mujoco.MjSpec) -> None:
    """Without a table (float) the hand/table sensor has nothing to match: drop it."""
    for s in list(spec.sensors):
        if s.name == "rollout_hand_table":
            spec.delete(s)


def build_rollout_scene(obj, gripper, physics: PhysicsConfig | None = None, protocol: str = "table",
                        frame_sensors: bool = True) -> Scene:
    """`build_scene` plus the sensors a rollout records (the dynamics are the same model's);
    `frame_sensors`: also the hand and object poses as sensors, which the Warp engine reads and
    `run_trials` does not need (validation builds its rollout scene without them)."""
    def extend(spec):
        _add_sensors(spec, frame_sensors)
        if protocol != "table":
            _strip_table_sensor(spec)
    scene = build_scene(obj, gripper, physics, protocol, extend=extend)
    m = scene.model
    slices, adr = {}, 0
    for name, dim in _SENSORS:
        if (protocol != "table" and name == "hand_table") or (not frame_sensors and name in _FRAMES):
            continue
        sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, f"rollout_{name}")
        adr = int(m.sensor_adr[sid])
        slices[name] = slice(adr, adr + int(m.sensor_dim[sid]))
    scene.extra["rollout_sensors"] = slices
    return scene


def _schedule(scene: Scene, hand_rot: np.ndarray, table: bool, mass: float):
    """Phase ids per step (nstep,), controls (nstep, nu), object applied force (nstep, 3) or None,
    and the per-phase chunk size, mirroring `run_trial`'s phases and commands."""
    p, m = scene.physics, scene.model
    n_app, n_close, n_squeeze = p.steps(p.approach_distance / p.approach_speed), p.steps(p.close_time), \
        p.steps(p.squeeze_time)
    grip = scene.pad_close_target / p.close_time
    hand, pad = scene.hand_act, scene.pad_act
    phases = []     # (phase, steps, hand ctrl (3,), grip ctrl, object force (3,))
    zero = np.zeros(3)
    up = np.array([0.0, 0.0, -mass * GRAVITY[2]]) if not table else zero   # cancels gravity (float)
    if n_app:
        phases.append((APPROACH, n_app, np.array([0.0, 0.0, p.approach_distance / (n_app * p.timestep)]), 0.0, up))
    phases += [(CLOSE, n_close, zero, grip, up), (SQUEEZE, n_squeeze, zero, grip, up)]
    if table:
        n_lift = p.steps(p.lift_height / p.lift_speed)
        phases += [(LIFT, n_lift, hand_rot.T @ np.array([0.0, 0.0, p.lift_height / (n_lift * p.timestep)]), grip, zero),
                   (HOLD, p.steps(p.hold_time), zero, grip, zero)]
    else:
        weight = mass * abs(GRAVITY[2])
        phases.append((HOLD, p.steps(p.float_hold_time), zero, grip, zero))
        for direction in p.pull_directions:
            dvec = np.asarray(direction, dtype=float)
            phases.append((PULL, p.steps(p.pull_time), zero, grip, p.pull_factor * weight * dvec / np.linalg.norm(dvec)))
    nstep = sum(ph[1] for ph in phases)
    phase = np.empty(nstep, dtype=np.int8)
    ctrl = np.zeros((nstep, m.nu))
    force = np.zeros((nstep, 3))
    sample_ends, k = [], 0
    for pid, steps, hctrl, gctrl, f in phases:
        phase[k:k + steps] = pid
        ctrl[k:k + steps, hand] = hctrl
        ctrl[k:k + steps, pad] = gctrl
        force[k:k + steps] = f
        chunk = p.record_every if pid <= SQUEEZE else p.record_every_held
        ends = np.arange(k + chunk, k + steps, chunk).tolist() + [k + steps]
        sample_ends += [(e, pid) for e in ends]
        k += steps
    return phase, ctrl, (None if table else force), sample_ends


def _initial(scene: Scene, model, data, pose, obj_q, opening=None):
    """Initial full-physics state and the START sample (after mj_forward), as `run_trial` sets them."""
    p = scene.physics
    rot = pose[:3, :3]
    obj_rot = _quat_to_mat(obj_q[3:])
    hand_rot = obj_rot @ rot
    grasp_world = obj_q[:3] + obj_rot @ pose[:3, 3]
    n_app = p.steps(p.approach_distance / p.approach_speed)
    q_grasp = hand_rot.T @ grasp_world
    q_start = q_grasp - np.array([0.0, 0.0, p.approach_distance if n_app else 0.0])
    mujoco.mj_resetData(model, data)
    data.qpos[scene.hand_qpos] = q_start
    data.act[model.actuator_actadr[scene.hand_act]] = q_start
    data.qpos[scene.object_qpos:scene.object_qpos + 7] = obj_q
    set_pregrasp(scene, model, data, opening)
    mujoco.mj_forward(model, data)
    state = np.empty(mujoco.mj_stateSize(model, _STATE))
    mujoco.mj_getState(model, data, state, _STATE)
    return hand_rot, state, data.sensordata.copy()


def _record(scene: Scene, states, sens, start_sens, start_state, sample_ends, hand_rot, mass_com,
            table: bool) -> TrialRecord:
    """A `TrialRecord` from one rollout's per-step state and sensor arrays, sampled at the steps
    where `run_trial` samples."""
    idx = np.array([e - 1 for e, _ in sample_ends])
    phase = np.concatenate([[START], [ph for _, ph in sample_ends]]).astype(np.int8)
    nq = scene.model.nq
    st = np.vstack([start_state[None], states[idx]])
    se = np.vstack([start_sens[None], sens[idx]])
    # the poses the sample's forward pass saw: the state one step before it (the START sample's own)
    seen = np.vstack([start_state[None, 1:1 + nq], states[np.maximum(idx - 1, 0), 1:1 + nq]])
    seen[1:][idx < 1] = start_state[1:1 + nq]
    frames = poses_from_qpos(scene, seen, hand_rot)
    return record_from_samples(scene, st[:, 0], st[:, 1:1 + nq], se, phase, hand_rot, mass_com, table, frames)


def poses_from_qpos(scene: Scene, qpos: np.ndarray, hand_rot: np.ndarray):
    """Hand position (n, 3), object position (n, 3) and unit quaternion (n, 4), world, from qpos
    (n, nq), as MuJoCo's kinematics gives them (xpos, xquat): the hand body sits at the origin
    turned by `hand_rot` and moves along its own axes; the object's free joint is its pose."""
    o = scene.object_qpos
    quat = qpos[:, o + 3:o + 7]
    return (qpos[:, scene.hand_qpos] @ hand_rot.T, np.array(qpos[:, o:o + 3]),
            quat / np.linalg.norm(quat, axis=1, keepdims=True))


def record_from_samples(scene: Scene, time, qpos, se, phase, hand_rot, mass_com, table: bool,
                        frames=None) -> TrialRecord:
    """A `TrialRecord` from sampled time (n,), qpos (n, nq), sensordata (n, nsensordata) and
    phase (n,) arrays (first row: the START sample), and the hand position, object position and
    quaternion `frames` ((n, 3), (n, 3), (n, 4)) the samples saw, or None: from the frame
    sensors (`build_rollout_scene(..., frame_sensors=True)`). Shared by the rollout and the Warp
    engines."""
    p, sl = scene.physics, scene.extra["rollout_sensors"]
    if frames is None:
        frames = (se[:, sl["hand_pos"]], se[:, sl["obj_pos"]], se[:, sl["obj_quat"]])
    bad = ~np.isfinite(qpos).all(axis=1) | ~np.isfinite(se).all(axis=1) | ~np.isfinite(time)
    stalled = np.flatnonzero(np.diff(time) <= 0)
    diverged, reason, n = False, "", len(time)
    if bad.any():
        n, diverged, reason = int(np.argmax(bad)), True, "non-finite state"
    if len(stalled) and stalled[0] + 1 < n:
        n, diverged, reason = int(stalled[0]) + 2, True, "time did not advance (reset?)"
    block = se[:n, sl["block"]].reshape(n, _BLOCK_SLOTS, 4)
    found = block[:, 0, 0].astype(np.int64)
    normals = block[:, :, 1:]
    slots = np.arange(_BLOCK_SLOTS)[None, :] < np.minimum(found, _BLOCK_SLOTS)[:, None]
    off_axis = np.abs(normals @ hand_rot[:, 0]) < p.blocking_axis_cos
    blocking = np.where(phase[:n] <= APPROACH, np.count_nonzero(slots & off_axis, axis=1), 0)
    count = (lambda name: np.rint(se[:n, sl[name]][:, 0]).astype(np.int32))
    return TrialRecord(
        protocol=scene.protocol, time=np.array(time[:n], dtype=float), phase=np.asarray(phase[:n], dtype=np.int8),
        hand_pos=np.array(frames[0][:n], dtype=float), object_pos=np.array(frames[1][:n], dtype=float),
        object_quat=np.array(frames[2][:n], dtype=float),
        pad_q=np.array(qpos[:n, scene.pad_qpos], dtype=float),
        pad_contacts=np.column_stack([count("pad_neg"), count("pad_pos")]),
        palm_object=count("palm"), hand_table=count("hand_table") if table else np.zeros(n, dtype=np.int32),
        blocking=blocking.astype(np.int32), hand_rot=hand_rot, object_com=mass_com,
        max_opening=float(scene.gripper.max_opening), lift_height=float(p.lift_height), diverged=diverged,
        diverge_reason=reason, sim_seconds=float(time[n - 1]) if n else 0.0)


@dataclass
class PreparedTrial:
    """One trial as open-loop inputs: its own model copy, initial state and START sensors, the
    hand orientation, per-step controls (nstep, nu) and object force (nstep, 3) or None (table),
    and the (step count, phase) of every sample `run_trial` would take."""

    model: mujoco.MjModel
    state0: np.ndarray
    sens0: np.ndarray
    hand_rot: np.ndarray
    ctrl: np.ndarray
    force: np.ndarray | None
    sample_ends: list


def prepare_trial(scene: Scene, pose, friction, mass_scale: float, data, obj_q, opening=None,
                  model=None) -> PreparedTrial:
    """opening : m, the pads' pre-grasp separation (None: fully open). model : a copy of the scene's
    model to reuse (a finished trial's: what a trial changes in it, the hand orientation, friction
    and mass, is set afresh here, and mj_setConst recomputes what follows from them); None: a new
    copy (0.5 ms, half of preparing a trial)."""
    model = copy.copy(scene.model) if model is None else model
    perturb_model(scene, model, friction, mass_scale)
    hand_rot, state0, sens0 = _initial_with(scene, model, data, pose, obj_q, opening)
    _, ctrl, force, ends = _schedule(scene, hand_rot, scene.protocol == "table", scene.object_mass * mass_scale)
    return PreparedTrial(model, state0, sens0, hand_rot, ctrl, force, ends)


def start_pose(scene: Scene):
    """The object's starting qpos (7,): settled on the table, or at the origin (float); None when
    it diverged while settling."""
    return settle(scene) if scene.protocol == "table" else np.array([0, 0, 0, 1, 0, 0, 0], dtype=float)


def run_trials(scene: Scene, poses, *, friction=None, mass_scale=None, openings=None, threads: int = 1,
               batch: int = 32, progress=None) -> list[dict]:
    """Execute and classify trials of `poses` ((n, 4, 4), gripper -> object) in a rollout scene
    (`build_rollout_scene`); `friction` (n,) sliding coefficients or None (the physics default),
    `mass_scale` (n,) factors on the object's mass or None, `openings` (n,) m pre-grasp pad
    separations or None (fully open). Returns `classify` dicts in order."""
    poses = np.asarray(poses, dtype=float).reshape(-1, 4, 4)
    n = len(poses)
    openings = [None] * n if openings is None else np.asarray(openings, dtype=float).reshape(n)
    friction = [None] * n if friction is None else np.asarray(friction, dtype=float)
    mass_scale = np.ones(n) if mass_scale is None else np.asarray(mass_scale, dtype=float)
    table = scene.protocol == "table"
    obj_q = start_pose(scene)
    if obj_q is None:
        from .batch import unstable_result
        return [unstable_result("object diverged while settling on the table") for _ in range(n)]
    threads = max(1, int(threads))
    datas = [mujoco.MjData(scene.model) for _ in range(threads)]
    scratch = mujoco.MjData(scene.model)       # for preparing trials while a rollout runs
    spec = int(mujoco.mjtState.mjSTATE_CTRL) | (0 if table else int(mujoco.mjtState.mjSTATE_XFRC_APPLIED))
    bounds = _batches(n, batch)
    # Issue 12: one batch in flight while the next is prepared, so two slots of model copies and
    # output arrays serve every batch (fresh 20 MB outputs per batch were paid in page faults).
    slots = [_Slot(scene, max(hi - lo for lo, hi in bounds)) for _ in range(1 if threads == 1 else 2)]

    def prepare(lo, hi, slot):
        trials = [prepare_trial(scene, poses[i], friction[i], float(mass_scale[i]), scratch, obj_q, openings[i],
                                slot.model(j)) for j, i in enumerate(range(lo, hi))]
        control = np.array([tr.ctrl if tr.force is None else _with_force(scene, tr.ctrl, tr.force) for tr in trials])
        return trials, control

    def judge(trials, result):
        states, sens = result
        for j, tr in enumerate(trials):
            rec = _record(scene, states[j], sens[j], tr.sens0, tr.state0, tr.sample_ends, tr.hand_rot,
                          scene.object_com.copy(), table)
            out.append(classify(rec, scene.physics))
        if progress:
            progress(len(trials))

    out: list[dict] = []
    if threads == 1:     # one core: everything in this thread
        for lo, hi in bounds:
            trials, control = prepare(lo, hi, slots[0])
            judge(trials, mj_rollout.rollout([tr.model for tr in trials], datas[0],
                                             np.array([tr.state0 for tr in trials]), control, control_spec=spec,
                                             initial_warmstart=np.zeros((hi - lo, scene.model.nv)),
                                             **slots[0].outputs(hi - lo)))
        return out
    # Several threads: the C++ pool steps one batch (GIL released) while this thread prepares the
    # next and judges the previous, so the pool never waits for Python.
    from concurrent.futures import ThreadPoolExecutor
    with mj_rollout.Rollout(nthread=threads) as pool, ThreadPoolExecutor(1) as runner:
        def launch(trials, control, slot):
            return runner.submit(pool.rollout, [tr.model for tr in trials], datas,
                                 np.array([tr.state0 for tr in trials]), control, control_spec=spec,
                                 initial_warmstart=np.zeros((len(trials), scene.model.nv)),
                                 **slot.outputs(len(trials)))
        prev = None
        for b, (lo, hi) in enumerate(bounds):
            slot = slots[b % 2]               # the slot the batch before the previous one has left
            trials, control = prepare(lo, hi, slot)
            if prev is not None:
                result = prev[1].result()
            running = (trials, launch(trials, control, slot))
            if prev is not None:
                judge(prev[0], result)
            prev = running
        judge(prev[0], prev[1].result())
    return out


def _batches(n: int, batch: int) -> list[tuple[int, int]]:
    """(lo, hi) of the batches of n trials: a first one of a quarter batch, so the pool starts
    stepping soon, then full ones, and a last one no larger than the first, since preparing the
    first and judging the last run alone (issue 12)."""
    head = max(1, batch // 4)
    sizes = [min(n, head)]
    while sum(sizes) < n:
        sizes.append(min(batch, n - sum(sizes)))
    if len(sizes) > 2 and sizes[-1] > head:
        sizes[-1:] = [sizes[-1] - head, head]
    edges = np.cumsum([0] + sizes)
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])]


class _Slot:
    """Model copies and rollout output arrays for one batch in flight, reused batch after batch."""

    def __init__(self, scene: Scene, size: int):
        self.scene, self.models = scene, []
        nstep = len(_schedule(scene, np.eye(3), scene.protocol == "table", scene.object_mass)[0])
        m = scene.model
        self.state = np.empty((size, nstep, mujoco.mj_stateSize(m, _STATE)))
        self.sensordata = np.empty((size, nstep, m.nsensordata))

    def model(self, j: int):
        while len(self.models) <= j:
            self.models.append(copy.copy(self.scene.model))
        return self.models[j]

    def outputs(self, size: int) -> dict:
        """The first `size` trials' output arrays (rollout writes every step of every trial)."""
        return {"state": self.state[:size], "sensordata": self.sensordata[:size]}


def _initial_with(scene, model, data, pose, obj_q, opening=None):
    """Fix the hand orientation in `model` (its own copy), then the initial state (see _initial)."""
    rot = pose[:3, :3]
    obj_rot = _quat_to_mat(obj_q[3:])
    orig = scene.model
    scene.model = model
    try:
        set_hand_orientation(scene, obj_rot @ rot)  # writes body_quat + mj_setConst on `model`
    finally:
        scene.model = orig
    return _initial(scene, model, data, pose, obj_q, opening)


def _with_force(scene: Scene, ctrl: np.ndarray, force: np.ndarray) -> np.ndarray:
    """Append xfrc_applied (nbody x 6 per step) with `force` on the object to the controls."""
    nb = scene.model.nbody
    xfrc = np.zeros((len(ctrl), nb, 6))
    xfrc[:, scene.object_body, :3] = force
    return np.concatenate([ctrl, xfrc.reshape(len(ctrl), nb * 6)], axis=1)
