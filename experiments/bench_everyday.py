"""Planner time on the everyday set, the default (issue 9) against the paper preset, same run.

    python -m opgrasp.experiments.bench_everyday [-o experiments/results/everyday/bench_planner.json]

Per object: the best of `--repeat` plans of the same seeded cloud (seed 0, table as support),
both configs interleaved so that machine load hits both alike; numpy/BLAS threads pinned to 1.
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import dataclasses
import json
from pathlib import Path

from opgrasp.machine import machine_info
from opgrasp.planner.cloud import sample_cloud
from opgrasp.planner.config import PlannerConfig, SamplingConfig
from opgrasp.planner.everyday import everyday_names, load_everyday
from opgrasp.planner.pipeline import plan_cloud

TABLE = (0.0, 0.0, 1.0, 0.0)


def best_plans(configs: dict, repeat: int = 3, names=None) -> list:
    """Per everyday object: (name, {key: the fastest of `repeat` PlanResults}) of the same seeded
    cloud (seed 0), the configs interleaved so that machine load hits them alike."""
    rows = []
    for name in names or everyday_names():
        obj = load_everyday(name)
        cloud = sample_cloud(obj.mesh, SamplingConfig(), seed=0)
        best = {k: None for k in configs}
        for _ in range(repeat):
            for key, config in configs.items():
                r = plan_cloud(cloud, config=config, center_of_mass=obj.center_of_mass, mass=obj.mass)
                if best[key] is None or r.stats["seconds"]["total"] < best[key].stats["seconds"]["total"]:
                    best[key] = r
        rows.append((name, best))
    return rows


def compare_configs(configs: dict, fmt: str, repeat: int = 3, names=None, extra_stats=()) -> dict:
    """The benchmark file for `configs` ({key: PlannerConfig}) over the everyday set: per object the
    fastest plan's seconds, candidates and `extra_stats`, and the totals per config."""
    rows = [{"name": name, **{k: {"seconds": r.stats["seconds"], "candidates": r.stats["candidates"],
                                  **{s: r.stats.get(s, 0) for s in extra_stats}}
                              for k, r in best.items()}}
            for name, best in best_plans(configs, repeat, names)]
    total = {k: round(sum(row[k]["seconds"]["total"] for row in rows), 4) for k in configs}
    search = {k: round(sum(row[k]["seconds"]["search"] for row in rows), 4) for k in configs}
    covered = {k: sum(row[k]["candidates"] > 0 for row in rows) for k in configs}
    return {"format": fmt, "repeat": repeat, "total_seconds": total, "search_seconds": search,
            "objects_with_candidates": covered, "load_average": list(os.getloadavg()),
            "objects": rows, "machine": machine_info()}


def run(doc: str, default_output: str, bench, argv=None) -> int:
    """The command line shared by the everyday planner benchmarks: run `bench(repeat)`, write JSON."""
    p = argparse.ArgumentParser(description=doc.splitlines()[0])
    p.add_argument("-o", "--output", default=default_output)
    p.add_argument("--repeat", type=int, default=3)
    args = p.parse_args(argv)
    out = bench(args.repeat)
    Path(args.output).parent.mkdir(parents=True, exist_ok=True)
    Path(args.output).write_text(json.dumps(out, indent=1))
    print(json.dumps({k: out[k] for k in ("total_seconds", "search_seconds", "objects_with_candidates",
                                          "load_average")}))
    return 0


def bench(repeat: int = 3, names=None) -> dict:
    configs = {"default": dataclasses.replace(PlannerConfig(), support_plane=TABLE),
               "paper": PlannerConfig.paper(support_plane=TABLE)}
    return compare_configs(configs, "opgrasp.bench_everyday/1", repeat, names)


def main(argv=None) -> int:
    return run(__doc__, "experiments/results/everyday/bench_planner.json", bench, argv)


if __name__ == "__main__":
    raise SystemExit(main())
