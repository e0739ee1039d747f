"""Every shipped everyday object builds a MuJoCo scene, settles on the table and runs a trial stably."""
import numpy as np
import pytest

from opgrasp.planner.everyday import everyday_names, load_everyday
from opgrasp.planner.gripper import Gripper
from opgrasp.sim import build_scene, trial_result


@pytest.mark.parametrize("name", everyday_names())
def test_everyday_object_simulates_without_unstable(name):
    obj = load_everyday(name)
    scene = build_scene(obj, Gripper(), protocol="table")
    pose = np.eye(4)
    pose[:3, 3] = [0.0, 0.0, 0.5]            # the hand closes on air high above the object
    result = trial_result(scene, pose)
    assert result["outcome"] == "missed", result
    settled = scene.settled_qpos
    assert settled is not None and np.isfinite(settled).all()
    # resting on the table: the object neither fell through nor flew off
    assert -0.01 < settled[2] < 0.05
