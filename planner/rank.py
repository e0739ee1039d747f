"""Ranking (paper step 5): prefer large contact, closing through the centre of mass, easy reach.

score = w_area * min pad area / pad area + w_com * hold + w_reach * reach, over the weights'
sum, so scores lie in [0, 1]. hold, with `rank_torque` (issue 9): the grip's margin against what
makes a lifted grasp fail, h / (h + hold_scale) with h = min(torque margin, pull margin):
- torque margin: the pads' friction torque about the closing axis, 2 pads x (2/3) mu F R (a
  uniformly pressed disc of radius R = sqrt(area / pi) of the smaller patch; Howe & Cutkosky,
  "Practical force-motion models for sliding manipulation", IJRR 1996), against the weight's
  torque m g d. d is gravity's lever about the closing axis when the support plane is known
  (gravity along -its normal: the object is lifted as it rests), else the centre of mass's
  distance from the closing axis (the lever for the worst direction of gravity). With
  `hold_curvature` R is instead the patch a rigid pad presses on a curved face (planner/patch.py;
  the pipeline passes it as `radius`). Held out by
  object in the criterion study's 30-70 % regimes this term ranks lift success at AUC 0.76-0.93
  with gravity's lever against 0.50-0.76 with the distance (experiments/results/study/study.md);
- pull margin: the pads' friction along them, 2 mu F, against the weight m g.
Without `rank_torque` (the paper preset): hold = 1 - min(d / max opening, 1).
With `rank_paper_first`, score = (score + 1) / 2 where the smaller pad passes the paper's
half-pad test and score / 2 where only the offered-area test (offer.py) accepted it.
reach, without a current hand pose: (1 + z . preferred_approach) / 2 (approach from above by
default; against the support plane's normal when one is given, i.e. away from the table). With `from_pose` (4x4, gripper -> object frame):
the mean of 1 - rotation angle / pi (a plate hand turned 180 deg about its approach axis is the
same hand, so the smaller of the two angles) and exp(-translation / 0.2 m).
"""
from __future__ import annotations

import numpy as np

from opgrasp.errors import OpgraspError
from opgrasp.planner.config import PlannerConfig
from opgrasp.planner.gripper import Gripper



def _rotation_angle(r_a: np.ndarray, r_b: np.ndarray) -> np.ndarray:
    """(k,) angle of r_a^T r_b for (k, 3, 3) r_a and (3, 3) r_b."""
    trace = np.einsum("kji,ji->k", r_a, r_b)
    return np.arccos(np.clip((trace - 1) / 2, -1.0, 1.0))


def reach_term(poses: np.ndarray, config: PlannerConfig, from_pose: np.ndarray | None = None) -> np.ndarray:
    if from_pose is None:
        # Away from the support when there is one (approach against its normal), else the default.
        pref = np.asarray(config.preferred_approach if config.support_plane is None
                          else -np.asarray(config.support_plane[:3]), dtype=float)
        pref = pref / np.linalg.norm(pref)
        return (1 + poses[:, :3, 2] @ pref) / 2
    from_pose = np.asarray(from_pose, dtype=float)
    flip = np.diag([-1.0, -1.0, 1.0])                       # 180 deg about the approach axis
    angle = np.minimum(_rotation_angle(poses[:, :3, :3], from_pose[:3, :3]),
                       _rotation_angle(poses[:, :3, :3], from_pose[:3, :3] @ flip))
    travel = np.linalg.norm(poses[:, :3, 3] - from_pose[:3, 3], axis=1)
    return 0.5 * (1 - angle / np.pi) + 0.5 * np.exp(-travel / config.travel_scale)


GRAVITY = 9.81  # m/s^2


def hold_margin(poses, areas, center_of_mass, mass: float, gripper: Gripper,
                config: PlannerConfig = PlannerConfig(), backoff=None, radius=None) -> np.ndarray:
    """(k,) min(torque margin, pull margin) of (k, 4, 4) poses with (k, 2) pad areas (see above).

    backoff : (k,) m, how far each hand was backed off: the contact (and the lever's origin) is
    that far ahead of the pads' centre along the approach.
    radius : (k,) m, the torque radius R where known (`patch.torque_radius`, `hold_curvature`);
    else sqrt(area / pi) of the smaller pad.
    """
    weight = mass * GRAVITY
    friction = config.friction * gripper.max_grip_force
    radius = np.sqrt(areas.min(axis=1) / np.pi) if radius is None else np.asarray(radius, dtype=float)
    if backoff is not None:
        poses = poses.copy()
        poses[:, :3, 3] += np.asarray(backoff)[:, None] * poses[:, :3, 2]
    lever = (com_distance(poses, center_of_mass) if config.support_plane is None
             else gravity_lever(poses, center_of_mass, config.support_plane[:3]))
    torque = 2 * (2 / 3) * friction * radius / np.maximum(weight * lever, 1e-12)
    return np.minimum(torque, 2 * friction / max(weight, 1e-12))


def com_distance(poses, center_of_mass) -> np.ndarray:
    """(k,) m, distance of the centre of mass from each pose's closing axis (through its centre)."""
    offset = np.asarray(center_of_mass) - poses[:, :3, 3]
    along = np.einsum("ij,ij->i", offset, poses[:, :3, 0])
    return np.sqrt(np.maximum(np.einsum("ij,ij->i", offset, offset) - along ** 2, 0))


def gravity_lever(poses, center_of_mass, up) -> np.ndarray:
    """(k,) m, lever of gravity (along -up) about each pose's closing axis: |((c - p) x up) . x|;
    0 where the centre of mass hangs below (or stands above) the axis, or the axis is vertical."""
    offset = np.asarray(center_of_mass, dtype=float) - poses[:, :3, 3]
    up = np.asarray(up, dtype=float) / np.linalg.norm(up)
    return np.abs(np.einsum("ij,ij->i", np.cross(offset, up), poses[:, :3, 0]))


def score_grasps(poses, areas, center_of_mass, gripper: Gripper, config: PlannerConfig = PlannerConfig(),
                 from_pose=None, mass: float | None = None, backoff=None, hold=None) -> np.ndarray:
    """(k,) scores in [0, 1] for (k, 4, 4) poses with (k, 2) pad areas.

    mass : kg, needed with `rank_torque` (the pipeline estimates it when the object gives none).
    backoff : (k,) m, the candidates' back-off (see `hold_margin`).
    hold : (k,) the candidates' `hold_margin`, when already computed.
    """
    total = config.weight_area + config.weight_com + config.weight_reach
    area = np.clip(areas.min(axis=1) / gripper.pad_area, 0, 1)
    if config.rank_torque:
        if mass is None:
            raise OpgraspError("the torque-aware ranking needs the object's mass; pass mass=KG")
        if hold is None:
            hold = hold_margin(poses, areas, center_of_mass, mass, gripper, config, backoff)
        com = hold / (hold + config.hold_scale)
    else:
        com = 1 - np.minimum(com_distance(poses, center_of_mass) / gripper.max_opening, 1)
    reach = reach_term(poses, config, from_pose)
    score = (config.weight_area * area + config.weight_com * com + config.weight_reach * reach) / total
    if config.rank_paper_first:
        return (score + (area >= config.min_contact_area_frac)) / 2
    return score


def estimated_mass(points: np.ndarray, config: PlannerConfig = PlannerConfig()) -> float:
    """kg, `config.density` x the volume of the points' convex hull: the stated default when the
    object gives no mass (a hull overestimates a cup's volume; the ranking only needs the scale)."""
    from scipy.spatial import ConvexHull, QhullError
    try:
        return float(config.density * ConvexHull(points).volume)
    except (QhullError, ValueError):       # flat or degenerate cloud: no volume
        return 0.0
