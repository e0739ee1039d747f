"""What the machine gives a second core, measured on MuJoCo alone (issue 12).

Validation's two-thread CPU was 4-28 % above one thread's for the same trials, which kept its
speed-up under x1.8. This benchmark takes our code out of it: one object's first 32 validation
trials (planned with seed 0, the perturbations of seed 0) as one `mujoco.batch.Batch` rollout
with no Python between steps, run with 1 and 2 threads in alternating order, `--rounds` times,
each on a fresh batch with the same models, states and controls. Both runs do bit-identical work,
so `cpu_ratio` (2-thread process CPU over 1-thread) above 1 means the cores ran slower while both
were busy (the host sharing them), and `efficiency` (2-thread CPU / (2 x wall)) below 1 means a
thread sat idle. Written to `bench_cores.json` with the machine and the load per round.

Run: python -m opgrasp.experiments.bench_cores [--objects box,cylinder] [--rounds 15] [-o PATH]
"""
from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import mujoco
import numpy as np
from mujoco import batch as mj_batch

from opgrasp.machine import machine_info


def _batch_inputs(ref: str, size: int = 32):
    from opgrasp.experiments.bench_validate import _trials
    from opgrasp.sim import rollout as R
    obj, gripper, poses, mu, mass = _trials(ref, 20, 8)
    scene = R.build_rollout_scene(obj, gripper, None, "table", frame_sensors=False, sample_sensors=True)
    data, obj_q = mujoco.MjData(scene.model), R.start_pose(scene)
    trials = [R.prepare_trial(scene, poses[i], mu[i], float(mass[i]), data, obj_q) for i in range(size)]
    return scene.model, trials, np.array([tr.ctrl for tr in trials])


def _run(model, trials, ctrl, threads: int, out) -> tuple[float, float]:
    from opgrasp.sim import rollout as R
    b = mj_batch.Batch(model, nsim=len(trials), nthread=threads)
    b.set_models([tr.model for tr in trials])
    b.state[:] = [tr.row0 for tr in trials]
    with R.profiler_off():
        t0, c0 = time.perf_counter(), time.process_time()
        b.rollout(ctrl.shape[1], ctrl, control_spec=int(mujoco.mjtState.mjSTATE_CTRL), record=R._RECORD,
                  out={R._TIME_QPOS: out[0], "sensordata": out[1]})
        return time.perf_counter() - t0, time.process_time() - c0


def bench_object(ref: str, rounds: int) -> dict:
    from opgrasp.sim import rollout as R
    model, trials, ctrl = _batch_inputs(ref)
    n, nstep = len(trials), ctrl.shape[1]
    out = (np.zeros((n, nstep, mujoco.mj_stateSize(model, R._TIME_QPOS))), np.zeros((n, nstep, model.nsensordata)))
    _run(model, trials, ctrl, 2, out)      # warm up
    rows = []
    for r in range(rounds):
        order = (1, 2) if r % 2 == 0 else (2, 1)
        t = {th: _run(model, trials, ctrl, th, out) for th in order}
        rows.append({"wall_1": t[1][0], "cpu_1": t[1][1], "wall_2": t[2][0], "cpu_2": t[2][1],
                     "speedup": t[1][0] / t[2][0], "cpu_ratio": t[2][1] / t[1][1],
                     "efficiency": t[2][1] / (2 * t[2][0]), "load": os.getloadavg()[0]})
    col = {k: np.array([row[k] for row in rows]) for k in ("speedup", "cpu_ratio", "efficiency")}
    full = col["cpu_ratio"] <= 1.05
    return {"simulations": n, "steps_each": nstep, "rounds": rows,
            "median": {k: float(np.median(v)) for k, v in col.items()},
            "min": {k: float(v.min()) for k, v in col.items()}, "max": {k: float(v.max()) for k, v in col.items()},
            "rounds_cores_at_full_speed": int(full.sum()),
            "median_speedup_cores_at_full_speed": float(np.median(col["speedup"][full])) if full.any() else None,
            "median_speedup_cores_slowed": float(np.median(col["speedup"][~full])) if (~full).any() else None}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", default="box,cylinder,assets/objects/everyday/l_bracket.stl")
    ap.add_argument("--rounds", type=int, default=15)
    ap.add_argument("-o", "--out", default="experiments/results/bench_cores.json")
    args = ap.parse_args(argv)
    if args.rounds < 1:
        raise SystemExit("error: --rounds must be >= 1")
    res = {"machine": machine_info(), "cores_available": len(os.sched_getaffinity(0)),
           "mujoco": mujoco.__version__, "objects": {}}
    for ref in args.objects.split(","):
        row = res["objects"][ref] = bench_object(ref, args.rounds)
        print(f"{ref}: speed-up median {row['median']['speedup']:.2f} (min {row['min']['speedup']:.2f}, "
              f"max {row['max']['speedup']:.2f}); 2-thread CPU / 1-thread {row['median']['cpu_ratio']:.2f} "
              f"(max {row['max']['cpu_ratio']:.2f}); efficiency {row['median']['efficiency']:.2f}; "
              f"{row['rounds_cores_at_full_speed']}/{args.rounds} rounds with both cores at full speed", flush=True)
    from opgrasp.planner.grasps import write_json_atomic
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(args.out, res)
    return res


if __name__ == "__main__":
    main()
