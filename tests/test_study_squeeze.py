"""experiments/squeeze.py on the study's known reversal geometry (tests/test_study_slip.py): the
box taken from above 2 cm off its centre of mass, the hand turned 4 deg about the approach and
3 deg about the pad's width. Slippery pads square it (two or more points a pad), grippy ones hold
it at one point a pad, which the squeeze state must report before the lift."""
import numpy as np
from scipy.spatial.transform import Rotation

from opgrasp.experiments.squeeze import squeeze_state
from opgrasp.planner.gripper import load_gripper
from opgrasp.planner.objects import load_builtin
from opgrasp.sim import PhysicsConfig, build_scene

GRIPPER = load_gripper()
FROM_ABOVE = np.array([[1.0, 0, 0], [0, -1, 0], [0, 0, -1]])


def test_squeeze_state_sees_the_one_point_pinch_of_grippy_pads():
    box = load_builtin("box")
    pose = np.eye(4)
    pose[:3, 3] = [0.0, 0.02, float(box.mesh.bounds[1, 2]) - GRIPPER.finger_length / 2]
    pose[:3, :3] = FROM_ABOVE @ Rotation.from_euler("zy", [4.0, 3.0], degrees=True).as_matrix()
    state = {}
    for mu in (0.3, 1.0):
        scene = build_scene(box, GRIPPER, PhysicsConfig(friction=(mu, 0.001, 1e-4), grip_force=10.0), "table")
        state[mu] = squeeze_state(scene, pose)
    assert state[0.3][0] == "lifted" and state[0.3][1] >= 2
    assert state[1.0][0] == "slipped" and state[1.0][1] == 1
    assert state[0.3][2] > state[1.0][2]          # slippery pads turn the box flat while squeezing
