"""Issue 10: why more friction can make a plate grasp slip (a tilted rigid plate on a box), the pose
geometry the held-out criterion uses, the honest pose ceiling, and the reversal bookkeeping."""
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from opgrasp.experiments.criterion import pose_agreement, pose_ceiling_auc
from opgrasp.experiments.study import StudyConfig, find_reversals, pose_features, swing_angle
from opgrasp.planner.gripper import load_gripper
from opgrasp.planner.objects import load_builtin
from opgrasp.sim import PhysicsConfig, build_scene
from opgrasp.sim.outcome import classify
from opgrasp.sim.trial import run_trial

GRIPPER = load_gripper()
FROM_ABOVE = np.array([[1.0, 0, 0], [0, -1, 0], [0, 0, -1]])  # gripper +z = object -z, closing along x


def _faces(tilt_deg=0.0):
    """Points on two faces x = -0.02 (normal -x) and x = +0.02 (normal +x, tilted by `tilt_deg`
    about y), 20 x 40 mm, in a frame where the grasp pose is the identity."""
    g = np.stack(np.meshgrid(np.linspace(-0.01, 0.01, 11), np.linspace(-0.02, 0.02, 21)), -1).reshape(-1, 2)
    left = np.column_stack([np.full(len(g), -0.02), g])
    right = np.column_stack([np.full(len(g), 0.02), g])
    n_right = Rotation.from_euler("y", -tilt_deg, degrees=True).apply([1.0, 0.0, 0.0])
    normals = np.vstack([np.tile([-1.0, 0.0, 0.0], (len(g), 1)), np.tile(n_right, (len(g), 1))])
    return np.vstack([left, right]), normals


def test_pose_features_of_parallel_and_wedged_faces():
    pts, nrm = _faces()
    f = pose_features(np.eye(4), pts, nrm, GRIPPER, 0.0025, np.array([0.0, 0.004, 0.003]))
    assert f["wedge"] == pytest.approx(0.0, abs=1e-9) and f["skew"] == pytest.approx(0.0, abs=1e-9)
    assert f["couple"] == pytest.approx(0.0, abs=1e-9)                       # the patches face each other
    assert f["span"] == pytest.approx(math.hypot(0.02, 0.04))               # the whole 20 x 40 mm face
    assert (f["offset_y"], f["offset_z"]) == pytest.approx((0.004, 0.003))
    assert f["tilt"] == pytest.approx(0.0) and f["approach_up"] == pytest.approx(1.0)   # identity: approach +z
    pts, nrm = _faces(tilt_deg=10.0)
    f = pose_features(np.eye(4), pts, nrm, GRIPPER, 0.0025, np.zeros(3))
    assert math.degrees(f["wedge"]) == pytest.approx(10.0, abs=1e-6)
    assert math.degrees(f["skew"]) == pytest.approx(5.0, abs=1e-6)          # one face square, one 10 deg off


def test_swing_angle_is_the_turn_until_the_centre_of_mass_hangs_below_the_axis():
    pose = np.eye(4)
    pose[:3, :3] = FROM_ABOVE                                                # closing axis world x
    assert swing_angle(pose, np.array([0.0, 0.0, -0.03])) == pytest.approx(0.0)        # already below
    assert math.degrees(swing_angle(pose, np.array([0.0, 0.03, 0.0]))) == pytest.approx(90.0)
    assert math.degrees(swing_angle(pose, np.array([0.0, 0.03, -0.03]))) == pytest.approx(45.0)
    assert math.degrees(swing_angle(pose, np.array([0.5, 0.0, 0.03]))) == pytest.approx(180.0)  # along x: no effect


def test_pose_ceiling_left_out_scores_a_trial_by_its_pose_mates_only():
    poses = np.array(["a"] * 3 + ["b"] * 3)
    ok = np.array([1, 1, 0, 0, 0, 0], bool)
    # in sample all of a scores 2/3 (its failed trial too, tying with the lifted ones), b 0: 7 of 8 pairs
    assert pose_ceiling_auc(poses, ok) == pytest.approx(7 / 8)
    # left out: a's lifted trials score 1/2, its failed one 1; b's trials score 0 -> pairs (lifted, failed):
    # against a's failed trial 0 each, against b's three 1 each: 6 of 8
    assert pose_ceiling_auc(poses, ok, leave_one_out=True) == pytest.approx(6 / 8)
    assert pose_agreement(poses, ok) == pytest.approx(0.5)


def test_find_reversals_lists_lifts_lost_to_the_next_friction():
    cfg = StudyConfig(frictions=(0.3, 0.6, 1.0), grip_forces=(5.0,), mass_scales=(1.0,))
    cols = {"object": [], "pose": [], "trial": [], "regime": [], "outcome": []}
    for mu, res in ((0.3, "lifted"), (0.6, "slipped"), (1.0, "slipped")):    # one reversal: 0.3 -> 0.6
        for k, v in (("object", "a"), ("pose", 2), ("trial", 1), ("regime", f"mu{mu:g}_F5_m1"), ("outcome", res)):
            cols[k].append(v)
    for mu, res in ((0.3, "lifted"), (0.6, "lifted"), (1.0, "dropped")):     # dropped is no slip reversal
        for k, v in (("object", "b"), ("pose", 0), ("trial", 0), ("regime", f"mu{mu:g}_F5_m1"), ("outcome", res)):
            cols[k].append(v)
    assert find_reversals(cols, cfg) == {"a": [(2, 1, 0.3, 0.6, 5.0, 1.0)]}


def test_grippy_pads_lock_a_tilted_box_at_one_point_where_slippery_ones_square_it():
    """The friction reversal of the study, on known geometry: the box (8 x 12 x 16 cm, 0.29 kg) taken
    from above 2 cm off its centre of mass, with the hand turned 4 deg about the approach and 3 deg
    about the pad's width. At mu 0.3 the squeeze turns the box flat against both plates (two or more
    contact points each) and it lifts; at mu 1.0 the first contacts stick, each pad holds it at one
    point, and on the lift it pivots past the 15 deg tilt bound. Without the 3 deg it lifts at mu 1.0
    too. Rigid-body Coulomb friction with rigid plates; revisit if the pads become compliant."""
    box = load_builtin("box")
    top = float(box.mesh.bounds[1, 2])
    pose = np.eye(4)
    pose[:3, 3] = [0.0, 0.02, top - GRIPPER.finger_length / 2]
    res = {}
    for mu in (0.3, 1.0):
        scene = build_scene(box, GRIPPER, PhysicsConfig(friction=(mu, 0.001, 1e-4), grip_force=10.0), "table")
        for label, angles in (("tilted", [4.0, 3.0]), ("square", [4.0, 0.0])):
            pose[:3, :3] = FROM_ABOVE @ Rotation.from_euler("zy", angles, degrees=True).as_matrix()
            res[mu, label] = classify(run_trial(scene, pose), scene.physics)
    slippery, grippy = res[0.3, "tilted"], res[1.0, "tilted"]
    assert slippery["outcome"] == "lifted" and min(slippery["contacts"]) >= 2 and slippery["tilt_deg"] < 5
    assert grippy["outcome"] == "slipped" and grippy["contacts"] == [1, 1] and grippy["tilt_deg"] > 15
    assert grippy["lift_m"] > 0.09                                           # held and lifted, but turned
    assert res[1.0, "square"]["outcome"] == "lifted" and res[1.0, "square"]["tilt_deg"] < 5


def test_mujoco_softens_torsional_friction_as_sliding_friction_rises():
    """The artifact half of the friction reversal: MuJoCo's elliptic cone regularises a contact's
    torsional row by (mu_sliding / mu_torsion)^2 times its sliding rows, so with mu_torsion fixed
    (0.001 m) raising mu from 0.3 to 1.0 makes torsion (1 / 0.3)^2 = 11x softer."""
    import mujoco
    box = load_builtin("box")
    pose = np.eye(4)
    pose[:3, :3] = FROM_ABOVE
    pose[:3, 3] = [0.0, 0.0, float(box.mesh.bounds[1, 2]) - GRIPPER.finger_length / 2]
    ratio = {}
    for mu in (0.3, 1.0):
        scene = build_scene(box, GRIPPER, PhysicsConfig(friction=(mu, 0.001, 1e-4), grip_force=10.0), "table")
        run_trial(scene, pose)
        mujoco.mj_forward(scene.model, scene.data)
        pads = [c for c in scene.data.contact[:scene.data.ncon] if c.dim == 4]       # pad-object contacts
        assert pads
        a = pads[0].efc_address
        r = scene.data.efc_R[a:a + 4]                       # normal, two sliding, torsion
        assert r[1] == pytest.approx(r[0] / 10.0, rel=1e-6)  # impratio 10
        ratio[mu] = r[3] / r[1]
        assert ratio[mu] == pytest.approx((mu / 0.001) ** 2, rel=1e-6)
    assert ratio[1.0] / ratio[0.3] == pytest.approx(1 / 0.09, rel=1e-6)
