"""Why accepted grasps fail, and the hold-margin acceptance threshold (issue 9).

Plans every object of a set with the everyday planner (table at z = 0, the hold test off, so
every candidate it would accept is kept), simulates every accepted grasp once (table protocol,
as `opgrasp compare` does) and writes one row per grasp: its hold margin and the terms of it
(planner/rank.py), its area, whether a coverage addition accepted it, and its outcome. A
threshold only removes grasps, so the all-grasps share of the planner with the test on is the
share of the rows the test keeps: `sweep` scores thresholds offline from these rows.

    python -m opgrasp.experiments.hold_study SET -o ROWS.json.gz       # plan + simulate
        [--torsional R]       (the pads' torsional coefficient, m, PhysicsConfig.friction[1]; default its own)
    python -m opgrasp.experiments.hold_study --sweep ROWS.json.gz [...] # thresholds, offline

Rows kept in experiments/results/accept/ (README.md there says how each was made).
"""
from __future__ import annotations

import argparse
import dataclasses
import gzip
import json
import sys
import time

import numpy as np

THRESHOLDS = (0, 1, 2, 3, 5, 7, 10, 15, 20, 30, 50)
KEEPS = (1, 3, 5, 10)


def object_rows(name: str, obj, seed: int = 0, torsional: float | None = None) -> list[dict]:
    """One row per accepted grasp of `obj` (file order), with its simulated outcome."""
    from opgrasp.batch import planner_config
    from opgrasp.planner.config import SamplingConfig
    from opgrasp.planner.gripper import load_gripper
    from opgrasp.planner.pipeline import plan
    from opgrasp.planner.rank import GRAVITY, gravity_lever
    from opgrasp.sim import resolve, simulate
    from opgrasp.sim.config import with_torsional

    gripper = load_gripper("plate")
    # The area model's margin (`hold_curvature` off), as the stored rows were made; curv_study.py
    # adds the curvature-aware patch to them.
    config = dataclasses.replace(planner_config("paper", seed=seed, support=True, preset="everyday"),
                                 min_hold_margin=None, hold_curvature=False)
    sampling = SamplingConfig(points_count=obj.points_count or SamplingConfig().points_count)
    job = plan(obj, gripper=gripper, config=config, sampling=sampling, seed=seed)
    res, g = job.result, job.grasps
    if len(g) == 0:
        return []
    c = res.candidates
    i = res.index
    poses = c.poses[i].copy()
    poses[:, :3, 3] += c.backoff[i][:, None] * poses[:, :3, 2]
    lever = gravity_lever(poses, obj.center_of_mass, (0.0, 0.0, 1.0))
    friction = config.friction * gripper.max_grip_force
    radius = np.sqrt(c.areas[i].min(axis=1) / np.pi)
    weight = obj.mass * GRAVITY
    physics = resolve(None, gripper)
    if torsional is not None:
        physics = with_torsional(physics, torsional)
    trials = simulate(g, obj, gripper, physics, protocol="table")
    rows = []
    for k, t in enumerate(trials):
        rows.append({"object": name, "rank": k, "mass": float(obj.mass), "hold": float(res.hold[k]),
                     "torque": float(2 * (2 / 3) * friction * radius[k] / max(weight * lever[k], 1e-12)),
                     "pull": float(2 * friction / weight), "lever": float(lever[k]),
                     "area": float(c.areas[i[k]].min() / gripper.pad_area), "fallback": bool(c.fallback[i[k]]),
                     "backoff": float(c.backoff[i[k]]), "shape": str(g.shapes[k]),
                     "approach_z": float(poses[k, 2, 2]), "axis_z": float(poses[k, 2, 0]),
                     "outcome": t["outcome"], "success": bool(t["success"]),
                     "tilt_deg": float(t.get("tilt_deg", 0.0)), "slip_m": float(t.get("slip_m", 0.0))})
    return rows


def run(spec: str, out: str, seed: int = 0, torsional: float | None = None) -> None:
    from opgrasp.batch import _load, resolve_objects
    from opgrasp.planner.grasps import write_json_atomic
    rows = []
    t0 = time.perf_counter()
    for name, ref in resolve_objects(spec):
        these = object_rows(name, _load(ref, None), seed, torsional)
        rows += these
        ok = sum(r["success"] for r in these)
        print(f"{name}: {ok}/{len(these)} lifted ({time.perf_counter() - t0:.0f} s)", flush=True)
    data = {"set": spec, "seed": seed, "torsional": torsional, "rows": rows}
    if str(out).endswith(".gz"):
        with gzip.open(out, "wt") as fh:
            json.dump(data, fh)
    else:
        write_json_atomic(out, data)


def read_rows(path: str) -> list[dict]:
    with (gzip.open(path, "rt") if str(path).endswith(".gz") else open(path)) as fh:
        return json.load(fh)["rows"]


def keep_mask(hold: np.ndarray, threshold: float, keep: int) -> np.ndarray:
    """The grasps `planner/accept.py` keeps: hold >= threshold, topped up to `keep` by hold."""
    mask = hold >= threshold
    short = keep - int(mask.sum())
    if short > 0:
        idx = np.flatnonzero(~mask)
        mask[idx[np.argsort(-hold[idx], kind="stable")[:short]]] = True
    return mask


def score(rows: list[dict], threshold: float, keep: int) -> dict:
    """All-grasps success (mean over objects, pooled), grasps kept, objects covered, at one setting."""
    by = {}
    for r in rows:
        by.setdefault(r["object"], []).append(r)
    rates, kept, lifted = [], 0, 0
    for these in by.values():
        hold = np.array([r["hold"] for r in these])
        ok = np.array([r["success"] for r in these])
        m = keep_mask(hold, threshold, keep)
        rates.append(ok[m].mean())
        kept += int(m.sum())
        lifted += int(ok[m].sum())
    return {"threshold": threshold, "keep": keep, "objects": len(by), "grasps": kept,
            "mean": float(np.mean(rates)), "pooled": lifted / max(kept, 1)}


def sweep(paths: list[str]) -> list[dict]:
    out = []
    for path in paths:
        rows = read_rows(path)
        for keep in KEEPS:
            for t in THRESHOLDS:
                out.append({"file": path, **score(rows, t, keep)})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("spec", nargs="*")
    ap.add_argument("-o", "--out")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--sweep", nargs="+")
    ap.add_argument("--torsional", type=float, default=None, help="pads' torsional coefficient, m (default: the physics')")
    a = ap.parse_args(argv)
    if a.torsional is not None and a.torsional < 0:
        raise SystemExit("error: --torsional must be >= 0 (metres)")
    if a.sweep:
        for r in sweep(a.sweep):
            print(f"{r['file']} keep {r['keep']:2d} t {r['threshold']:4g}: grasps {r['grasps']:5d} "
                  f"mean {100 * r['mean']:.1f} pooled {100 * r['pooled']:.1f}")
        return 0
    run(a.spec[0], a.out, a.seed, a.torsional)
    return 0


if __name__ == "__main__":
    sys.exit(main())
