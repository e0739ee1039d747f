"""The curvature-aware torque radius (planner/patch.py, issue 9), scored offline on stored outcomes.

`hold_study` rows (experiments/results/accept/) hold one simulated outcome per accepted grasp of
the everyday planner with the hold test off. This replans the same objects the same way (the
area model, so the margins must match the stored ones: same count, `hold` per rank within
1e-9), adds per grasp and pad what the patch needs (principal curvatures, the touched points'
extents, the band's areas, gravity's lever) and writes the rows; `--sweep` then scores the new
margin for conforming depths `delta` and thresholds without simulating again.

    python -m opgrasp.experiments.curv_study SET STORED.json.gz -o ROWS.json.gz   # replan + check
    python -m opgrasp.experiments.curv_study --sweep ROWS.json.gz [...] -o SWEEP.json
"""
from __future__ import annotations

import argparse
import dataclasses
import gzip
import json
import sys
import time

import numpy as np

from opgrasp.experiments.hold_study import keep_mask, read_rows

DEPTHS = (0.00005, 0.0001, 0.0002, 0.0003, 0.0005, 0.00075, 0.001, 0.0015, 0.002, 0.003)   # m, delta swept
THRESHOLDS = (0, 3, 5, 7, 10)
KEEPS = (10, 20)
SIGMAS = (0.0, 2.0)   # the curvatures as fitted, and discounted by 2 standard errors (a variant)


def object_rows(name: str, obj, stored: list[dict], seed: int = 0) -> tuple[list[dict], dict]:
    """`stored` (this object's hold_study rows, rank order) with the patch's inputs added, and
    how the replanned candidates compare with them."""
    from opgrasp.batch import planner_config
    from opgrasp.planner.config import SamplingConfig
    from opgrasp.planner.gripper import load_gripper
    from opgrasp.planner.patch import pad_shapes
    from opgrasp.planner.pipeline import plan
    from opgrasp.planner.rank import gravity_lever
    from opgrasp.planner.voxels import thin_per_voxel

    gripper = load_gripper("plate")
    config = dataclasses.replace(planner_config("paper", seed=seed, support=True, preset="everyday"),
                                 min_hold_margin=None, hold_curvature=False)
    sampling = SamplingConfig(points_count=obj.points_count or SamplingConfig().points_count)
    res = plan(obj, gripper=gripper, config=config, sampling=sampling, seed=seed).result
    n = len(res.grasps)
    check = {"object": name, "stored": len(stored), "replanned": n, "max_hold_diff": None}
    if n == 0 or n != len(stored):
        return [], check
    hold = res.hold if res.hold is not None else np.full(n, np.nan)
    check["max_hold_diff"] = float(np.max(np.abs(hold - [r["hold"] for r in stored])))
    c, i = res.candidates, res.index
    # The points the contact search used (pipeline.plan_cloud thins dense clouds the same way).
    keep = thin_per_voxel(res.cloud.points, res.hough.centroid, config.voxel_size, config.contact_max_points_per_voxel)
    shapes = pad_shapes(c.poses[i], c.widths[i], res.cloud.points[keep], res.cloud.normals[keep], gripper, config)
    poses = c.poses[i].copy()
    poses[:, :3, 3] += c.backoff[i][:, None] * poses[:, :3, 2]
    lever = gravity_lever(poses, obj.center_of_mass, (0.0, 0.0, 1.0))
    g = lambda a, d: np.round(np.asarray(a, dtype=float), d).tolist()   # compact: 0.01 /m, 10 um, 1 um
    rows = []
    for k, r in enumerate(stored):
        rows.append({"object": name, "rank": r["rank"], "pad_areas": g(c.areas[i[k]], 8),
                     "curvature": g(shapes["curvature"][k], 2), "extent": g(shapes["extent"][k], 5),
                     "error": g(shapes["error"][k], 2), "count": shapes["count"][k].astype(int).tolist(),
                     "lever": g(lever[k], 6), "friction": float(config.friction * gripper.max_grip_force)})
    return rows, check


def run(spec: str, stored_path: str, out: str, seed: int = 0) -> None:
    from opgrasp.batch import _load, resolve_objects
    stored = {}
    for r in read_rows(stored_path):
        stored.setdefault(r["object"], []).append(r)
    rows, checks = [], []
    t0, c0 = time.perf_counter(), time.process_time()
    for name, ref in resolve_objects(spec):
        these, check = object_rows(name, _load(ref, None), stored.get(name, []), seed)
        rows += these
        checks.append(check)
        print(f"{name}: {check} ({time.perf_counter() - t0:.0f} s)", flush=True)
    data = {"set": spec, "stored": stored_path, "seed": seed, "checks": checks, "rows": rows,
            "wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0}
    with gzip.open(out, "wt") as fh:
        json.dump(data, fh)


def read_joined(path: str) -> list[dict]:
    """A file `run` wrote (the patch's inputs per grasp) joined with the stored hold_study rows it
    names (outcomes, masses), by object and rank."""
    with gzip.open(path, "rt") as fh:
        data = json.load(fh)
    stored = {(r["object"], r["rank"]): r for r in read_rows(data["stored"])}
    return [{**stored[(r["object"], r["rank"])], **r} for r in data["rows"]]


def margins(rows: list[dict], depth: float | None, floor: float = 0.0015, sigmas: float = 0.0) -> np.ndarray:
    """(n,) the hold margin with the patch's torque radius at conforming depth `depth` (m; None:
    the area model, i.e. the stored margin recomputed), the torque radius' floor `floor` (m) and
    the curvatures taken `sigmas` standard errors smaller (a variant: 0 is what patch.py does)."""
    from opgrasp.planner.config import PlannerConfig
    from opgrasp.planner.patch import torque_radius
    from opgrasp.planner.rank import GRAVITY
    areas = np.array([r["pad_areas"] for r in rows])
    if depth is None:
        radius = np.sqrt(areas.min(axis=1) / np.pi)
    else:
        cfg = PlannerConfig(patch_depth=depth, patch_min_radius=floor)
        kappa = (np.array([r["curvature"] for r in rows], dtype=float)
                 - sigmas * np.nan_to_num(np.array([r["error"] for r in rows], dtype=float)))
        radius = torque_radius(kappa, np.array([r["extent"] for r in rows], dtype=float), areas, cfg)
    weight = np.array([r["mass"] for r in rows]) * GRAVITY
    friction = np.array([r["friction"] for r in rows])
    lever = np.array([r["lever"] for r in rows])
    torque = 2 * (2 / 3) * friction * radius / np.maximum(weight * lever, 1e-12)
    return np.minimum(torque, 2 * friction / np.maximum(weight, 1e-12))


def auc(score: np.ndarray, label: np.ndarray) -> float:
    """ROC AUC of `score` for `label` (Mann-Whitney, ties counted half)."""
    from scipy.stats import rankdata
    pos, neg = int(label.sum()), int((~label).sum())
    if pos == 0 or neg == 0:
        return float("nan")
    ranks = rankdata(score)
    return float((ranks[label].sum() - pos * (pos + 1) / 2) / (pos * neg))


def score(rows: list[dict], hold: np.ndarray, threshold: float, keep: int) -> dict:
    """As hold_study.score with the margins `hold`: share of kept grasps that lift, mean over
    objects and pooled."""
    names = np.array([r["object"] for r in rows])
    ok = np.array([r["success"] for r in rows])
    rates, kept, lifted = [], 0, 0
    for name in dict.fromkeys(names):
        sel = names == name
        m = keep_mask(hold[sel].copy(), threshold, keep)
        rates.append(ok[sel][m].mean())
        kept += int(m.sum())
        lifted += int(ok[sel][m].sum())
    return {"threshold": threshold, "keep": keep, "objects": len(rates), "grasps": kept,
            "mean": float(np.mean(rates)), "pooled": lifted / max(kept, 1)}


def sweep(paths: list[str], depths=DEPTHS) -> list[dict]:
    out = []
    for path in paths:
        rows = read_joined(path)
        ok = np.array([r["success"] for r in rows])
        for depth, sigmas in [(None, 0.0)] + [(d, s) for s in SIGMAS for d in depths]:
            hold = margins(rows, depth, sigmas=sigmas)
            for keep in KEEPS:
                for t in THRESHOLDS:
                    out.append({"file": path, "depth": depth, "sigmas": sigmas, "auc": auc(hold, ok),
                                **score(rows, hold, t, keep)})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("spec", nargs="*")
    ap.add_argument("-o", "--out")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--sweep", nargs="+")
    a = ap.parse_args(argv)
    if a.sweep:
        res = sweep(a.sweep)
        for r in res:
            d = "area" if r["depth"] is None else f"{1000 * r['depth']:.2f}mm"
            print(f"{r['file']} delta {d:>7} sig {r['sigmas']:g} auc {r['auc']:.3f} keep {r['keep']:2d} t {r['threshold']:3g}: "
                  f"grasps {r['grasps']:5d} mean {100 * r['mean']:.1f} pooled {100 * r['pooled']:.1f}")
        if a.out:
            with open(a.out, "w") as fh:
                json.dump(res, fh)
        return 0
    run(a.spec[0], a.spec[1], a.out, a.seed)
    return 0


if __name__ == "__main__":
    sys.exit(main())
