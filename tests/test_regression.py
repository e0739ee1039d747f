"""CI regression of what users get: a change that makes grasps worse fails here.

The subset (experiments/regression.py, seed 0): the paper objects in paper mode, top 10 under
both protocols; six everyday objects at their real masses, planned with the table known, top 1
and top 10 under the table protocol; the 16 lowest-ranked accepted grasps of eight of them under
the float protocol's pulls. Every rate is checked against an absolute floor set from the spread
over five planning seeds (experiments/results/study/regression_spread.json), so a change that only
redraws the noise passes, and above what each mutation in experiments/mutations.py gives
(experiments/results/study/mutations.md).
"""
import json
import os

import pytest

from opgrasp.experiments.regression import EVERYDAY, HARD, PAPER, TAIL, TOP, pooled, regression_rates

# Planning seeds 0-4 (experiments/results/study/regression_spread.json; pad contact points, real
# masses, the thin-feature default planner with validated everyday top-k): paper top-10 75-79 of 80
# (mean 0.965, sd 0.021), everyday top-10 59-60 of 60, top-1 6/6 on every seed, the tail 67-80 of
# 128 (mean 0.583, sd 0.038). Each floor sits below every clean seed; what each mutation gives on
# seed 0 is in experiments/results/study/mutations.md.
FLOORS = {
    ("paper", "top10"): 0.90,      # 80 trials, needs 72: mean - 3 sd
    ("everyday", "top10"): 0.95,   # 60 trials, needs 57
    ("everyday", "top1"): 5 / 6,   # 6 trials: at most one top choice may drop
    # 128 trials, needs 77. With the pads' points 0.25 mm proud (branch paperfloat) the clean tail
    # rose: seeds 0-4 gave 89, 84, 83, 82, 92 (mean 0.672, sd 0.034; 0.5 mm: 80, 74, 77, 67, 75), so
    # the old floor 0.50 let area_threshold_ignored (64/128 on seed 0) pass. mean - 2 sd = 0.605.
    ("tail", "tail"): 0.60,
    # hammer + toothpaste, validated top-1: 2/2 on seed 0 (seeds 0-4: 2, 1, 1, 2, 0), unvalidated
    # 0/2 on every seed. The floor is set for seed 0: a planner change that redraws the noise can
    # trip it (seed 4 would), which is the price of a check that sees validation turned off.
    ("hard", "top1"): 0.5,
}


@pytest.fixture(scope="module")
def rates():
    out = regression_rates(seed=0)
    dump = os.environ.get("OPGRASP_REGRESSION_DUMP")   # experiments/mutations.py reads the rates here
    if dump:
        with open(dump, "w") as f:
            json.dump(out, f)
    return out


def test_subset_is_complete(rates):
    """Every object still yields its full sample: fewer candidates is a planner change to look at."""
    short = {k: v["n"] for k, v in rates.items()
             if v["n"] < {"top10": TOP, "top1": 1, "tail": TAIL}[k.rsplit("/", 1)[1]]}
    assert not short, short


@pytest.mark.parametrize("group,kind", sorted(FLOORS))
def test_lift_rate_above_floor(rates, group, kind):
    lifted, n = pooled(rates, group, kind)
    expected = {"paper": len(PAPER) * 2 * TOP, "everyday": len(EVERYDAY) * (TOP if kind == "top10" else 1),
                "hard": len(HARD), "tail": (2 + len(EVERYDAY)) * TAIL}[group]
    assert n > 0.75 * expected, (group, kind, n)      # the rate rests on most of the designed trials
    assert lifted / n >= FLOORS[group, kind] - 1e-9, (group, kind, lifted, n,
                                                      {k: v["outcomes"] for k, v in rates.items() if k.startswith(group)})


def test_no_collision_in_what_users_get(rates):
    """The hand never hits the object or the table on the way into a top-10 grasp."""
    hits = {k: v["outcomes"]["collision"] for k, v in rates.items()
            if k.endswith("/top10") and v["outcomes"].get("collision")}
    assert not hits, hits
