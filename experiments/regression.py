"""The fixed, seeded lift-success subset that CI keeps (tests/test_regression.py): what users get.

Three groups, each a rate checked against an absolute floor (floors: tests/test_regression.py,
set from the seed-to-seed spread in experiments/results/study/regression_spread.json):
- `paper`: the paper objects planned in paper mode (`PlannerConfig.paper()` where it exists),
  their top-10 accepted grasps under both protocols (objects at their stated density);
- `everyday`: everyday objects at their real masses, planned by the default planner with the
  table known (`support_below`), validated top-1 and top-10 under the table protocol;
- `hard`: everyday objects whose unvalidated top choice slips, validated top-1 (planned at the
  object's real mass, as `opgrasp batch` plans it);
- `tail`: the lowest-ranked accepted grasps of the same objects under the float protocol's pulls:
  acceptance promises a grasp that holds, and the least good accepted grasps are where a planner
  that accepts too much (a threshold ignored) or a weaker hand (grip force halved) shows first.

`select_top` is the single place where the user's top-k is chosen: for the everyday objects the
planner's accepted grasps reordered by simulation-validated robust success (`opgrasp.sim.validate`).
"""
from __future__ import annotations

import numpy as np

PAPER = ("box", "cylinder", "box-quadric", "stacked-cylinders")
EVERYDAY = ("tea_box", "soda_can", "water_bottle", "toy_block", "jar", "pill_bottle")
# Where the planner's own top choice slips at the real mass (0 of 2 on each of seeds 0-4: a 0.6 kg
# hammer, a toothpaste tube) and the validated order finds one that lifts (2 of 2 on seed 0, 6 of
# 10 over seeds 0-4): the check that notices validation turned off.
HARD = ("hammer", "toothpaste")
TOP = 10
TAIL = 16
# Users get simulation-validated top-k (issue 9: `opgrasp run` validates by default) on the everyday
# objects; experiments/mutations.py turns this off to show the checks notice.
VALIDATE = True


def paper_config():
    """The paper's search: `PlannerConfig.paper()` once that preset exists, else today's default."""
    from opgrasp.planner.config import PlannerConfig
    return PlannerConfig.paper() if hasattr(PlannerConfig, "paper") else PlannerConfig()


def select_top(job, obj, k: int, protocol: str, workers: int = 1, validated: bool = False):
    """The k grasps a user gets first: the planner's ranking, or with `validated` (and VALIDATE)
    the accepted grasps reordered by simulated robust success (`opgrasp.sim.validate`, its default
    20 best x 8 perturbed trials, as `opgrasp run` does)."""
    g = job.grasps.subset(np.arange(int(job.grasps.accepted.sum())))
    if validated and VALIDATE:
        from opgrasp.sim.validate import reorder, validate
        g = reorder(g, validate(g, obj, job.gripper, protocol=protocol))
    return g.subset(np.arange(min(k, len(g))))


def select_tail(job, k: int):
    """The k lowest-ranked accepted grasps."""
    n = int(job.grasps.accepted.sum())
    return job.grasps.subset(np.arange(max(n - k, 0), n))


def _rate(trials) -> dict:
    return {"n": len(trials), "lifted": int(sum(t["success"] for t in trials)),
            "outcomes": {o: sum(t["outcome"] == o for t in trials) for o in sorted({t["outcome"] for t in trials})}}


def regression_rates(seed: int = 0, workers: int = 1, objects: tuple | None = None) -> dict:
    """{group/object/protocol/kind: {n, lifted, outcomes}} for the whole subset (seeded)."""
    from opgrasp.planner.everyday import load_everyday
    from opgrasp.planner.objects import load_builtin
    from opgrasp.planner.pipeline import plan
    from opgrasp.sim import simulate

    out = {}
    for name in PAPER if objects is None else [o for o in objects if o in PAPER]:
        job, obj = plan(name, seed=seed, config=paper_config()), load_builtin(name)
        for protocol in ("table", "float"):
            g = select_top(job, obj, TOP, protocol, workers)
            out[f"paper/{name}/{protocol}/top10"] = _rate(simulate(g, obj, job.gripper, protocol=protocol, workers=workers))
        if name in ("box", "cylinder"):
            out[f"tail/{name}/float/tail"] = _rate(simulate(select_tail(job, TAIL), obj, job.gripper, protocol="float",
                                                            workers=workers))
    for name in EVERYDAY if objects is None else [o for o in objects if o in EVERYDAY]:
        obj = load_everyday(name)
        job = plan(obj, seed=seed, support_below=True)   # at its real mass, as users plan it
        trials = simulate(select_top(job, obj, TOP, "table", workers, validated=True), obj, job.gripper, protocol="table",
                          workers=workers)
        out[f"everyday/{name}/table/top10"] = _rate(trials)
        out[f"everyday/{name}/table/top1"] = _rate(trials[:1])
        out[f"tail/{name}/float/tail"] = _rate(simulate(select_tail(job, TAIL), obj, job.gripper, protocol="float",
                                                        workers=workers))
    for name in HARD if objects is None else [o for o in objects if o in HARD]:
        obj = load_everyday(name)
        job = plan(obj, seed=seed, support_below=True)
        g = select_top(job, obj, 1, "table", workers, validated=True)
        out[f"hard/{name}/table/top1"] = _rate(simulate(g, obj, job.gripper, protocol="table", workers=workers))
    return out


def pooled(rates: dict, group: str, kind: str) -> tuple[int, int]:
    """(lifted, n) over every entry of a group and kind, e.g. ('everyday', 'top1')."""
    rows = [v for k, v in rates.items() if k.startswith(group + "/") and k.endswith("/" + kind)]
    return sum(r["lifted"] for r in rows), sum(r["n"] for r in rows)


def spread(seeds=(0, 1, 2, 3, 4), workers: int = 1) -> dict:
    """The pooled rates of every check over several planning seeds (sets the floors' margins)."""
    runs = {s: regression_rates(seed=s, workers=workers) for s in seeds}
    checks = {"paper_top10": ("paper", "top10"), "everyday_top10": ("everyday", "top10"),
              "everyday_top1": ("everyday", "top1"), "hard_top1": ("hard", "top1"), "tail": ("tail", "tail")}
    table = {}
    for name, (group, kind) in checks.items():
        vals = [pooled(r, group, kind) for r in runs.values()]
        rates = [a / n for a, n in vals if n]
        table[name] = {"per_seed": [list(v) for v in vals], "rates": rates, "min": min(rates), "mean": float(np.mean(rates)),
                       "sd": float(np.std(rates, ddof=1)) if len(rates) > 1 else 0.0}
    return {"seeds": list(seeds), "checks": table, "runs": {str(s): r for s, r in runs.items()}}


if __name__ == "__main__":
    import json
    import sys
    from pathlib import Path

    from opgrasp.machine import machine_info
    if "--spread" in sys.argv:
        data = {"machine": machine_info(), **spread()}
        path = Path(__file__).parent / "results" / "study" / "regression_spread.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(data, indent=1) + "\n")
        print(json.dumps(data["checks"], indent=1))
    else:
        print(json.dumps(regression_rates(), indent=1))
