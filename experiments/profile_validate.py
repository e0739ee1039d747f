"""Where a validation trial's time goes (issue 12): per object, bench_validate's K x N trials.

- `hulls`: the object's collision geoms (convex parts and their vertex counts);
- `timers_us_per_step`: MuJoCo's own timers (mjData.timer, wall clock, so inflated under load:
  read them as shares) over a one-thread rollout of all trials, and that rollout's process CPU
  per step;
- `contacts`: per sampled step of the per-step engine (every 5 steps): contacts, constraint rows,
  solver iterations, and the geom pairs that reach the narrow phase (counted by a contact-filter
  callback that rejects nothing), by geom;
- `collision_us`: mj_collision repeated on those sampled states with groups of geoms taken out of
  collision (a measure of what each group costs, not a configuration anyone runs).

Run: python -m opgrasp.experiments.profile_validate [--objects box,cylinder,MESH.stl] [-o PATH]
"""
from __future__ import annotations

import argparse
import collections
import dataclasses
import json
import os
import time
from pathlib import Path

import mujoco
import numpy as np

from opgrasp.machine import machine_info

_STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS


def _geoms(m) -> list[str]:
    return [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, i) for i in range(m.ngeom)]


def hulls(m) -> list[dict]:
    """The object's collision geoms: type, and for meshes the vertex and face counts."""
    body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "object")
    out = []
    for g in np.flatnonzero(m.geom_bodyid == body):
        row = {"geom": mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, int(g)),
               "type": mujoco.mjtGeom(int(m.geom_type[g])).name}
        if m.geom_dataid[g] >= 0 and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
            mesh = int(m.geom_dataid[g])
            row.update(vertices=int(m.mesh_vertnum[mesh]), faces=int(m.mesh_facenum[mesh]))
        out.append(row)
    return out


def rollout_timers(scene, poses, mu, mass) -> dict:
    """One-thread rollout of every trial; MuJoCo's timers per step and process CPU per step."""
    from mujoco import rollout as mj_rollout
    from opgrasp.sim.rollout import prepare_trial, start_pose
    q = start_pose(scene)
    trials = [prepare_trial(scene, p, f, float(s), scene.data, q) for p, f, s in zip(poses, mu, mass)]
    d = mujoco.MjData(scene.model)
    c0 = time.process_time()
    mj_rollout.rollout([t.model for t in trials], d, np.array([t.state0 for t in trials]),
                       np.array([t.ctrl for t in trials]), control_spec=int(mujoco.mjtState.mjSTATE_CTRL),
                       initial_warmstart=np.zeros((len(trials), scene.model.nv)))
    cpu = time.process_time() - c0
    steps = int(d.timer[mujoco.mjtTimer.mjTIMER_STEP].number)
    timers = {t.name.replace("mjTIMER_", "").lower(): round(1e6 * d.timer[t].duration / steps, 3)
              for t in mujoco.mjtTimer.__members__.values() if t.name.startswith("mjTIMER") and d.timer[t].number}
    return {"steps": steps, "cpu_us_per_step": 1e6 * cpu / steps, "timers_us_per_step": timers}


def sampled_states(obj, gripper, poses, mu, mass, every: int = 5):
    """Per-step engine over every 4th trial, sampled every `every` steps: the scene, the states
    (with each trial's hand orientation) and the contact statistics of each sample."""
    from opgrasp.sim import PhysicsConfig, build_scene, run_trial
    from opgrasp.sim.trial import perturbed, settle
    physics = dataclasses.replace(PhysicsConfig(), record_every=every, record_every_held=every)
    scene = build_scene(obj, gripper, physics, "table")
    settle(scene)
    m, d = scene.model, scene.data
    names = _geoms(m)
    states, stats, pairs = [], collections.defaultdict(list), collections.Counter()

    def on_sample(s):
        st = np.empty(mujoco.mj_stateSize(m, _STATE))
        mujoco.mj_getState(m, d, st, _STATE)
        states.append((st, m.body_quat[s.hand_body].copy()))
        stats["ncon"].append(d.ncon)
        stats["nefc"].append(d.nefc)
        stats["solver_iterations"].append(int(d.solver_niter[0]))
        for g in d.contact.geom[:d.ncon]:
            pairs[" / ".join(sorted((names[g[0]], names[g[1]])))] += 1

    for p, f, s in list(zip(poses, mu, mass))[::4]:
        with perturbed(scene, float(f), float(s)):
            run_trial(scene, p, on_sample=on_sample)
    n = len(states)
    summary = {k: {"mean": float(np.mean(v)), "p95": float(np.percentile(v, 95)), "max": int(np.max(v))}
               for k, v in stats.items()}
    summary["contacts_per_step_by_pair"] = {k: round(c / n, 3) for k, c in pairs.most_common()}
    return scene, states, summary


def _restore(scene, st, quat) -> None:
    """Put a sampled step back: its hand placement and state, positions and com computed."""
    m, d = scene.model, scene.data
    m.body_quat[scene.hand_body] = quat
    mujoco.mj_setState(m, d, st, _STATE)
    mujoco.mj_kinematics(m, d)
    mujoco.mj_comPos(m, d)


def _collide(scene, states, off=(), reps: int = 3) -> float:
    """us per mj_collision over the sampled states with geoms `off` out of collision."""
    m, d = scene.model, scene.data
    ct, ca = m.geom_contype.copy(), m.geom_conaffinity.copy()
    m.geom_contype[list(off)] = 0
    m.geom_conaffinity[list(off)] = 0
    total = 0.0
    try:
        for st, quat in states:
            _restore(scene, st, quat)
            t0 = time.perf_counter()
            for _ in range(reps):
                mujoco.mj_collision(m, d)
            total += time.perf_counter() - t0
    finally:
        m.geom_contype[:], m.geom_conaffinity[:] = ct, ca
    return 1e6 * total / reps / len(states)


def narrow_pairs(scene, states) -> dict:
    """Geom pairs that reach the narrow phase per sampled step (a contact filter that keeps all)."""
    m, d = scene.model, scene.data
    names, count = _geoms(m), collections.Counter()

    def keep(_m, _d, g1, g2):
        count[" / ".join(sorted((names[g1], names[g2])))] += 1
        return 0
    mujoco.set_mjcb_contactfilter(keep)
    try:
        for st, quat in states:
            _restore(scene, st, quat)
            mujoco.mj_collision(m, d)
    finally:
        mujoco.set_mjcb_contactfilter(None)
    return {k: round(c / len(states), 3) for k, c in count.most_common()}


def collision_groups(scene, states, rounds: int = 2) -> dict:
    """us per mj_collision with each group of geoms out of collision (medians over rounds)."""
    names = _geoms(scene.model)
    gid = {n: i for i, n in enumerate(names)}
    points = [i for i, n in enumerate(names) if "_point" in n]
    groups = {"all": (), "without_pad_boxes": (gid["pad_neg"], gid["pad_pos"]), "without_pad_points": points,
              "without_table": (gid["table"],), "without_palm": (gid["palm"],),
              "without_pads": points + [gid["pad_neg"], gid["pad_pos"]], "nothing": tuple(range(len(names)))}
    runs = collections.defaultdict(list)
    for _ in range(rounds):
        for name, off in groups.items():
            runs[name].append(_collide(scene, states, off))
    return {name: round(float(np.median(v)), 3) for name, v in runs.items()}


def profile_object(ref: str, k: int, n: int) -> dict:
    from opgrasp.experiments.bench_validate import _trials
    from opgrasp.sim.rollout import build_rollout_scene
    obj, gripper, poses, mu, mass = _trials(ref, k, n)
    rscene = build_rollout_scene(obj, gripper, None, "table")
    row = {"trials": len(poses), "hulls": hulls(rscene.model), "load_before": os.getloadavg(),
           "rollout_1_thread": rollout_timers(rscene, poses, mu, mass)}
    scene, states, row["contacts"] = sampled_states(obj, gripper, poses, mu, mass)
    row["narrow_phase_pairs_per_step"] = narrow_pairs(scene, states)
    row["collision_us"] = collision_groups(scene, states)
    row["sampled_states"] = len(states)
    row["load_after"] = os.getloadavg()
    return row


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", default="box,cylinder,assets/objects/everyday/l_bracket.stl")
    ap.add_argument("-k", type=int, default=20)
    ap.add_argument("-n", type=int, default=8)
    ap.add_argument("-o", "--out", default="experiments/results/bench_validate_profile.json")
    args = ap.parse_args(argv)
    out = {"machine": machine_info(), "mujoco": mujoco.__version__, "protocol": "table", "k": args.k, "n": args.n,
           "note": "shared machine: timers are wall clock (shares, not absolute costs); cpu_us_per_step is process CPU",
           "objects": {}}
    for ref in args.objects.split(","):
        out["objects"][ref] = row = profile_object(ref, args.k, args.n)
        print(ref, json.dumps({key: row[key] for key in ("hulls", "rollout_1_thread", "collision_us")}), flush=True)
    path = Path(args.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=1) + "\n")
    return out


if __name__ == "__main__":
    main()
