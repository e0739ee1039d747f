"""experiments/heldout.py: patch radii and lever recovered from recorded margins, and the held-out
analysis on synthetic trials whose outcome is set by a known rule."""
import numpy as np
import pytest

from opgrasp.errors import OpgraspError
from opgrasp.experiments.heldout import (analyse_heldout, friction_reversals, pose_geometry, predictor_table,
                                        render_heldout)
from opgrasp.experiments.study import StudyConfig, torque_margin

CFG = StudyConfig(frictions=(0.3, 1.0), grip_forces=(5.0, 20.0), mass_scales=(1.0,), bootstrap=50, band=(0.2, 0.8))
REGIMES = {r["name"]: r for r in CFG.regimes()}
MASSES = {"a": 0.1, "b": 0.2, "c": 0.3, "d": 0.4}


def _trials(rule):
    """Every object x 6 poses x every regime; radius sum and lever known; outcome = rule(...)."""
    cols = {k: [] for k in ("object", "pose", "trial", "regime", "outcome", "area_cloud", "torque_margin", "com_distance")}
    truth = []
    for oi, (o, mass) in enumerate(MASSES.items()):
        for p in range(6):
            radius, lever = 0.01 + 0.002 * p, 0.005 * (p + oi)
            for k, r in REGIMES.items():
                m = mass * r["mass_scale"]
                cols["object"].append(o)
                cols["pose"].append(p)
                cols["trial"].append(0)
                cols["regime"].append(k)
                cols["area_cloud"].append(0.5)
                cols["com_distance"].append(2 * lever)
                cols["torque_margin"].append(torque_margin(r["friction"], r["grip_force"], (radius, 0.0), m, lever))
                cols["outcome"].append("lifted" if rule(lever, radius) else "slipped")
                truth.append((radius, lever))
    return cols, np.array(truth)


def test_radius_and_lever_are_recovered_exactly_from_the_margins():
    cols, truth = _trials(lambda lever, radius: True)
    radius, lever = pose_geometry(cols, MASSES, REGIMES)
    assert radius == pytest.approx(truth[:, 0], abs=1e-12) and lever == pytest.approx(truth[:, 1], abs=1e-12)
    recorded = dict(cols, radius_sum=list(truth[:, 0] + 1), lever=list(truth[:, 1]))
    assert pose_geometry(recorded, MASSES, REGIMES)[0] == pytest.approx(truth[:, 0] + 1)   # recorded columns win
    broken = dict(cols, torque_margin=list(np.asarray(cols["torque_margin"]) + np.arange(len(truth)) * 1e-3))
    with pytest.raises(OpgraspError, match="rerun"):
        pose_geometry(broken, MASSES, REGIMES)


def test_predictors_are_the_stated_ratios():
    cols, truth = _trials(lambda lever, radius: True)
    t = predictor_table(cols, MASSES, REGIMES)
    i = 7                               # object a, pose 1, regime mu1_F20 (order of CFG.regimes())
    r = REGIMES[cols["regime"][i]]
    m = MASSES[cols["object"][i]]
    assert t["torque_ratio"][i] == pytest.approx(np.log(r["friction"] * r["grip_force"] * truth[i, 0]
                                                        / (m * 9.81 * truth[i, 1])))
    assert t["pull_ratio"][i] == pytest.approx(np.log(2 * r["friction"] * r["grip_force"] / (m * 9.81)))
    assert t["hold_ratio"][i] == min(t["torque_ratio"][i], t["pull_ratio"][i])
    assert t["lever"][i] == pytest.approx(-truth[i, 1])
    # rank.py's hold: 2 pads x (2/3) mu F R over m g x lever, R the disc of half a pad (area_cloud 0.5)
    disc = np.sqrt(0.5 * 0.025 * 0.05 / np.pi)
    grip = r["friction"] * r["grip_force"]
    torque, pull = 2 * (2 / 3) * grip * disc / (m * 9.81 * truth[i, 1]), 2 * grip / (m * 9.81)
    assert t["rank_hold_lever"][i] == pytest.approx(min(torque, pull)) == pytest.approx(pull)
    assert t["rank_hold"][i] == pytest.approx(torque / 2)          # its lever, the COM distance, is 2 d here


def test_a_lever_rule_is_found_held_out_and_reported():
    cols, _ = _trials(lambda lever, radius: lever < 0.0125)
    report = {"objects": {o: {"mass_kg": m} for o, m in MASSES.items()}, "folds": [["a", "c"], ["b", "d"]]}
    h = analyse_heldout(cols, report, CFG)
    assert h["band"] == list(REGIMES)                      # success 6/24 in every regime (p + object index <= 2)
    for e in h["regimes"].values():
        assert e["auc"]["lever"]["auc"] == 1.0            # the rule itself
        assert e["auc"]["area_cloud"]["auc"] == 0.5       # constant: no information
        assert e["auc"]["hold_model"]["auc"] > 0.95       # learnt without the scored object
        assert e["pose_ceiling"] == 1.0
        assert e["by_failure"]["slipped"]["count"] == 18
    assert h["goal_regimes"] == list(REGIMES)
    text = "\n".join(render_heldout(h))
    assert "leave-one-object-out" in text and "**met**" in text


def test_friction_reversals_count_lifts_lost_to_more_friction():
    # one pose, two trials; regimes of CFG: (mu 0.3, 1.0) x (F 5, 20)
    outcome = {("mu0.3_F5_m1", 0): "lifted", ("mu1_F5_m1", 0): "slipped",     # lost to friction
               ("mu0.3_F5_m1", 1): "lifted", ("mu1_F5_m1", 1): "lifted",
               ("mu0.3_F20_m1", 0): "dropped", ("mu1_F20_m1", 0): "lifted",   # gained: not counted
               ("mu0.3_F20_m1", 1): "lifted", ("mu1_F20_m1", 1): "collision"}  # set apart: not counted
    cols = {"object": [], "pose": [], "trial": [], "regime": [], "outcome": []}
    for (k, t), res in outcome.items():
        for name, v in (("object", "a"), ("pose", 0), ("trial", t), ("regime", k), ("outcome", res)):
            cols[name].append(v)
    assert friction_reversals(cols, CFG) == {"lifted_at_lower": 3, "failed_at_higher": {"slipped": 1}}
