"""Pads that meet a face at a small tilt (the paper pipeline's 1-2 deg of normal noise) touch it
as a rigid plate does, along a line, and hold the float protocol's pulls (experiments/results/paper/README.md).

The builtin box (8 x 12 x 16 cm, 0.29 kg) held from above 62 mm over its centre of mass: a pull of
one weight across the closing axis asks 0.29 * 9.81 * 0.062 = 0.18 N m about it; two 20 N pads
square to the face hold 0.96 x 0.593 N m in this simulator (tests/test_slip.py).
"""
import numpy as np
import pytest

from opgrasp.experiments.slip import mean_radius, rig_objects, slip_load, tilted, torsion_capacity
from opgrasp.planner.gripper import load_gripper
from opgrasp.planner.objects import load_builtin
from opgrasp.sim import PhysicsConfig, build_scene, classify, run_trial
from opgrasp.sim.config import with_torsional

GRIPPER = load_gripper()


def test_pad_points_stand_proud_by_more_than_their_penetration_only():
    p = PhysicsConfig()
    assert 0.00019 < p.pad_point_protrusion <= 0.0003    # 0.19 mm: 20 N on one point


# The paper box's first grasp (paper preset, seed 0): from above, 62 mm over the centre of mass
# and 10 mm off it, its axes 2.0 deg (about the hand's y) and 0.6 deg (about x) off the faces'
# normals because the voxel normals carry the paper's noise.
PAPER_BOX_FIRST = np.array([[-0.99939, 0.00565, 0.03449, 0.00029],
                            [0.00528, 0.99993, -0.01081, 0.01022],
                            [-0.03454, -0.01062, -0.99935, 0.14167],
                            [0.0, 0.0, 0.0, 1.0]])


# The 0.5 mm row is at the hard pad's torsional coefficient (0.001 m), where the pad points' change
# to 0.25 mm was measured: with a rubber pad's 0.002 m (the default) its one point per pad holds too.
@pytest.mark.parametrize("protrusion, torsional, held", [(None, None, True), (None, 0.001, True),
                                                        (0.0005, 0.001, False)])
def test_paper_box_first_grasp_tilted_2_deg_survives_the_float_pulls(protrusion, torsional, held):
    u, _, vt = np.linalg.svd(PAPER_BOX_FIRST[:3, :3])
    pose = PAPER_BOX_FIRST.copy()
    pose[:3, :3] = u @ vt                       # the printed digits, made orthonormal again
    physics = PhysicsConfig(**({} if protrusion is None else {"pad_point_protrusion": protrusion}))
    physics = physics if torsional is None else with_torsional(physics, torsional)
    scene = build_scene(load_builtin("box"), GRIPPER, physics, protocol="float")
    out = classify(run_trial(scene, pose), scene.physics)
    assert (out["outcome"] == "lifted") == held, out
    if held:
        assert out["tilt_deg"] < 8.0, out     # measured 4.2 deg; at 0.5 mm it turned 17 deg (slipped)


def test_a_2_deg_tilted_pad_holds_more_torque_than_with_points_half_a_millimetre_proud():
    a, b, f = GRIPPER.finger_width, GRIPPER.finger_length, GRIPPER.max_grip_force
    cap, r_bar = torsion_capacity(1.0, f, a, b), mean_radius(a, b)
    box = rig_objects()["primitive box"]
    now = slip_load(box, GRIPPER, tilted(2.0), "torque", cap, PhysicsConfig(), r_bar=r_bar)
    old = slip_load(box, GRIPPER, tilted(2.0), "torque", cap, PhysicsConfig(pad_point_protrusion=0.0005), r_bar=r_bar)
    assert now["ratio"] >= 0.4 and old["ratio"] <= 0.3, (now, old)     # measured 0.44 and 0.24


def test_noslip_leaves_a_2_deg_tilted_pad_less_friction_which_is_why_the_default_is_off():
    """MuJoCo's noslip removes creep (experiments/creep_check.py) but, in MuJoCo 4.1.0, a pad tilted
    2 deg then slips under about half the pull a square pad holds (0.48 against 0.88 of 2 mu F
    without it; experiments/results/contact/stiff_friction.json). If a MuJoCo release changes this,
    this test fails: then measure noslip as the default again (PhysicsConfig.noslip_iterations)."""
    f = GRIPPER.max_grip_force
    box = rig_objects()["primitive box"]
    pull = {ns: slip_load(box, GRIPPER, tilted(2.0), "pull", 2 * f, PhysicsConfig(noslip_iterations=ns))["ratio"]
            for ns in (0, 3)}
    assert pull[0] >= 0.8 and pull[3] <= 0.6, pull
