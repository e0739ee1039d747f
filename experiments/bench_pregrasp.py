"""Planner time and candidates on the everyday set: the fully open hand against each pre-grasp order
(issue 9), same run.

    python -m opgrasp.experiments.bench_pregrasp [-o experiments/results/everyday/bench_pregrasp.json]

Per object: the best of `--repeat` plans of the same seeded cloud (seed 0, table as support), all
configs interleaved so that machine load hits them alike; numpy/BLAS threads pinned to 1.
"""
from __future__ import annotations

import dataclasses

# first: bench_everyday pins numpy/BLAS to one thread before anything imports numpy's planner users
from opgrasp.experiments.bench_everyday import TABLE, compare_configs, run
from opgrasp.planner.config import PREGRASP_ORDERS, PlannerConfig


def configs() -> dict:
    base = dataclasses.replace(PlannerConfig(), support_plane=TABLE)
    out = {"fully_open": dataclasses.replace(base, pregrasp_margin=None)}
    out.update({order: dataclasses.replace(base, pregrasp_order=order) for order in PREGRASP_ORDERS})
    return out


def bench(repeat: int = 3, names=None) -> dict:
    return compare_configs(configs(), "opgrasp.bench_pregrasp/1", repeat, names, ("candidates_pregrasp",))


def main(argv=None) -> int:
    return run(__doc__, "experiments/results/everyday/bench_pregrasp.json", bench, argv)


if __name__ == "__main__":
    raise SystemExit(main())
