"""Planner time and candidates on the everyday set with and without issue 9's coverage additions
(fallback partners, the offer band), same run.

    python -m opgrasp.experiments.bench_cover [-o experiments/results/everyday/cover/bench_cover.json]

Per object: the best of `--repeat` plans of the same seeded cloud (seed 0, table as support), the
configs interleaved so that machine load hits them alike; numpy/BLAS threads pinned to 1.
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse
import dataclasses
import json
from pathlib import Path

from opgrasp.experiments.bench_everyday import TABLE, best_plans
from opgrasp.machine import machine_info
from opgrasp.planner.config import PlannerConfig


def configs() -> dict:
    base = dataclasses.replace(PlannerConfig(), support_plane=TABLE)
    return {"without": dataclasses.replace(base, opposing_fallback_angle=None, offer_tolerance=None),
            "default": base}


def bench(repeat: int = 3, names=None) -> dict:
    cfgs = configs()
    rows = [{"name": name, **{k: {"seconds": r.stats["seconds"], "candidates": r.stats["candidates"],
                                  "candidates_fallback": r.stats.get("candidates_fallback", 0)}
                              for k, r in best.items()}}
            for name, best in best_plans(cfgs, repeat, names)]
    total = {k: round(sum(row[k]["seconds"]["total"] for row in rows), 4) for k in cfgs}
    search = {k: round(sum(row[k]["seconds"]["search"] for row in rows), 4) for k in cfgs}
    covered = {k: sum(row[k]["candidates"] > 0 for row in rows) for k in cfgs}
    return {"format": "opgrasp.bench_cover/1", "repeat": repeat, "total_seconds": total,
            "search_seconds": search, "objects_with_candidates": covered,
            "load_average": list(os.getloadavg()), "objects": rows, "machine": machine_info()}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("-o", "--output", default="experiments/results/everyday/cover/bench_cover.json")
    p.add_argument("--repeat", type=int, default=3)
    args = p.parse_args(argv)
    out = bench(args.repeat)
    Path(args.output).parent.mkdir(parents=True, exist_ok=True)
    Path(args.output).write_text(json.dumps(out, indent=1))
    print(json.dumps({k: out[k] for k in ("total_seconds", "search_seconds", "objects_with_candidates",
                                          "load_average")}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
