"""Plate contact area (paper 5.2): how much of each pad the object's surface covers.

Definition used throughout opgrasp: a pad is the `finger_width` x `finger_length` rectangle of
the plate's contact face, at x = -width/2 (pad 0) and x = +width/2 (pad 1) of the gripper frame.
An oriented point touches a pad when it lies within `contact_tolerance` of the pad's plane, its
normal faces the pad (within 60 deg of the pad's inward direction) and it projects inside the
rectangle. The rectangle is divided into `contact_cell` squares; the contact area is the total
area of the squares that hold at least one touching point. With the paper's density (~10 points
per cm^2) and 5 mm cells a fully covered pad reads about 0.9 of its area (empty cells by chance).
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from opgrasp.planner.config import PlannerConfig
from opgrasp.planner.gripper import Gripper

FACING_COS = 0.5  # a touching point's normal is within 60 deg of the pad's inward direction


def ball_pairs(tree: cKDTree, centers: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """All (i, j) with tree point j within `radius` of centers[i], as two flat index arrays.

    One sparse tree-against-tree query: the pairs come back as arrays, not as a Python list per
    centre. In no particular order.
    """
    pairs = cKDTree(centers).sparse_distance_matrix(tree, radius, output_type="ndarray")
    return pairs["i"].astype(np.int64), pairs["j"].astype(np.int64)


def pad_contact_areas(centers, x_axes, widths, e1, e2, angles, points, normals, tree: cKDTree,
                      gripper: Gripper, config: PlannerConfig = PlannerConfig()) -> np.ndarray:
    """Contact area of both pads for m grasp centres x r rotations about the closing axis.

    centers : (m, 3) grasp centres; x_axes : (m, 3) unit closing axes; widths : (m,) pad separation
    e1, e2 : (m, 3) unit, the approach axis is z = cos(a) e1 + sin(a) e2 for a in `angles` (r,)
    Returns (m, r, 2) float, m^2.
    """
    # A pad rotated by 180 deg about x covers the same rectangle (mirrored cells): evaluate each
    # angle modulo pi once when the cell grid is symmetric, and copy.
    cell = config.contact_cell
    symmetric = all(abs(size / cell - round(size / cell)) < 1e-9 for size in (gripper.finger_width, gripper.finger_length))
    all_angles = np.asarray(angles, dtype=float)
    key = np.round(np.mod(all_angles, np.pi if symmetric else 2 * np.pi), 9)
    unique, back = np.unique(key, return_inverse=True)
    angles = unique
    m, r = len(centers), len(angles)
    n_y = int(np.ceil(gripper.finger_width / cell - 1e-9))
    n_z = int(np.ceil(gripper.finger_length / cell - 1e-9))
    cos_a, sin_a = np.cos(angles), np.sin(angles)
    radius = np.hypot(gripper.finger_width, gripper.finger_length) / 2 + config.contact_tolerance
    areas = np.zeros((m, r, 2))
    if m == 0:
        return areas[:, back.reshape(-1)]
    for side, sign in enumerate((-1.0, 1.0)):
        pad_centers = centers + sign * (widths / 2)[:, None] * x_axes
        i, j = ball_pairs(tree, pad_centers, radius)
        rel = points[j] - pad_centers[i]
        near = np.abs(np.einsum("ij,ij->i", rel, x_axes[i])) <= config.contact_tolerance
        facing = sign * np.einsum("ij,ij->i", normals[j], x_axes[i]) >= FACING_COS
        i, rel = i[near & facing], rel[near & facing]
        u = np.einsum("ij,ij->i", rel, e1[i])[:, None]
        v = np.einsum("ij,ij->i", rel, e2[i])[:, None]
        z = u * cos_a + v * sin_a                      # along the approach axis
        y = u * sin_a - v * cos_a                      # along y = z x x
        iy = np.floor((y + gripper.finger_width / 2) / cell).astype(np.int64)
        iz = np.floor((z + gripper.finger_length / 2) / cell).astype(np.int64)
        inside = (iy >= 0) & (iy < n_y) & (iz >= 0) & (iz < n_z)
        pose = i[:, None] * r + np.arange(r)[None, :]
        code = (pose * (n_y * n_z) + iy * n_z + iz)[inside]
        covered = np.zeros(m * r * n_y * n_z, dtype=bool)
        covered[code] = True
        count = covered.reshape(m * r, n_y * n_z).sum(axis=1)
        areas[:, :, side] = np.minimum(count * cell * cell, gripper.pad_area).reshape(m, r)
    return areas[:, back.reshape(-1)]
