"""Simulator benchmark: trials/s for box and cylinder on 1 and 2 workers vs the raw mj_step limit.

The limit is the same trials stepped with no per-sample work (each phase one `mj_step(nstep=...)`
call): trial cost = steps x step time. Writes JSON (default experiments/results/bench_sim.json)
with the machine's description. Run: python -m opgrasp.experiments.bench_sim [--trials N] [-o PATH]
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import time
from concurrent.futures import ProcessPoolExecutor
import multiprocessing
from pathlib import Path

import mujoco
import numpy as np

from opgrasp.planner.grasps import GraspSet
from opgrasp.planner.gripper import load_gripper
from opgrasp.planner.objects import load_builtin
from opgrasp.sim import PhysicsConfig, build_scene, run_trial, simulate

FROM_ABOVE = np.array([[1.0, 0, 0], [0, -1, 0], [0, 0, -1]])
GRASP_Z = {"box": 0.135, "cylinder": 0.10}   # pads on the upper side faces, palm clear of the top


def machine() -> dict:
    model = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {"cpu": model, "cores_available": cores, "cpu_count": os.cpu_count(),
            "mujoco": mujoco.__version__, "python": platform.python_version(),
            "platform": platform.platform()}


def grasps_for(name: str, n: int) -> GraspSet:
    """n centred grasps with small deterministic offsets (1 mm grid in x and y)."""
    rng = np.random.default_rng(0)
    poses = np.repeat(np.eye(4)[None], n, axis=0)
    poses[:, :3, :3] = FROM_ABOVE
    poses[:, :3, 3] = np.column_stack([rng.uniform(-0.003, 0.003, (n, 2)), np.full(n, GRASP_Z[name])])
    return GraspSet(poses, np.full(n, 0.08), np.full((n, 2), 1e-3), np.ones(n), ["plane"] * n, [True] * n)


def step_limit(name: str, trials: int) -> dict:
    """Steps/s and trials/s of the same trials with one mj_step call per phase (no sampling)."""
    obj, gripper = load_builtin(name), load_gripper()
    raw = dataclasses.replace(PhysicsConfig(), record_every=10**9, record_every_held=10**9)
    scene = build_scene(obj, gripper, raw, "table")
    poses = grasps_for(name, trials).poses
    run_trial(scene, poses[0])
    steps = 0
    t0 = time.perf_counter()
    for p in poses:
        rec = run_trial(scene, p)
        steps += int(round(rec.sim_seconds / raw.timestep))
    wall = time.perf_counter() - t0
    return {"steps_per_second": steps / wall, "trials_per_second": trials / wall,
            "steps_per_trial": steps / trials}


def _limit_worker(args):
    return step_limit(*args)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=300)
    ap.add_argument("-o", "--out", default="experiments/results/bench_sim.json")
    args = ap.parse_args(argv)
    gripper = load_gripper()
    out = {"machine": machine(), "protocol": "table", "trials": args.trials,
           "physics": {"timestep": PhysicsConfig().timestep, "record_every": PhysicsConfig().record_every,
                       "record_every_held": PhysicsConfig().record_every_held}, "objects": {}}
    ctx = multiprocessing.get_context("spawn")
    for name in ("box", "cylinder"):
        obj = load_builtin(name)
        grasps = grasps_for(name, args.trials)
        limit = step_limit(name, min(args.trials, 100))
        with ProcessPoolExecutor(2, mp_context=ctx) as pool:        # the hardware's own 2-process scaling
            pair = list(pool.map(_limit_worker, [(name, 100), (name, 100)]))
        limit2 = sum(p["trials_per_second"] for p in pair)
        row = {"step_limit_1proc": limit, "step_limit_2proc_trials_per_second": limit2}
        for workers in (1, 2):
            stamps = []

            def progress(k, stamps=stamps):
                stamps.append((time.perf_counter(), k))
            t0 = time.perf_counter()
            res = simulate(grasps, obj, gripper, protocol="table", workers=workers, progress=progress)
            wall = time.perf_counter() - t0
            lifted = sum(r["outcome"] == "lifted" for r in res)
            # steady state: from the first finished chunk to the last (pool start and scene build excluded)
            first_t, first_k = stamps[0]
            steady = (args.trials - first_k) / (stamps[-1][0] - first_t)
            row[f"workers_{workers}"] = {"wall_seconds": wall, "trials_per_second": args.trials / wall,
                                         "steady_trials_per_second": steady, "lifted": lifted}
        t0 = time.perf_counter()
        simulate(grasps.subset(slice(0, 2)), obj, gripper, protocol="table", workers=2)
        row["pool_startup_seconds"] = time.perf_counter() - t0
        w1, w2 = (row[f"workers_{w}"]["steady_trials_per_second"] for w in (1, 2))
        row["ratio_1_worker_to_step_limit"] = w1 / limit["trials_per_second"]
        row["speedup_2_workers"] = w2 / w1
        row["ratio_2_workers_to_2proc_limit"] = w2 / limit2
        row["ms_per_trial_1_worker"] = 1000.0 / w1
        row["speedup_2_workers_incl_startup"] = (row["workers_2"]["trials_per_second"]
                                                 / row["workers_1"]["trials_per_second"])
        out["objects"][name] = row
    path = Path(args.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main()
