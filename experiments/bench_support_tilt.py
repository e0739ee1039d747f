"""Planner time and candidates on the everyday set with and without the tilt raise
(`PlannerConfig.support_tilt`, issue 9), same run.

    python -m opgrasp.experiments.bench_support_tilt [-o experiments/results/everyday/bench_support_tilt.json]

Per object: the best of `--repeat` plans of the same seeded cloud (seed 0, table as support), both
configs interleaved so that machine load hits them alike; numpy/BLAS threads pinned to 1.
"""
from __future__ import annotations

import dataclasses

# first: bench_everyday pins numpy/BLAS to one thread before anything imports numpy's planner users
from opgrasp.experiments.bench_everyday import TABLE, compare_configs, run
from opgrasp.planner.config import PlannerConfig


def configs() -> dict:
    base = dataclasses.replace(PlannerConfig(), support_plane=TABLE)
    return {"no_raise": dataclasses.replace(base, support_tilt=None), "support_tilt": base}


def bench(repeat: int = 3, names=None) -> dict:
    return compare_configs(configs(), "opgrasp.bench_support_tilt/1", repeat, names, ("candidates_raised",))


def main(argv=None) -> int:
    return run(__doc__, "experiments/results/everyday/bench_support_tilt.json", bench, argv)


if __name__ == "__main__":
    raise SystemExit(main())
