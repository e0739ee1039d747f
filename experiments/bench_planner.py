"""Planner benchmark: per-stage time on the paper's box, end-to-end time against point count, each
against the previous implementation in the same run.

    python -m opgrasp.experiments.bench_planner [-o experiments/results/bench_planner.json] [--repeat 15]
                                                [--baseline REV]

One core (numpy/BLAS threads pinned to 1). The current tree (the committed HEAD) and the baseline
revision (`experiments/legacy.py`; default `ROUND3`, main before issue 12's third round)
run the same worker in fresh interpreters, alternating rounds so both see the same load; min and
median over all runs of wall and process CPU time, and the load average before and after. Cases:
`plan_cloud` on the box's 8,400 points with the paper preset, the paper's search alone and the
everyday default; `opgrasp.plan("box")` end to end (object, sampling, planning) with both
presets; 10k / 100k / 1M points (paper preset). The worker checks that both sides give the same
candidates (counts and poses). First-call cost: a fresh interpreter's first plan, with the numba
cache empty (compilation) and filled (loading). `goals_met` compares the current minima with
issue 12's targets; under load use the CPU minima.
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import hashlib
import json
import sys
import tempfile
import time
from pathlib import Path

GOALS = {"box_end_to_end_s": 0.020, "one_million_points_s": 0.5}
ROUND3 = "300ab5e"   # main before issue 12's third round (the branch point of `speed3`)
CASES = ("box_8400", "box_8400_paper_search", "box_8400_everyday_default")
COUNTS = ("points", "voxels_occupied", "voxels", "voxels_pruned", "candidates", "rejected")


def _digest(result) -> str:
    """Hash of the accepted poses rounded to 1e-9 m: equal plans give equal digests."""
    import numpy as np
    return hashlib.sha256(np.round(result.grasps.poses, 9).tobytes()).hexdigest()[:16]


def worker(args: dict) -> dict:
    """Measure with whichever `opgrasp` this interpreter imports (current or legacy)."""
    t0 = time.perf_counter()
    from opgrasp.planner.cloud import sample_cloud
    from opgrasp.planner.config import PlannerConfig, SamplingConfig
    from opgrasp.planner.objects import load_builtin
    from opgrasp.planner.pipeline import plan_cloud
    import_s = time.perf_counter() - t0
    box = load_builtin("box")
    cloud = sample_cloud(box.mesh, SamplingConfig(points_count=8400), seed=0)
    out = {"opgrasp_file": __import__("opgrasp").__file__, "import_s": import_s}
    # The paper's pipeline (issue 12's targets): PlannerConfig.paper(), which the legacy tree's
    # plain PlannerConfig() is; the everyday default (issue 9) is timed beside it.
    paper = getattr(PlannerConfig, "paper", PlannerConfig)
    t = time.perf_counter()
    first = plan_cloud(cloud, config=paper(), center_of_mass=box.center_of_mass)
    out["first_plan_s"] = time.perf_counter() - t
    if args.get("first_only"):
        return out
    configs = [("box_8400", paper()), ("box_8400_paper_search", paper(backoff=(0.0,)))]
    if hasattr(PlannerConfig, "paper"):
        configs.append(("box_8400_everyday_default", PlannerConfig()))
    for key, config in configs:
        runs = []
        for _ in range(args["repeat"]):
            t, c = time.perf_counter(), time.process_time()
            r = plan_cloud(cloud, config=config, center_of_mass=box.center_of_mass)
            runs.append({"wall_s": time.perf_counter() - t, "cpu_s": time.process_time() - c, **r.stats["seconds"]})
        out[key] = {"runs": runs, "counts": {k: r.stats[k] for k in COUNTS}, "digest": _digest(r)}
    import opgrasp
    out["plan_box_api"] = {}
    for key, config in (("paper", paper()), ("everyday_default", PlannerConfig())):
        opgrasp.plan("box", config=config)
        wall, cpu = [], []
        for _ in range(args["repeat"]):
            t, c = time.perf_counter(), time.process_time()
            job = opgrasp.plan("box", config=config)
            wall.append(time.perf_counter() - t)
            cpu.append(time.process_time() - c)
        out["plan_box_api"][key] = {"wall_s": wall, "cpu_s": cpu, "candidates": job.stats["candidates"],
                                    "digest": _digest(job.result)}
    out["end_to_end"] = []
    for n in args["sizes"]:
        c = sample_cloud(box.mesh, SamplingConfig(points_count=n), seed=0)
        times, cpu = [], []
        for _ in range(args["repeat"] if n <= 100_000 else args["repeat_large"]):
            t, cp = time.perf_counter(), time.process_time()
            r = plan_cloud(c, config=paper(), center_of_mass=box.center_of_mass)
            times.append(time.perf_counter() - t)
            cpu.append(time.process_time() - cp)
        out["end_to_end"].append({"points": n, "times_s": times, "cpu_s": cpu, "candidates": r.stats["candidates"],
                                  "stages": r.stats["seconds"], "digest": _digest(r)})
    del first
    return out


def _merge(rounds: list[dict]) -> dict:
    """Pool the rounds of one side: min / median over every run."""
    from opgrasp.experiments.legacy import summary
    out = {"opgrasp_file": rounds[0]["opgrasp_file"],
           "first_plan_in_worker": summary([r["first_plan_s"] for r in rounds])}
    for key in CASES:
        if key not in rounds[0]:
            continue
        runs = [run for r in rounds for run in r[key]["runs"]]
        names = [s for s in runs[0] if s not in ("wall_s", "cpu_s")]
        out[key] = {"total": summary([run["total"] for run in runs]), "wall": summary([run["wall_s"] for run in runs]),
                    "cpu": summary([run["cpu_s"] for run in runs]),
                    "stage_median_s": {s: summary([run[s] for run in runs])["median_s"] for s in names},
                    "stage_min_s": {s: min(run[s] for run in runs) for s in names},
                    "counts": rounds[0][key]["counts"], "digest": rounds[0][key]["digest"]}
    out["plan_box_api"] = {key: {"wall": summary([t for r in rounds for t in r["plan_box_api"][key]["wall_s"]]),
                                 "cpu": summary([t for r in rounds for t in r["plan_box_api"][key]["cpu_s"]]),
                                 "candidates": row["candidates"], "digest": row["digest"]}
                           for key, row in rounds[0].get("plan_box_api", {}).items()}
    out["end_to_end"] = [{"points": row["points"], **summary([t for r in rounds for t in r["end_to_end"][i]["times_s"]]),
                          "cpu": summary([t for r in rounds for t in r["end_to_end"][i].get("cpu_s", [])] or [float("nan")]),
                          "candidates": row["candidates"], "digest": row["digest"], "stages": row["stages"]}
                         for i, row in enumerate(rounds[0]["end_to_end"])]
    return out


def first_call(package: Path) -> dict:
    """A fresh interpreter's import and first plan: numba cache empty (compiles), then filled."""
    from opgrasp.experiments.legacy import run_worker
    cache = tempfile.mkdtemp(prefix="opgrasp-numba-cache-")
    env = {"NUMBA_CACHE_DIR": cache}
    cold = run_worker(Path(__file__), {"first_only": True}, package, env)
    warm = run_worker(Path(__file__), {"first_only": True}, package, env)
    return {"cold_cache": {k: cold[k] for k in ("import_s", "first_plan_s")},
            "warm_cache": {k: warm[k] for k in ("import_s", "first_plan_s")}}


def bench(repeat: int = 15, rounds: int = 3, sizes=(10_000, 100_000, 1_000_000), baseline: str | None = None) -> dict:
    from opgrasp.experiments.legacy import current_package, git_revision, legacy_package, run_worker
    from opgrasp.machine import machine_info
    baseline = baseline or ROUND3
    sides = {"current": current_package(), "baseline": legacy_package(baseline)}
    args = {"repeat": max(1, repeat // rounds), "repeat_large": 1, "sizes": list(sizes)}
    load = [os.getloadavg()]
    pooled = {side: [] for side in sides}
    for _ in range(rounds):                      # alternate, so both sides see the same load
        for side, package in sides.items():
            pooled[side].append(run_worker(Path(__file__), args, package))
        load.append(os.getloadavg())
    out = {"format": "opgrasp.bench_planner/2", "units": "s", "threads": 1,
           "revisions": {"current": git_revision("HEAD"), "baseline": git_revision(baseline)},
           "note": "current = the committed HEAD; baseline = the library at the "
                   "baseline revision, run by the same worker; min and median over every run of every round",
           **{side: _merge(r) for side, r in pooled.items()}}
    out["first_call_current"] = first_call(sides["current"])
    both = [key for key in CASES if key in out["current"] and key in out["baseline"]]
    apis = [key for key in out["current"]["plan_box_api"] if key in out["baseline"]["plan_box_api"]]
    out["same_results"] = {key: out["current"][key]["digest"] == out["baseline"][key]["digest"] for key in both}
    out["same_results"].update({f"plan_box_{key}": out["current"]["plan_box_api"][key]["digest"]
                                == out["baseline"]["plan_box_api"][key]["digest"] for key in apis})
    out["same_results"].update({f"points_{a['points']}": a["digest"] == b["digest"]
                                for a, b in zip(out["current"]["end_to_end"], out["baseline"]["end_to_end"])})
    ratio = (lambda a, b: b["min_s"] / a["min_s"])
    out["speedup_min"] = {key: ratio(out["current"][key]["total"], out["baseline"][key]["total"]) for key in both}
    out["speedup_min_cpu"] = {key: ratio(out["current"][key]["cpu"], out["baseline"][key]["cpu"]) for key in both}
    out["speedup_min_cpu"].update({f"plan_box_{key}": ratio(out["current"]["plan_box_api"][key]["cpu"],
                                                            out["baseline"]["plan_box_api"][key]["cpu"]) for key in apis})
    out["speedup_min_cpu"].update({f"points_{a['points']}": ratio(a["cpu"], b["cpu"])
                                   for a, b in zip(out["current"]["end_to_end"], out["baseline"]["end_to_end"])})
    out["goals"] = GOALS
    cur, million = out["current"], [r for r in out["current"]["end_to_end"] if r["points"] == 1_000_000]
    out["goals_met"] = {
        **{f"plan_box_{key}_wall": row["wall"]["min_s"] <= GOALS["box_end_to_end_s"] for key, row in cur["plan_box_api"].items()},
        **{f"plan_box_{key}_cpu": row["cpu"]["min_s"] <= GOALS["box_end_to_end_s"] for key, row in cur["plan_box_api"].items()},
        **({"one_million_points_wall": million[0]["min_s"] <= GOALS["one_million_points_s"],
            "one_million_points_cpu": million[0]["cpu"]["min_s"] <= GOALS["one_million_points_s"]} if million else {})}
    out["loadavg_1_5_15"] = [list(x) for x in load]
    out["machine"] = machine_info()
    return out


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--worker"]:
        print(json.dumps(worker(json.loads(argv[1]))))
        return
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--output", default="experiments/results/bench_planner.json")
    parser.add_argument("--repeat", type=int, default=15, help="runs per case and side, over all rounds")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--baseline", default=None, help=f"git revision to compare with (default: {ROUND3})")
    parser.add_argument("--sizes", type=int, nargs="*", default=[10_000, 100_000, 1_000_000])
    args = parser.parse_args(argv)
    result = bench(args.repeat, args.rounds, tuple(args.sizes), baseline=args.baseline)
    Path(args.output).parent.mkdir(parents=True, exist_ok=True)
    Path(args.output).write_text(json.dumps(result, indent=1) + "\n")
    for side in ("current", "baseline"):
        for key in CASES:
            if key not in result[side]:
                continue
            t, c = result[side][key]["total"], result[side][key]["cpu"]
            print(f"{side:8s} {key:26s} min {t['min_s'] * 1000:7.1f} ms (cpu {c['min_s'] * 1000:6.1f})  median {t['median_s'] * 1000:7.1f} ms  "
                  + ", ".join(f"{k} {v * 1000:.1f}" for k, v in result[side][key]["stage_median_s"].items()))
        for key, row in result[side]["plan_box_api"].items():
            print(f"{side:8s} plan('box') {key:16s} min {row['wall']['min_s'] * 1000:7.1f} ms (cpu {row['cpu']['min_s'] * 1000:6.1f})"
                  f"  median {row['wall']['median_s'] * 1000:7.1f} ms")
        for row in result[side]["end_to_end"]:
            print(f"{side:8s} {row['points']:>9d} points: min {row['min_s'] * 1000:8.1f} ms (cpu {row['cpu']['min_s'] * 1000:8.1f})"
                  f"  median {row['median_s'] * 1000:8.1f} ms")
    print("speed-up (cpu min):", {k: round(v, 2) for k, v in result["speedup_min_cpu"].items()})
    print("goals met:", result["goals_met"])
    print("first call (current):", result["first_call_current"])
    print("same results:", result["same_results"], " load:", result["loadavg_1_5_15"])
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
