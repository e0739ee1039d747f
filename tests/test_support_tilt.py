"""Issue 9: the hand's orientation error turns the plates about the grasp centre, and on a wide
low object their tips then drop into the table. With a support, accepted poses are raised until
the hand clears it by `support_margin` even turned by `support_tilt`, where the raised pads still
hold `support_tilt_keep` of their length on the object; the paper preset raises nothing."""
import dataclasses

import numpy as np
import pytest

from opgrasp.errors import OpgraspError
from opgrasp.planner.config import PlannerConfig
from opgrasp.planner.gripper import Gripper
from opgrasp.planner.pipeline import plan
from opgrasp.planner.search import hand_corners, hand_heights, tilt_clearance

GRIPPER = Gripper()          # 100 mm opening, 8 mm plates, 25 x 50 mm pads
TABLE = (0.0, 0.0, 1.0, 0.0)
TILT = np.radians(10.0)


def _top_down(centre):
    """Approach straight down (-z), closing along x."""
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = (1, 0, 0), (0, -1, 0), (0, 0, -1), centre
    return pose


def _rotvec(v):
    from scipy.spatial.transform import Rotation
    return Rotation.from_rotvec(v).as_matrix()


def test_tilt_clearance_bounds_every_turned_hand_and_is_tight():
    rng = np.random.default_rng(3)
    poses = [_top_down((0.0, 0.0, 0.03))]
    for _ in range(5):                                   # and slanted approaches from above
        pose = np.eye(4)
        pose[:3, :3] = _rotvec(rng.normal(0, 0.4, 3)) @ _top_down((0, 0, 0))[:3, :3]
        pose[:3, 3] = (0.0, 0.0, 0.05)
        poses.append(pose)
    poses = np.array(poses)
    bound = tilt_clearance(poses, GRIPPER, TABLE, TILT)
    # brute force: every axis through the grasp centre, turned by TILT
    axes = rng.normal(size=(20000, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    turns = np.array([_rotvec(TILT * a) for a in axes])
    corners = hand_corners(poses, GRIPPER)
    for k, pose in enumerate(poses):
        r = corners[k] - pose[:3, 3]
        turned = np.einsum("aij,cj->aci", turns, r) + pose[:3, 3]
        lowest = turned[..., 2].min()
        assert bound[k] <= lowest + 1e-9                  # never optimistic
        assert bound[k] >= lowest - 2 * (1 - np.cos(TILT)) * np.linalg.norm(r, axis=1).max() - 2e-4   # and tight
    # untilted it is the hand's lowest corner
    np.testing.assert_allclose(tilt_clearance(poses, GRIPPER, TABLE, 0.0),
                               hand_heights(poses, GRIPPER, np.array([0.0, 0.0, 1.0])).min(axis=1))


def test_fully_open_plate_tips_drop_by_their_lever():
    # Centre 30 mm up: the open plates' tip corners sit 5 mm above the table, 58 mm out along the
    # closing axis (50 mm half-opening + 8 mm plate) and 12.5 mm across it.
    pose = _top_down((0.0, 0.0, 0.03))[None]
    lever = np.hypot(0.058, 0.0125)
    reach = np.linalg.norm([0.058, 0.0125, 0.025])
    assert tilt_clearance(pose, GRIPPER, TABLE, 0.0)[0] == pytest.approx(0.005)
    expected = 0.005 - np.sin(TILT) * lever - (1 - np.cos(TILT)) * (reach - 0.025)   # the tips lie 25 mm below
    assert tilt_clearance(pose, GRIPPER, TABLE, TILT)[0] == pytest.approx(expected, abs=1e-9)
    assert expected < -0.005                             # a 10 deg turn puts a tip 5 mm into the table


def _top_grasps(name, config, k=10):
    p = plan(name, support_below=True, config=config)
    return p, np.asarray(p.grasps.poses[:k]), np.asarray(p.grasps.openings[:k])


def test_a_wide_low_can_is_held_higher_so_its_plates_clear_the_table_turned():
    # The tuna can (86 mm wide, 40 mm tall) is grasped fully open across its diameter.
    raised, poses, _ = _top_grasps("everyday:tuna_can", PlannerConfig())
    _, plain, _ = _top_grasps("everyday:tuna_can", PlannerConfig(support_tilt=None))
    cfg = raised.config
    turned = tilt_clearance(poses, GRIPPER, cfg.support_plane, TILT)
    assert (turned > 0).all()                            # clear of the table turned by 10 deg ...
    assert np.median(turned) == pytest.approx(cfg.support_margin, abs=1e-5)   # most by the margin (some keep-capped)
    assert (tilt_clearance(plain, GRIPPER, cfg.support_plane, TILT) < 0).all()
    assert raised.stats["candidates_raised"] > 0
    # ... and the raised pads still cover most of the can's 40 mm side: the tips at most 16 mm up
    tips = hand_heights(poses, GRIPPER, np.array([0.0, 0.0, 1.0]), np.full(len(poses), GRIPPER.max_opening))
    assert tips.min(axis=1).max() <= 0.016


def test_a_thin_slab_keeps_its_grasp_height():
    # The phone's 9 mm edge is held at the plates' tips: raised, its pads would not hold half their
    # length on it, so its grasps stay within a few millimetres of the unraised ones.
    p, poses, openings = _top_grasps("everyday:phone", PlannerConfig(), k=20)
    _, plain, plain_open = _top_grasps("everyday:phone", PlannerConfig(support_tilt=None), k=20)
    low = hand_heights(poses, GRIPPER, np.array([0.0, 0.0, 1.0]), openings).min(axis=1)
    low_plain = hand_heights(plain, GRIPPER, np.array([0.0, 0.0, 1.0]), plain_open).min(axis=1)
    assert len(poses) > 0
    assert low.max() <= low_plain.max() + 0.0035
    assert low.max() < 0.009                             # the tips still reach below the 9 mm top


def test_the_paper_preset_raises_nothing():
    assert PlannerConfig.paper().support_tilt is None
    p = plan("box", support_below=True, config=PlannerConfig.paper())
    assert "candidates_raised" not in p.stats


@pytest.mark.parametrize("field, value", [("support_tilt", np.radians(90.0)), ("support_tilt", -0.1),
                                          ("support_tilt_keep", 1.5), ("support_tilt_top_percentile", 101.0)])
def test_bad_tilt_settings_are_refused(field, value):
    with pytest.raises(OpgraspError, match="support tilt"):
        dataclasses.replace(PlannerConfig(), **{field: value})


def test_raised_tuna_can_grasps_lift_under_an_8_deg_turn_that_the_unraised_ones_collide_under():
    # Physics: the best 3 grasps of each, the hand turned 8 deg either way about its y axis
    # (one plate's tips swing down), at the can's own mass.
    from opgrasp.planner.gripper import load_gripper
    from opgrasp.planner.objects import resolve_object
    from opgrasp.sim.rollout import build_rollout_scene, run_trials
    scene = build_rollout_scene(resolve_object("everyday:tuna_can"), load_gripper(), None, "table")
    outcomes = {}
    for tilt in (np.radians(10.0), None):
        _, poses, openings = _top_grasps("everyday:tuna_can", PlannerConfig(support_tilt=tilt), k=3)
        turned = []
        for angle in (-8.0, 8.0):
            err = np.eye(4)
            err[:3, :3] = _rotvec([0.0, np.radians(angle), 0.0])
            turned.append(poses @ err)
        res = run_trials(scene, np.concatenate(turned), openings=np.tile(openings, 2))
        outcomes[tilt is None] = [r["outcome"] for r in res]
    assert outcomes[False] == ["lifted"] * 6
    assert outcomes[True].count("collision") >= 4


def test_cli_support_tilt_flag_sets_the_angle_or_turns_the_raise_off(tmp_path, capsys):
    import json

    from opgrasp.cli import main
    out = {}
    for flag in ("off", "10"):
        path = tmp_path / f"tuna_{flag}.json"
        assert main(["plan", "--object", "everyday:tuna_can", "--support-tilt-deg", flag, "-o", str(path)]) == 0
        out[flag] = json.loads(path.read_text())
    assert out["off"]["planner"]["support_tilt"] is None and "candidates_raised" not in out["off"]["stats"]
    assert out["10"]["planner"]["support_tilt"] == pytest.approx(TILT) and out["10"]["stats"]["candidates_raised"] > 0
    with pytest.raises(SystemExit) as exc:
        main(["plan", "--object", "everyday:tuna_can", "--support-tilt-deg", "95", "-o", str(tmp_path / "x.json")])
    assert exc.value.code == 2 and "must be an angle in degrees in [0, 90) or 'off'" in capsys.readouterr().err
    assert not (tmp_path / "x.json").exists()
