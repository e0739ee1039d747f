"""CI regression of lift success: a change that makes grasps worse fails here.

Plans box and cylinder (seed 0), simulates the best 16 accepted grasps and up to 48 area-rejected
poses that clear the hand, under both protocols (experiments/regression.py), and compares with the
versioned baselines in tests/baselines.json.
"""
import json
from pathlib import Path

import pytest

from opgrasp.experiments.regression import OBJECTS, PROTOCOLS, regression_rates

BASELINES = json.loads((Path(__file__).parent / "baselines.json").read_text())


@pytest.fixture(scope="module")
def rates():
    return regression_rates(top=16, rejected=48, seed=0)   # 48: in practice every area-rejected pose that clears


@pytest.mark.parametrize("key", sorted(BASELINES["accepted"]))
def test_accepted_lift_success_does_not_regress(rates, key):
    got = rates[f"{key}/accepted"]
    assert got["n"] == 16
    assert got["success_rate"] >= BASELINES["accepted"][key] - BASELINES["tolerance"] - 1e-9, got


def _pooled(rates, protocol, kind):
    """Success over all trials of both objects (the cylinder has few area-rejected poses that clear)."""
    rows = [rates[f"{o}/{protocol}/{kind}"] for o in OBJECTS]
    n = sum(r["n"] for r in rows)
    assert n >= 8, rows
    return sum(r["success_rate"] * r["n"] for r in rows) / n


@pytest.mark.parametrize("protocol", BASELINES["discriminating_protocols"])
def test_the_area_criterion_discriminates_under_pulls(rates, protocol):
    accepted, rejected = _pooled(rates, protocol, "accepted"), _pooled(rates, protocol, "rejected")
    assert rejected <= accepted - BASELINES["min_margin_rejected"], (accepted, rejected)


@pytest.mark.parametrize("protocol", PROTOCOLS)
def test_accepted_grasps_lift_at_least_as_often_as_rejected(rates, protocol):
    assert _pooled(rates, protocol, "accepted") >= _pooled(rates, protocol, "rejected")
