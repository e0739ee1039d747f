"""Opposing-voxel pruning (paper 5.1.3): keep a voxel only if a plate laid on it has a partner plate.

For voxel a with normal n, the partner b lies along -n, has a normal within `opposing_max_angle`
of -n, and sits in a search region chosen by a's shape label (5.1.1, fig. 2):
- plane: normals are accurate, a straight prism as wide as the finger;
- cylinder: the normal is uncertain around the axis only, the prism widens across it by
  d * tan(cone_half_angle) at depth d, and stays finger-wide along the axis;
- other: uncertain in both directions, a cone of half-angle `cone_half_angle` around the finger.
The nearest such b (by depth d along -n) must lie within the hand's maximum opening.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from opgrasp.planner.config import PlannerConfig
from opgrasp.planner.contact import ball_pairs
from opgrasp.planner.gripper import Gripper
from opgrasp.planner.hough import CYLINDER, PLANE
from opgrasp.planner.voxels import VoxelGrid


@dataclass(frozen=True)
class Opposing:
    """keep : (v,) bool; partner : (v,) int (-1: none); depth : (v,) float, m, (c_a - c_b) . n_a."""

    keep: np.ndarray
    partner: np.ndarray
    depth: np.ndarray


def find_opposing(voxels: VoxelGrid, gripper: Gripper, config: PlannerConfig = PlannerConfig()) -> Opposing:
    """Nearest opposing voxel of every voxel, by a KD-tree ball query around each search region."""
    v = len(voxels)
    partner = np.full(v, -1)
    depth = np.full(v, np.inf)
    if v == 0:
        return Opposing(np.zeros(0, bool), partner, depth)
    c, n = voxels.centers, voxels.normals
    reach = gripper.max_opening + config.voxel_size          # search a little past the opening
    half_w = gripper.finger_width / 2
    widen = np.where(voxels.labels == PLANE, 0.0, reach * np.tan(config.cone_half_angle))
    radius = np.hypot(reach / 2, half_w + widen)
    a, b = ball_pairs(cKDTree(c), c - n * (reach / 2), radius)

    d = np.einsum("ij,ij->i", c[a] - c[b], n[a])
    lateral = (c[b] - c[a]) + d[:, None] * n[a]
    label = voxels.labels[a]
    axis = voxels.axes[a] - np.einsum("ij,ij->i", voxels.axes[a], n[a])[:, None] * n[a]
    axis_len = np.linalg.norm(axis, axis=1)
    axis = axis / np.maximum(axis_len, 1e-12)[:, None]
    along = np.abs(np.einsum("ij,ij->i", lateral, axis))
    across = np.sqrt(np.maximum(np.einsum("ij,ij->i", lateral, lateral) - along ** 2, 0.0))
    cone = half_w + np.maximum(d, 0.0) * np.tan(config.cone_half_angle)
    total = np.linalg.norm(lateral, axis=1)
    in_region = np.where(label == PLANE, total <= half_w,
                         np.where((label == CYLINDER) & (axis_len > 0.5),
                                  (along <= half_w) & (across <= cone), total <= cone))
    opposed = np.einsum("ij,ij->i", n[a], n[b]) <= -np.cos(config.opposing_max_angle)
    ok = in_region & opposed & (d > config.voxel_size / 2)
    a, b, d = a[ok], b[ok], d[ok]
    order = np.lexsort((d, a))                               # by voxel, nearest first
    a, b, d = a[order], b[order], d[order]
    first = np.unique(a, return_index=True)[1]
    partner[a[first]] = b[first]
    depth[a[first]] = d[first]
    keep = depth <= gripper.max_opening
    return Opposing(keep=keep, partner=np.where(keep, partner, -1), depth=depth)
