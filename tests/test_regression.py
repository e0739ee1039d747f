"""CI regression of lift success: a change that makes grasps worse fails here.

Plans box and cylinder (seed 0), simulates the best 16 accepted grasps and 16 area-rejected poses
that clear the hand, under both protocols (experiments/regression.py), and compares with the
versioned baselines in tests/baselines.json.
"""
import json
from pathlib import Path

import numpy as np
import pytest

from opgrasp.experiments.regression import OBJECTS, PROTOCOLS, regression_rates

BASELINES = json.loads((Path(__file__).parent / "baselines.json").read_text())


@pytest.fixture(scope="module")
def rates():
    return regression_rates(top=16, rejected=16, seed=0)


@pytest.mark.parametrize("key", sorted(BASELINES["accepted"]))
def test_accepted_lift_success_does_not_regress(rates, key):
    got = rates[f"{key}/accepted"]
    assert got["n"] == 16
    assert got["success_rate"] >= BASELINES["accepted"][key] - BASELINES["tolerance"], got


@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_the_area_criterion_discriminates(rates, protocol):
    accepted = np.mean([rates[f"{o}/{protocol}/accepted"]["success_rate"] for o in OBJECTS])
    rejected = np.mean([rates[f"{o}/{protocol}/rejected"]["success_rate"] for o in OBJECTS])
    assert all(rates[f"{o}/{protocol}/rejected"]["n"] >= 8 for o in OBJECTS)
    assert rejected <= accepted - BASELINES["min_margin_rejected"], (accepted, rejected)
