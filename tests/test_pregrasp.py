"""Issue 9: the pre-grasp opening. The hand comes in with its plates at width + margin where fully
open plates cannot clear (a slanted face on a table), the grasp file carries that opening, and the
simulator opens the pads to it; the paper preset keeps the fully open hand exactly."""
import json

import numpy as np
import pytest

import opgrasp
from opgrasp.errors import OpgraspError
from opgrasp.planner.config import PlannerConfig
from opgrasp.planner.everyday import load_everyday
from opgrasp.planner.grasps import GraspSet, grasps_from_list, grasps_to_list, read_grasp_file
from opgrasp.planner.gripper import Gripper
from opgrasp.planner.hand import hand_boxes, pregrasp_opening
from opgrasp.planner.search import hand_clearance, support_violations

GRIPPER = Gripper()          # 100 mm opening, 8 mm plates, 25 x 50 mm pads
TABLE = (0.0, 0.0, 1.0, 0.0)


def _pose(x_axis, z_axis, centre):
    x, z = np.asarray(x_axis, float), np.asarray(z_axis, float)
    x, z = x / np.linalg.norm(x), z / np.linalg.norm(z)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = x, np.cross(z, x), z, centre
    return pose


def test_pregrasp_opening_is_width_plus_margin_capped_at_the_full_opening():
    np.testing.assert_allclose(pregrasp_opening([0.03, 0.09], GRIPPER, 0.02), [0.05, 0.10])
    np.testing.assert_allclose(pregrasp_opening([0.03], GRIPPER, None), [0.10])


def test_palm_keeps_its_width_at_a_pregrasp_opening():
    full, narrow = hand_boxes(GRIPPER), hand_boxes(GRIPPER, opening=0.04)
    np.testing.assert_allclose(narrow.palm.hi, full.palm.hi)
    t = GRIPPER.finger_thickness
    assert narrow.plate_pos.lo[0] == pytest.approx(0.02) and narrow.plate_pos.hi[0] == pytest.approx(0.02 + t)


def test_an_obstacle_beside_the_contact_hits_only_the_fully_open_plate():
    # Pose at the origin, approach +z, closing along x, a 30 mm wide grasp. An obstacle 52 mm out
    # along x, level with the pads, lies in the fully open plate's slab (inner face 50 mm, outer
    # face 58 mm grown to 63 mm) and clear of plates opened to 50 mm (25-33 mm, grown to 38 mm).
    pose = np.eye(4)[None]
    obstacle = np.array([[0.052, 0.0, 0.0]])
    width = np.array([0.03])
    assert hand_clearance(pose, obstacle, GRIPPER, 0.005, width)[0] == 4                      # FINGER
    assert hand_clearance(pose, obstacle, GRIPPER, 0.005, width, np.array([0.05]))[0] == 0
    # ... but one at 30 mm is in the narrow plate's slab
    assert hand_clearance(pose, np.array([[0.03, 0.0, 0.0]]), GRIPPER, 0.005, width, np.array([0.05]))[0] == 4
    # the palm is as wide as ever: an obstacle behind the plates at 55 mm is a palm hit at any opening
    behind = np.array([[0.055, 0.0, -0.06]])
    assert hand_clearance(pose, behind, GRIPPER, 0.005, width, np.array([0.05]))[0] == 3      # PALM


def test_slanted_closing_axis_keeps_a_pregrasp_plate_above_the_table():
    # Closing axis 30 deg below horizontal toward -x, approach perpendicular to it and downward,
    # the grasp centre 25 mm above the table, 26 mm wide (a hex bar's slanted flats).
    a = np.radians(30.0)
    x = [np.cos(a), 0.0, np.sin(a)]           # from the lower face (at -x, below) up into the object
    z = [np.sin(a), 0.0, -np.cos(a)]          # downward approach, perpendicular to x
    pose = _pose(x, z, [0.0, 0.0, 0.025])
    pose[:3, 3] -= 0.02 * pose[:3, 2]         # backed off 20 mm along -approach
    # Fully open the lower plate's outer tip is 58 mm out along -x and 25 mm down the approach.
    assert support_violations(pose[None], GRIPPER, TABLE, 0.002)[0]
    assert not support_violations(pose[None], GRIPPER, TABLE, 0.002, np.array([0.046]))[0]


@pytest.fixture(scope="module")
def hex_bar():
    return load_everyday("hex_bar")


@pytest.fixture(scope="module")
def hex_plans(hex_bar):
    """The hex bar lying on the table, planned fully open and with the pre-grasp opening."""
    kw = dict(seed=0, support_below=True)
    # fully open, and (the pre-grasp opening alone being tested) the offered-area test in the contact band
    full = opgrasp.plan("hex_bar", config=PlannerConfig(pregrasp_margin=None, offer_tolerance=None), **kw)
    pre = opgrasp.plan("hex_bar", config=PlannerConfig(), **kw)
    return full, pre


def test_hex_bar_on_the_table_gets_grasps_only_with_the_pregrasp_opening(hex_plans):
    full, pre = hex_plans
    assert full.stats["candidates"] == 0
    g = pre.grasps
    assert len(g) >= 5 and pre.stats["candidates_pregrasp"] == len(g)
    # every grasp approaches at width + 20 mm (the hex bar is 26 mm across its flats), not 100 mm
    np.testing.assert_allclose(g.openings, g.widths + 0.02, atol=1e-12)
    assert (g.openings < 0.06).all()


def test_hex_bar_pregrasp_grasp_lifts_and_the_fully_open_hand_collides(hex_plans, hex_bar):
    from opgrasp.sim.rollout import build_rollout_scene, run_trials
    _, pre = hex_plans
    g = pre.grasps.subset(np.arange(3))
    step = opgrasp.simulate(g, hex_bar, pre.gripper, protocol="table")   # the per-step reference
    assert [t["outcome"] for t in step] == ["lifted"] * 3
    scene = build_rollout_scene(hex_bar, pre.gripper, None, "table")
    rolled = run_trials(scene, g.poses, openings=g.openings)
    assert [t["outcome"] for t in rolled] == [t["outcome"] for t in step]   # both engines, trial for trial
    # the same poses with the pads fully open on the way in: the lower plate meets the table
    assert all(t["outcome"] == "collision" for t in run_trials(scene, g.poses))


def test_rollout_and_step_agree_at_pregrasp_openings_under_perturbation(hex_plans, hex_bar):
    from opgrasp.sim.batch import trial_result
    from opgrasp.sim.rollout import build_rollout_scene, run_trials
    from opgrasp.sim.scene import build_scene
    from opgrasp.sim.trial import perturbed, settle
    _, pre = hex_plans
    rng = np.random.default_rng(3)
    k = 4
    poses = pre.grasps.poses[:k].copy()
    poses[:, :3, 3] += rng.normal(0, 0.0025, (k, 3))
    friction, mass = rng.uniform(0.5, 1.0, k), np.exp(rng.uniform(np.log(0.5), np.log(2.0), k))
    openings = pre.grasps.openings[:k]
    fast = run_trials(build_rollout_scene(hex_bar, pre.gripper, None, "table"), poses, friction=friction,
                      mass_scale=mass, openings=openings)
    scene = build_scene(hex_bar, pre.gripper, None, "table")
    settle(scene)
    ref = []
    for pose, mu, s, o in zip(poses, friction, mass, openings):
        with perturbed(scene, float(mu), float(s)):
            ref.append(trial_result(scene, pose, float(o))["outcome"])
    assert [t["outcome"] for t in fast] == ref


def test_grasp_file_round_trips_the_opening(tmp_path, hex_plans):
    _, pre = hex_plans
    path = tmp_path / "hex.grasps.json"
    pre.write(path)
    data, back = read_grasp_file(path)
    assert all("opening" in row for row in data["grasps"])
    np.testing.assert_allclose(back.openings, pre.grasps.openings, atol=1e-9)
    # an older file without the field means fully open
    rows = json.loads(path.read_text())["grasps"]
    for row in rows:
        del row["opening"]
    assert np.isinf(grasps_from_list(rows, 0.1).openings).all()
    # an opening narrower than the width is refused
    rows[0]["opening"] = rows[0]["width"] - 0.005
    with pytest.raises(OpgraspError, match="pre-grasp opening"):
        grasps_from_list(rows, 0.1)


def test_graspset_without_openings_is_fully_open_and_subset_keeps_them():
    g = GraspSet(np.repeat(np.eye(4)[None], 3, axis=0), [0.03] * 3, np.full((3, 2), 1e-3), [1, 0.5, 0.2],
                 ["plane"] * 3, [True] * 3)
    assert np.isinf(g.openings).all() and all("opening" not in r for r in grasps_to_list(g))
    g = GraspSet(g.poses, g.widths, g.contact_areas, g.scores, g.shapes, g.accepted, openings=[0.05, 0.06, 0.07])
    np.testing.assert_allclose(g.subset(np.array([2, 0])).openings, [0.07, 0.05])


def test_paper_preset_keeps_the_fully_open_hand():
    assert PlannerConfig.paper().pregrasp_margin is None
    job = opgrasp.plan("box", seed=0, config=PlannerConfig.paper())
    # the paper report's box: 1,152 occupied voxels -> 325 kept, 85 candidates + 244 backed off
    st = job.stats
    assert (st["voxels_occupied"], st["voxels_pruned"], st["candidates"], st["candidates_backed_off"]) == \
        (1152, 325, 329, 244)
    assert "candidates_pregrasp" not in st
    np.testing.assert_array_equal(job.grasps.openings, np.full(len(job.grasps), 0.1))


def test_cli_pregrasp_flag_sets_the_margin_or_the_fully_open_hand(tmp_path, capsys):
    from opgrasp.cli import main
    out = {}
    for flag in ("open", "20"):
        path = tmp_path / f"hex_{flag}.json"
        assert main(["plan", "--object", "everyday:hex_bar", "--pregrasp-mm", flag, "-o", str(path)]) == 0
        out[flag] = json.loads(path.read_text())
    assert out["open"]["planner"]["pregrasp_margin"] is None and len(out["open"]["grasps"]) <= 1
    assert out["20"]["planner"]["pregrasp_margin"] == pytest.approx(0.020) and len(out["20"]["grasps"]) > 10
    with pytest.raises(SystemExit) as exc:
        main(["plan", "--object", "everyday:hex_bar", "--pregrasp-mm", "-3", "-o", str(tmp_path / "x.json")])
    assert exc.value.code == 2 and "must be a margin in mm >= 0 or 'open'" in capsys.readouterr().err
    assert not (tmp_path / "x.json").exists()
