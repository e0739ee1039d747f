"""planner/rank.py's hold term with the table known: gravity's lever about the closing axis."""
import dataclasses

import numpy as np
import pytest

from opgrasp.planner.config import PlannerConfig
from opgrasp.planner.gripper import load_gripper
from opgrasp.planner.rank import gravity_lever, hold_margin, score_grasps

GRIPPER = load_gripper("plate")


def _poses():
    """Closing axis along world x through the origin; the second pose's axis is vertical."""
    poses = np.eye(4)[None].repeat(2, axis=0)
    poses[1, :3, :3] = [[0, 0, 1], [0, 1, 0], [-1, 0, 0]]      # x -> world z
    return poses


def test_gravity_lever_is_the_horizontal_offset_across_the_axis():
    poses = _poses()
    up = (0.0, 0.0, 1.0)
    assert gravity_lever(poses[:1], np.array([0.0, 0.05, 0.0]), up) == pytest.approx([0.05])   # beside: full lever
    assert gravity_lever(poses[:1], np.array([0.3, 0.0, -0.04]), up) == pytest.approx([0.0])  # hanging below
    assert gravity_lever(poses[:1], np.array([0.0, 0.03, -0.04]), up) == pytest.approx([0.03])  # only y counts
    assert gravity_lever(poses[1:], np.array([0.02, 0.05, 0.0]), up) == pytest.approx([0.0])  # vertical axis
    assert gravity_lever(poses[:1], np.array([0.0, 0.0, 0.05]), (0.0, 2.0, 0.0)) == pytest.approx([0.05])  # up along y


def test_hold_uses_gravity_lever_only_with_a_support_plane():
    pose = _poses()[:1]
    com = np.array([0.0, 0.03, -0.04])             # 0.05 m from the axis, 0.03 m of it across gravity
    areas = np.full((1, 2), np.pi * 0.01 ** 2)      # discs of radius 10 mm
    torque = lambda lever: 2 * (2 / 3) * 1.0 * 20.0 * 0.01 / (0.5 * 9.81 * lever)   # noqa: E731
    free = hold_margin(pose, areas, com, 0.5, GRIPPER, PlannerConfig())
    table = dataclasses.replace(PlannerConfig(), support_plane=(0.0, 0.0, 1.0, -0.1))
    held = hold_margin(pose, areas, com, 0.5, GRIPPER, table)
    assert free == pytest.approx([torque(0.05)]) and held == pytest.approx([torque(0.03)])
    # the paper preset ranks by the linear COM term, whatever the support
    paper = PlannerConfig.paper()
    assert score_grasps(pose, areas, com, GRIPPER, paper) == pytest.approx(
        score_grasps(pose, areas, com, GRIPPER, dataclasses.replace(paper, support_plane=(0.0, 0.0, 1.0, -0.1))))
