"""experiments/reached.py: contact geometry at the reached pose on known geometry, and the
planned-against-reached analysis on synthetic trials whose outcome is set by a known rule."""
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from opgrasp.errors import OpgraspError
from opgrasp.experiments import reached
from opgrasp.experiments.study import StudyConfig, closed_patches, patch_radius, torque_margin
from opgrasp.planner.config import PlannerConfig
from opgrasp.planner.gripper import load_gripper

GRIPPER = load_gripper("plate")

from test_study import slab  # noqa: E402,F401  (the 6 cm slab fixture, shared)




def _object(slab, pose, com=(0.0, 0.02, 0.0)):
    return {"object": "slab", "set": "everyday", "poses": np.array([pose]), "gripper": GRIPPER,
            "config": PlannerConfig(), "obj": SimpleNamespace(center_of_mass=np.array(com)), "true": slab, "cloud": slab}


def test_closed_pads_recentre_between_the_faces(slab):
    pose = np.eye(4)
    pose[0, 3] = 0.01                                   # the hand 1 cm off centre along its closing axis
    centred, width = reached.closed_pads(pose, slab.points, GRIPPER)
    assert centred[:3, 3] == pytest.approx([0.0, 0.0, 0.0], abs=1e-3) and width == pytest.approx(0.06, abs=1e-3)
    away = np.eye(4)
    away[1, 3] = 0.5                                    # the pads' footprint beside the slab: nothing to close on
    assert reached.closed_pads(away, slab.points, GRIPPER) is None


def test_without_hand_error_the_reached_pose_is_the_planned_one(slab):
    cfg = StudyConfig(hand_position_sigma=0.0, hand_rotation_sigma=0.0, trials_per_pose=2)
    rows = reached.trial_features(_object(slab, np.eye(4)), cfg)
    assert rows["pose"] == [0, 0] and rows["trial"] == [0, 1]
    patches, _ = closed_patches(np.eye(4), slab.points, slab.normals, GRIPPER, 0.0025, 0.005)
    for j in range(2):
        assert rows["area_mesh"][j] == pytest.approx(1.0) and rows["area_cloud"][j] > 0.95   # both pads full
        assert rows["radius_sum"][j] == pytest.approx(patch_radius(patches[0]) + patch_radius(patches[1]))
        assert rows["radius_tight"][j] == pytest.approx(rows["radius_sum"][j])   # flat on the face: all within 0.5 mm
        assert rows["lever"][j] == pytest.approx(0.02) and rows["wedge"][j] == pytest.approx(0.0, abs=1e-6)


def test_a_tilted_pad_touches_with_its_edge(slab):
    """Pads turned 5 deg about their width axis: the face is within 2.5 mm over 28.6 mm of the 50 mm
    pad (6 of 10 rows of 5 mm cells) and within 0.5 mm over 5.7 mm only (1-2 rows)."""
    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_euler("y", 5, degrees=True).as_matrix()
    cfg = StudyConfig(hand_position_sigma=0.0, hand_rotation_sigma=0.0, trials_per_pose=1)
    rows = reached.trial_features(_object(slab, pose), cfg)
    assert 0.5 <= rows["area_mesh"][0] <= 0.7
    tight, _ = closed_patches(pose, slab.points, slab.normals, GRIPPER, 0.0005, 0.005)
    for side, p in zip((-1, 1), tight):                  # the last row of the pad's 5 cells across, and part of one more
        assert 5 <= len(p) <= 10 and np.all(-side * p[:, 2] >= 0.015)
    # r0 + r1 by hand: one full row, mean |y| = 6 mm a pad; two rows, mean hypot(y, 2.5 mm) = 6.86 mm a pad
    assert 0.012 - 1e-9 <= rows["radius_tight"][0] <= 0.0138
    assert rows["radius_tight"][0] < 0.7 * rows["radius_sum"][0]                          # 6 rows: 20.8 mm


def test_expand_aligns_trials_and_refuses_a_missing_one():
    feats = {k: [0.0, 0.0] for k in reached.FEATURES}
    feats["lever"] = [0.01, 0.02]
    table = {"object": ["a", "a"], "pose": [0, 0], "trial": [0, 1], **feats}
    cols = {"object": ["a", "a", "a"], "pose": [0, 0, 0], "trial": [1, 0, 1]}
    assert reached.expand(table, cols)["lever"] == pytest.approx([0.02, 0.01, 0.02])
    with pytest.raises(OpgraspError, match="no trial"):
        reached.expand(table, dict(cols, trial=[2, 0, 1]))


def test_replanned_poses_must_match_the_recorded_run():
    cols = {"object": ["a", "a"], "pose": [0, 1], "area_mesh": [0.5, 0.9], "lever": [0.01, 0.02]}
    good = [{"object": "a", "area_mesh": [0.5, 0.9], "lever": [0.01, 0.02]}]
    reached.check_replanned(good, cols)
    with pytest.raises(OpgraspError, match="pose 1 of a differs"):
        reached.check_replanned([dict(good[0], lever=[0.01, 0.03])], cols)


def test_within_pose_auc_counts_only_pairs_of_one_pose():
    score = np.array([3.0, 2.0, 1.0, 9.0, 0.0])
    ok = np.array([True, False, True, True, False])
    keys = np.array(["p", "p", "p", "q", "r"])          # q and r have one outcome each: no pair
    assert reached.within_pose_auc(score, ok, keys) == (0.5, 2)
    assert reached.within_pose_auc(np.ones(5), ok, keys) == (0.5, 2)      # a planned-pose score: 0.5


CFG = StudyConfig(frictions=(0.3, 1.0), grip_forces=(5.0, 20.0), mass_scales=(1.0,), bootstrap=50, trials_per_pose=3)
MASSES = {"a": 0.1, "b": 0.2, "c": 0.3, "d": 0.4}


def test_a_reached_lever_rule_is_found_by_the_reached_model_only():
    """Outcome: the reached pose's lever below 1.5 cm; the planned lever is each pose's mean, so a
    planned-pose score cannot split a pose, and the reached model must."""
    cols = {k: [] for k in ("object", "pose", "trial", "regime", "outcome", "area_cloud", "area_mesh", "torque_margin",
                            "com_distance", "radius_sum", "lever", "swing", "wedge", "skew")}
    feats = {k: [] for k in reached.FEATURES}
    for oi, (o, mass) in enumerate(MASSES.items()):
        for p in range(6):
            lever = 0.004 * (p + oi) + 0.002
            for t in range(3):
                lever_reached = lever + 0.004 * (t - 1)
                for r in CFG.regimes():
                    for k, v in (("object", o), ("pose", p), ("trial", t), ("regime", r["name"]), ("area_cloud", 0.5),
                                 ("area_mesh", 0.5), ("com_distance", lever), ("radius_sum", 0.02), ("lever", lever),
                                 ("swing", 0.1), ("wedge", 0.0), ("skew", 0.0),
                                 ("torque_margin", torque_margin(r["friction"], r["grip_force"], (0.02, 0.0), mass, lever)),
                                 ("outcome", "lifted" if lever_reached < 0.015 else "slipped")):
                        cols[k].append(v)
                    for k in reached.FEATURES:
                        feats[k].append({"lever": lever_reached, "radius_sum": 0.02, "area_mesh": 0.5,
                                         "area_cloud": 0.5, "swing": 0.1}.get(k, 0.0))
    feats = {k: np.array(v) for k, v in feats.items()}
    report = {"objects": {o: {"mass_kg": m} for o, m in MASSES.items()}, "folds": [["a", "c"], ["b", "d"]]}
    band = [r["name"] for r in CFG.regimes()]
    a = reached.analyse_reached(cols, feats, report, CFG, band)
    for e in a["regimes"].values():
        assert e["auc"]["lever_reached"]["auc"] == 1.0                 # the rule itself
        assert e["auc"]["reached_model"]["auc"] > 0.95                 # learnt without the scored object
        assert e["within_pose"]["reached_model"] == pytest.approx(1.0)
        assert e["within_pose"]["phys_model"] == pytest.approx(0.5)    # constant within a pose
        assert e["auc"]["phys_model"]["auc"] < e["auc"]["reached_model"]["auc"]
        assert e["auc"]["area_cloud_reached"]["auc"] == 0.5             # constant: no information
    assert a["goal_regimes"] == band
    text = "\n".join(reached.render_reached(a))
    assert "**met**" in text and "reached_model" in text
    # squeeze states of the first regime only: squeeze_model there alone, aligned row by row
    first = np.asarray(cols["regime"]) == band[0]
    keys = {k: list(np.asarray(cols[k])[first]) for k in ("object", "pose", "trial", "regime")}
    squeeze = {**keys, "contacts": list(np.where(feats["lever"][first] < 0.015, 3, 1)), "turn": [0.0] * int(first.sum())}
    aligned = reached.squeeze_columns(squeeze, cols)
    assert np.isnan(aligned["contacts_squeeze"][~first]).all()
    assert aligned["contacts_squeeze"][first] == pytest.approx(np.log1p(squeeze["contacts"]))
    b = reached.analyse_reached(cols, feats, report, CFG, band, squeeze)
    assert b["squeeze_regimes"] == [band[0]] and b["regimes"][band[0]]["auc"]["squeeze_model"]["auc"] > 0.95
    assert all("squeeze_model" not in b["regimes"][k]["auc"] for k in band[1:])
    assert "squeeze_model, 1 regimes" in "\n".join(reached.render_reached(b))
