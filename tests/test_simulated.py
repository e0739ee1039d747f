"""The simulator as a criterion (experiments/simulated.py): scores, fresh draws, AUCs on known data."""
import numpy as np
import pytest

from opgrasp.experiments import simulated
from opgrasp.experiments.study import StudyConfig, trial_poses


def test_pose_scores_are_the_lift_share_and_the_validators_order():
    outcomes = [["lifted", "slipped", "lifted", "dropped"], ["lifted"] * 4, ["slipped", "lifted", "lifted", "lifted"]]
    assert simulated.pose_scores(outcomes).tolist() == [0.5, 1.0, 0.75]
    assert simulated.pose_scores(outcomes, m=1).tolist() == [1.0, 1.0, 0.0]
    assert simulated.pose_scores(outcomes, m=2).tolist() == [0.5, 1.0, 0.5]
    # shipped: the unperturbed trial 0 first (a failed one ranks after every lifted one), then the share
    shipped = simulated.pose_scores(outcomes, shipped=True)
    assert shipped.tolist() == [1.5, 2.0, 0.75] and shipped[2] < shipped[0]


def test_scoring_draws_are_seeded_and_not_the_studys():
    cfg = StudyConfig()
    pose = np.eye(4)
    o = {"object": "box", "set": "paper", "poses": [pose, pose]}
    a, b = simulated.scoring_poses(o, cfg, 5), simulated.scoring_poses(o, cfg, 5)
    assert a.shape == (2, 5, 4, 4) and np.array_equal(a, b)
    study = np.array(trial_poses(o, cfg))                          # the study's own 3 per pose
    assert not np.isclose(a[0, :3, :3, 3], study[:3, :3, 3]).any()
    # the draws have the study's spread: sigma 2.5 mm per axis over 10 x 200 draws
    many = simulated.scoring_poses({**o, "poses": [pose] * 10}, cfg, 200)
    assert np.std(many[..., :3, 3]) == pytest.approx(cfg.hand_position_sigma, rel=0.05)


def test_analyse_scores_each_regime_held_out_on_both_folds():
    objects = ["a", "b", "c", "d"]
    # 4 objects x 2 poses x 3 trials, one regime; pose 0 always lifts, pose 1 never
    rows = [(o, p, t) for o in objects for p in (0, 1) for t in range(3)]
    cols = {"object": [r[0] for r in rows], "pose": [r[1] for r in rows], "regime": ["r1"] * len(rows),
            "outcome": ["lifted" if r[1] == 0 else "slipped" for r in rows]}
    good = {f"{o}|r1": [["lifted"] * 4, ["slipped"] * 4] for o in objects}
    shipped = {f"{o}|shipped": [["lifted"] * 4, ["lifted"] * 4] for o in objects}   # blind: everything holds
    report = {"config": {"seed": 0, "bootstrap": 50}, "summary": {"band": ["r1"]}, "folds": [["a", "b"], ["c", "d"]]}
    a = simulated.analyse(cols, report, {**good, **shipped}, trials=4)
    e = a["regimes"]["r1"]
    assert e["auc"]["sim_regime"]["auc"] == 1.0 and e["folds"]["sim_regime"] == [1.0, 1.0]
    assert e["auc"]["sim_shipped"]["auc"] == 0.5
    assert e["by_trials"] == {"1": 1.0, "2": 1.0, "4": 1.0}
    assert a["goal_met"] and a["goal_regimes"] == ["r1"]
    # the scores turned upside down: AUC 0 and the goal not met
    bad = {k: v[::-1] for k, v in good.items()}
    b = simulated.analyse(cols, report, {**bad, **shipped}, trials=4)
    assert b["regimes"]["r1"]["auc"]["sim_regime"]["auc"] == 0.0 and not b["goal_met"]
    assert "**met**" in "\n".join(simulated.render(a)) and "**not met**" in "\n".join(simulated.render(b))
