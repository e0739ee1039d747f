"""Voxel integration of labelled oriented points (paper 5.1.2): mean normal, majority label, count."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from opgrasp.planner.config import PlannerConfig


@dataclass(frozen=True)
class VoxelGrid:
    """Occupied voxels that survive integration.

    keys : (v, 3) int, grid index; voxel centre = origin + keys * size
    centers : (v, 3) float, m, mean position of the voxel's points, object frame
    normals : (v, 3) float, unit mean normal
    coherence : (v,) float, |sum of unit normals| / count: 1 on a clean face, ~0.7 on an edge
    counts : (v,) int, points per voxel
    labels : (v,) int, majority shape label (hough.PLANE / CYLINDER / OTHER)
    axes : (v, 3) float, unit, cylinder axis of the voxel's majority cluster (object frame)
    occupied_centers : (u, 3) float, m, mean point of every occupied voxel, dropped ones included
        (the object's shape for the hand's clearance check)
    """

    keys: np.ndarray
    centers: np.ndarray
    normals: np.ndarray
    coherence: np.ndarray
    counts: np.ndarray
    labels: np.ndarray
    axes: np.ndarray
    occupied_centers: np.ndarray

    def __len__(self) -> int:
        return len(self.centers)


def _majority(inverse: np.ndarray, values: np.ndarray, n_voxels: int, n_values: int) -> np.ndarray:
    """Most frequent value per voxel (ties: the smaller value)."""
    table = np.bincount(inverse * n_values + values, minlength=n_voxels * n_values)
    return table.reshape(n_voxels, n_values).argmax(axis=1)


def _voxel_codes(points, origin, size):
    keys = np.floor((points - origin) / size + 0.5).astype(np.int64)
    low = keys.min(axis=0)
    span = keys.max(axis=0) - low + 1
    code = ((keys[:, 0] - low[0]) * span[1] + (keys[:, 1] - low[1])) * span[2] + (keys[:, 2] - low[2])
    return keys, code


def thin_per_voxel(points, origin, size: float, cap: int) -> np.ndarray:
    """Indices of at most `cap` points per voxel (the first ones in input order), sorted.

    Keeps the contact-area search bounded for dense clouds (1M points) without changing it at
    the paper's density (~7 points per 10 mm voxel).
    """
    _, code = _voxel_codes(points, origin, size)
    order = np.argsort(code, kind="stable")
    sorted_code = code[order]
    starts = np.flatnonzero(np.r_[True, sorted_code[1:] != sorted_code[:-1]])
    rank = np.arange(len(code)) - np.repeat(starts, np.diff(np.r_[starts, len(code)]))
    return np.sort(order[rank < cap])


def voxelize(points, normals, labels, cluster, cluster_axes, origin, config: PlannerConfig = PlannerConfig()) -> VoxelGrid:
    """Integrate points into `config.voxel_size` voxels anchored at `origin` (the cloud's centroid).

    Voxels with fewer than `voxel_min_points` points, or whose normals disagree
    (coherence below `voxel_min_coherence`, e.g. an edge mixing two faces), cannot carry a plate
    and are dropped here, as 5.1.2 allows.
    """
    keys, code = _voxel_codes(points, origin, config.voxel_size)
    _, first, inverse, counts = np.unique(code, return_index=True, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    v = len(counts)
    sums = np.column_stack([np.bincount(inverse, weights=points[:, i], minlength=v) for i in range(3)])
    nsum = np.column_stack([np.bincount(inverse, weights=normals[:, i], minlength=v) for i in range(3)])
    length = np.linalg.norm(nsum, axis=1)
    coherence = length / counts
    vlabels = _majority(inverse, labels, v, 3)
    n_clusters = len(cluster_axes)
    vcluster = _majority(inverse, cluster + 1, v, n_clusters + 1) - 1
    axes = np.where((vcluster >= 0)[:, None], cluster_axes[np.maximum(vcluster, 0)] if n_clusters else 0.0, 0.0)
    keep = (counts >= config.voxel_min_points) & (coherence >= config.voxel_min_coherence)
    means = sums / counts[:, None]
    return VoxelGrid(keys=keys[first][keep], centers=means[keep],
                     normals=(nsum / np.maximum(length, 1e-12)[:, None])[keep], coherence=coherence[keep],
                     counts=counts[keep], labels=vlabels[keep], axes=np.asarray(axes)[keep], occupied_centers=means)
