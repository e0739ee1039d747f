"""Planner scaling benchmark: end-to-end time of oriented clouds of the box from 10k to 5M points
(paper preset), the current tree against the previous implementation in the same run, with a plot.

    python -m opgrasp.experiments.bench_scaling [-o experiments/results/bench_scaling.json] [--baseline REV]

One core (numpy/BLAS threads pinned to 1). Each size is sampled once (seed 0) and planned
`--repeat` times per side; sides alternate per size in fresh interpreters
(`experiments/legacy.py`; baseline default `legacy.PREVIOUS`). Wall and process CPU time (the
CPU time includes the kernel's page faults, which is where glibc's fresh mmap per large block
went before `cloud.reuse_freed_memory`). Linearity: the slope of log(time) against log(points)
between consecutive sizes (wall and CPU), and the time per point relative to 100k points.
Writes the JSON and a PNG beside it.
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import json
import sys
import time
from pathlib import Path

SIZES = (10_000, 30_000, 100_000, 300_000, 1_000_000, 2_000_000, 5_000_000)


def worker(args: dict) -> dict:
    from opgrasp.planner.cloud import sample_cloud
    from opgrasp.planner.config import PlannerConfig, SamplingConfig
    from opgrasp.planner.objects import load_builtin
    from opgrasp.planner.pipeline import plan_cloud
    config = getattr(PlannerConfig, "paper", PlannerConfig)()    # the paper preset (older trees: the default)
    box = load_builtin("box")
    warm = sample_cloud(box.mesh, SamplingConfig(points_count=8400), seed=0)
    plan_cloud(warm, config=config, center_of_mass=box.center_of_mass)   # first-call costs out of the timings
    cloud = sample_cloud(box.mesh, SamplingConfig(points_count=args["points"]), seed=0)
    times, cpu, stages = [], [], []
    for _ in range(args["repeat"]):
        t, c = time.perf_counter(), time.process_time()
        r = plan_cloud(cloud, config=config, center_of_mass=box.center_of_mass)
        times.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
        stages.append(r.stats["seconds"])
    best = stages[min(range(len(times)), key=times.__getitem__)]
    return {"opgrasp_file": __import__("opgrasp").__file__, "times_s": times, "cpu_s": cpu, "stages_of_min": best,
            "candidates": r.stats["candidates"]}


def _slopes(points, seconds) -> list[dict]:
    import numpy as np
    out = []
    for i in range(len(points) - 1):
        out.append({"from": points[i], "to": points[i + 1],
                    "loglog_slope": float(np.log(seconds[i + 1] / seconds[i]) / np.log(points[i + 1] / points[i]))})
    return out


def bench(sizes=SIZES, repeat: int = 3, baseline: str | None = None) -> dict:
    from opgrasp.experiments.legacy import (PREVIOUS, current_package, git_revision, legacy_package, run_worker,
                                            summary)
    from opgrasp.machine import machine_info
    baseline = baseline or PREVIOUS
    sides = {"current": current_package(), "baseline": legacy_package(baseline)}
    rows = {side: [] for side in sides}
    load = [os.getloadavg()]
    for n in sizes:
        for side, package in sides.items():
            reps = repeat if n <= 1_000_000 else max(1, repeat - 1)
            r = run_worker(Path(__file__), {"points": n, "repeat": reps}, package)
            rows[side].append({"points": n, **summary(r["times_s"]), "cpu": summary(r["cpu_s"]),
                               "stages_of_min": r["stages_of_min"], "candidates": r["candidates"]})
        load.append(os.getloadavg())
    out = {"format": "opgrasp.bench_scaling/2", "units": "s", "threads": 1, "preset": "paper",
           "revisions": {"current": git_revision("HEAD"), "baseline": git_revision(baseline)}}
    for side, side_rows in rows.items():
        pts = [row["points"] for row in side_rows]
        secs = [row["min_s"] for row in side_rows]
        ref = secs[pts.index(100_000)] / 100_000 if 100_000 in pts else secs[0] / pts[0]
        for row in side_rows:
            row["per_point_vs_100k"] = row["min_s"] / row["points"] / ref
        out[side] = {"rows": side_rows, "slopes": _slopes(pts, secs),
                     "slopes_cpu": _slopes(pts, [row["cpu"]["min_s"] for row in side_rows])}
    out["speedup_min"] = {str(a["points"]): a["min_s"] / b["min_s"] for a, b in zip(rows["baseline"], rows["current"])}
    out["same_candidates"] = all(a["candidates"] == b["candidates"] for a, b in zip(rows["baseline"], rows["current"]))
    out["loadavg_1_5_15"] = [list(x) for x in load]
    out["machine"] = machine_info()
    return out


def plot(result: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10, 4))
    for side, style in (("current", "o-"), ("baseline", "s--")):
        rows = result[side]["rows"]
        pts = [r["points"] for r in rows]
        ax.loglog(pts, [r["min_s"] for r in rows], style, label=f"{side} ({result['revisions'][side]})")
        bx.semilogx(pts, [r["min_s"] / r["points"] * 1e6 for r in rows], style, label=side)
    rows = result["current"]["rows"]
    ax.loglog([rows[0]["points"], rows[-1]["points"]],
              [rows[-1]["min_s"] * rows[0]["points"] / rows[-1]["points"], rows[-1]["min_s"]], ":", color="gray",
              label="linear through the last point")
    ax.set(xlabel="oriented points (box)", ylabel="plan time, s (min of runs, one core)", title="planner end to end")
    bx.set(xlabel="oriented points (box)", ylabel="microseconds per point", title="time per point")
    ax.legend(fontsize=8)
    bx.legend(fontsize=8)
    load = result["loadavg_1_5_15"][0][0]
    fig.suptitle(f"{result['machine'].get('cpu', '')[:60]}, load average {load:.1f} at start", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--worker"]:
        print(json.dumps(worker(json.loads(argv[1]))))
        return
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", type=Path, default=Path("experiments/results/bench_scaling.json"))
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--sizes", type=int, nargs="*", default=list(SIZES))
    ap.add_argument("--baseline", default=None, help="git revision to compare with (default: legacy.PREVIOUS)")
    args = ap.parse_args(argv)
    result = bench(tuple(args.sizes), args.repeat, args.baseline)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(result, indent=1) + "\n")
    plot(result, args.output.with_suffix(".png"))
    for side in ("current", "baseline"):
        for row in result[side]["rows"]:
            print(f"{side:8s} {row['points']:>9d} points: min {row['min_s']:8.3f} s (cpu {row['cpu']['min_s']:7.3f})  "
                  f"median {row['median_s']:8.3f} s  per point vs 100k {row['per_point_vs_100k']:.2f}")
        print(side, "log-log slopes (wall):", [round(x["loglog_slope"], 2) for x in result[side]["slopes"]],
              "(cpu):", [round(x["loglog_slope"], 2) for x in result[side]["slopes_cpu"]])
    print("load", result["loadavg_1_5_15"])
    print(f"wrote {args.output} and {args.output.with_suffix('.png')}")


if __name__ == "__main__":
    main()
