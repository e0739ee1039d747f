"""Analytic slip tests of the pad contact (issue 10 item 5): flat pads on flat faces slip where
Coulomb friction says, for a primitive box, a nearly convex scanned box and a decomposed mesh.

Rig and formulas: experiments/slip.py. Two 25 x 50 mm pads squeeze with F = 20 N at mu = 1:
a pull along the pads slips at 2 mu F = 40 N; a torque about the closing axis at
2 mu F r_bar = 0.593 N m (r_bar = 14.8 mm, the mean distance of the patch from its centre).
"""
import numpy as np
import pytest

from opgrasp.experiments.slip import GRASP, mean_radius, slip_load, rig_objects, torsion_capacity
from opgrasp.planner.gripper import load_gripper
from opgrasp.sim import PhysicsConfig
from opgrasp.sim.scene import box_of_part, convex_parts

GRIPPER = load_gripper()
MU, F = 1.0, GRIPPER.max_grip_force
A, B = GRIPPER.finger_width, GRIPPER.finger_length           # the patch: the whole pad
R_BAR = mean_radius(A, B)
TORQUE = torsion_capacity(MU, F, A, B)                      # N m, two pads
PULL = 2 * MU * F                                            # N, two pads
OBJECTS = rig_objects()


def _check(obj, physics=None):
    torque = slip_load(obj, GRIPPER, GRASP, "torque", TORQUE, physics, r_bar=R_BAR)
    pull = slip_load(obj, GRIPPER, GRASP, "pull", PULL, physics, axis=(0.0, 1.0, 0.0))
    assert min(torque["pad_contacts"]) >= 2, torque
    assert torque["ratio"] == pytest.approx(1.0, abs=0.2), torque
    assert pull["ratio"] == pytest.approx(1.0, abs=0.2), pull
    return torque, pull


def test_patch_formula_is_the_mean_radius_of_the_rectangle():
    # closed form for an a x b rectangle, d = hypot(a, b):
    # r_bar = d/6 + a^2/(12 b) ln((b + d)/a) + b^2/(12 a) ln((a + d)/b)
    a, b = 0.025, 0.05
    d = np.hypot(a, b)
    closed = d / 6 + a * a / (12 * b) * np.log((b + d) / a) + b * b / (12 * a) * np.log((a + d) / b)
    assert mean_radius(a, b) == pytest.approx(closed, rel=1e-4)
    assert TORQUE == pytest.approx(0.593, abs=0.001)


def test_primitive_box_slips_at_the_coulomb_torque_and_pull():
    _check(OBJECTS["primitive box"])


def test_a_plain_box_pad_resists_twice_the_flat_patch_torque():
    """Why the pads touch through points: MuJoCo moves the load onto a box pad's corners."""
    torque = slip_load(OBJECTS["primitive box"], GRIPPER, GRASP, "torque", TORQUE,
                       PhysicsConfig(pad_points=(0, 0)), r_bar=R_BAR)
    assert torque["ratio"] is None or torque["ratio"] > 1.5, torque


def test_scanned_nearly_convex_box_is_one_hull_and_slips_at_the_coulomb_loads():
    obj = OBJECTS["scanned box 0.2 mm"]
    assert len(convex_parts(obj.mesh)) == 1     # coacd would cut it into 8 parts of ~60 vertices
    _check(obj)


def test_decomposed_mesh_slips_at_the_coulomb_loads():
    obj = OBJECTS["holed box"]
    parts = convex_parts(obj.mesh)
    assert len(parts) >= 4     # the pad face spans several convex parts
    assert all(box_of_part(v, PhysicsConfig().box_part_max_gap) is None for v, _ in parts)   # all meshes
    _check(obj)


@pytest.mark.slow
@pytest.mark.parametrize("points, bounds", [((2, 2), (0.6, 1.2)), ((2, 4), (0.8, 1.2))])
@pytest.mark.parametrize("covered", [0.75, 0.5])
def test_a_face_under_part_of_the_pad_slips_near_its_own_patch_torque(points, bounds, covered):
    """The box's top edge crosses the pad: the patch is 25 mm x covered x 50 mm. Four points
    (the default) never overestimate by more than 20 % but give 0.68 at half cover (two points
    left); eight stay within 20 %."""
    length = covered * B
    pose = GRASP.copy()
    pose[2, 3] = 0.028 - length + 0.5 * B        # the face ends `length` from the pad's tip
    capacity = torsion_capacity(MU, F, A, length)
    torque = slip_load(OBJECTS["primitive box"], GRIPPER, pose, "torque", capacity,
                       PhysicsConfig(pad_points=points), r_bar=mean_radius(A, length))
    assert bounds[0] <= torque["ratio"] <= bounds[1], torque
