"""Engine settings that might cost less per step (issue 12, round 5): each variant's one-thread CPU
on bench_validate's K x N trials, against the defaults in the same process, rounds alternating the
order, and how many trials keep their outcome (and the largest change of lift and slip, m).

A variant edits the scene's model options before the trials run (each trial's model is a copy):
- `ccd_iterations=10`, `ccd_tolerance=1e-4`: the convex collider's iteration cap and tolerance;
- `libccd`: mjDSBL_NATIVECCD (the legacy collider);
- `tolerance=1e-6`, `ls_tolerance=0.1`: the Newton solver's and its line search's tolerances;
- `no_midphase`: mjDSBL_MIDPHASE (the bounding-volume tree inside bodies);
- `no_sensors`: mjDSBL_SENSOR, what the rollout's contact sensors cost (not a usable setting:
  the outcomes need them; its outcome column is meaningless).
Process CPU seconds; `os.getloadavg()` with each row (the machine is shared).

Run: python -m opgrasp.experiments.engine_options [--objects box,cylinder,MESH.stl] [--rounds 2] [-o PATH]
"""
from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import mujoco

from opgrasp.machine import machine_info
from opgrasp.planner.grasps import write_json_atomic

_D = mujoco.mjtDisableBit
VARIANTS = {
    "default": {},
    "ccd_iterations=10": {"ccd_iterations": 10},
    "ccd_tolerance=1e-4": {"ccd_tolerance": 1e-4},
    "libccd": {"disable": _D.mjDSBL_NATIVECCD},
    "tolerance=1e-6": {"tolerance": 1e-6},
    "ls_tolerance=0.1": {"ls_tolerance": 0.1},
    "no_midphase": {"disable": _D.mjDSBL_MIDPHASE},
    "no_sensors": {"disable": _D.mjDSBL_SENSOR},
}


def _apply(model, setting: dict) -> None:
    for key, value in setting.items():
        if key == "disable":
            model.opt.disableflags |= int(value)
        else:
            setattr(model.opt, key, value)


def bench_options(ref: str, k: int, n: int, rounds: int, names: list[str]) -> dict:
    from opgrasp.experiments.bench_validate import _trials
    from opgrasp.sim.rollout import build_rollout_scene, run_trials
    obj, gripper, poses, mu, mass = _trials(ref, k, n)
    cpu, results, loads = {v: [] for v in names}, {}, {v: [] for v in names}
    for r in range(rounds):
        for name in (names if r % 2 == 0 else names[::-1]):
            scene = build_rollout_scene(obj, gripper, None, "table", frame_sensors=False)
            _apply(scene.model, VARIANTS[name])
            loads[name].append(os.getloadavg()[0])
            c0 = time.process_time()
            # without sensors every trial reads as missed: no early stop, so all of it steps
            results[name] = run_trials(scene, poses, friction=mu, mass_scale=mass, threads=1,
                                       early_stop=name != "no_sensors")
            cpu[name].append(time.process_time() - c0)
    base = results[names[0]]
    rows = {}
    for name in names:
        res = results[name]
        rows[name] = {"cpu_seconds": cpu[name], "min_cpu_seconds": min(cpu[name]),
                      "cpu_ratio_to_default": min(cpu[name]) / min(cpu[names[0]]),
                      "same_outcomes": sum(a["outcome"] == b["outcome"] for a, b in zip(res, base)),
                      "max_lift_change_m": max(abs(a["lift_m"] - b["lift_m"]) for a, b in zip(res, base)),
                      "max_slip_change_m": max(abs(a["slip_m"] - b["slip_m"]) for a, b in zip(res, base)),
                      "load_before": loads[name]}
        print(ref, name, json.dumps({k: (round(v, 4) if isinstance(v, float) else v) for k, v in rows[name].items()
                                     if k not in ("cpu_seconds", "load_before")}), flush=True)
    return {"trials": len(poses), "variants": rows}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", default="box,cylinder,assets/objects/everyday/l_bracket.stl")
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("-k", type=int, default=20)
    ap.add_argument("-n", type=int, default=8)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("-o", "--out", default="experiments/results/bench_validate_options.json")
    args = ap.parse_args(argv)
    names = args.variants.split(",")
    out = {"machine": machine_info(), "cores_available": len(os.sched_getaffinity(0)), "mujoco": mujoco.__version__,
           "note": "shared machine: one-thread process CPU, min over rounds; compare within an object",
           "k": args.k, "n": args.n, "rounds": args.rounds, "load_before": os.getloadavg(),
           "objects": {ref: bench_options(ref, args.k, args.n, args.rounds, names) for ref in args.objects.split(",")}}
    out["load_after"] = os.getloadavg()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(args.out, out)
    return out


if __name__ == "__main__":
    main()
