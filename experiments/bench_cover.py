"""Planner time and candidates on the everyday set with and without issue 9's coverage additions
(fallback partners, the offer band), same run.

    python -m opgrasp.experiments.bench_cover [-o experiments/results/everyday/cover/bench_cover.json]

Per object: the best of `--repeat` plans of the same seeded cloud (seed 0, table as support), the
configs interleaved so that machine load hits them alike; numpy/BLAS threads pinned to 1.
"""
from __future__ import annotations

import dataclasses

# first: bench_everyday pins numpy/BLAS to one thread before anything imports numpy's planner users
from opgrasp.experiments.bench_everyday import TABLE, compare_configs, run
from opgrasp.planner.config import PlannerConfig


def configs() -> dict:
    base = dataclasses.replace(PlannerConfig(), support_plane=TABLE)
    return {"without": dataclasses.replace(base, opposing_fallback_angle=None, offer_tolerance=None),
            "default": base}


def bench(repeat: int = 3, names=None) -> dict:
    return compare_configs(configs(), "opgrasp.bench_cover/1", repeat, names, ("candidates_fallback",))


def main(argv=None) -> int:
    return run(__doc__, "experiments/results/everyday/cover/bench_cover.json", bench, argv)


if __name__ == "__main__":
    raise SystemExit(main())
