"""Voxel integration of labelled oriented points (paper 5.1.2): mean normal, majority label, count."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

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


def group_codes(code: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`np.unique(code, return_inverse=True, return_counts=True)` for non-negative int codes.

    Voxel and Hough-bin codes are dense (a few thousand values for a million points), so a
    bincount over the code range replaces the sort; sparse codes fall back to `np.unique`.
    """
    top = int(code.max()) + 1 if len(code) else 0
    if top > 4 * len(code) + 4096:
        uniq, inverse, counts = np.unique(code, return_inverse=True, return_counts=True)
        return uniq, inverse.reshape(-1), counts
    counts = np.bincount(code, minlength=top)
    uniq = np.flatnonzero(counts)
    slot = np.zeros(top, dtype=np.int64)
    slot[uniq] = np.arange(len(uniq))
    return uniq, slot[code], counts[uniq]


def stable_group_order(inverse: np.ndarray, n_groups: int) -> np.ndarray:
    """Indices sorting `inverse` by group, input order within a group (a stable argsort).

    With fewer than 65,536 groups the keys fit 16 bits, where numpy's stable sort is a radix sort.
    """
    keys = inverse.astype(np.uint16) if n_groups <= np.iinfo(np.uint16).max else inverse
    return np.argsort(keys, kind="stable")


def key_range(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lowest key and span (highest - lowest + 1) of (n, 3) integer keys, per column.

    Column by column: numpy's `min(axis=0)` over rows of three is ~10x slower on a million rows.
    """
    low = np.array([keys[:, i].min() for i in range(keys.shape[1])])
    high = np.array([keys[:, i].max() for i in range(keys.shape[1])])
    return low, high - low + 1


def _voxel_codes(points, origin, size):
    """(n,) codes from 0 of the points' integer voxel keys floor((p - origin) / size + 0.5), and
    the lowest key and span of the codes (one compiled pass per step, no (n, 3) temporaries)."""
    return _codes_kernel(np.ascontiguousarray(points, dtype=float), np.asarray(origin, dtype=float), float(size))


@njit(cache=True, nogil=True)
def _codes_kernel(points, origin, size):   # pragma: no cover (compiled)
    n = points.shape[0]
    keys = np.empty((n, 3), np.int64)
    low = np.full(3, np.iinfo(np.int64).max)
    high = np.full(3, np.iinfo(np.int64).min)
    for i in range(n):
        for d in range(3):
            key = int(np.floor((points[i, d] - origin[d]) / size + 0.5))
            keys[i, d] = key
            low[d] = min(low[d], key)
            high[d] = max(high[d], key)
    span = high - low + 1
    code = np.empty(n, np.int64)
    for i in range(n):
        code[i] = ((keys[i, 0] - low[0]) * span[1] + (keys[i, 1] - low[1])) * span[2] + (keys[i, 2] - low[2])
    return code, low, span


@njit(cache=True, nogil=True)
def group_sums(inverse, values, groups):   # pragma: no cover (compiled)
    """(groups, m) sums of the (n, m) values per group, added in input order: column by column
    what `np.bincount(inverse, weights=values[:, j], minlength=groups)` gives, in one pass."""
    out = np.zeros((groups, values.shape[1]))
    for i in range(inverse.shape[0]):
        for j in range(values.shape[1]):
            out[inverse[i], j] += values[i, j]
    return out


@njit(cache=True, nogil=True)
def row_sum(points):   # pragma: no cover (compiled)
    """`points.sum(axis=0)` value for value (numpy adds the rows in order, column by column),
    without numpy's slow reduction over rows of three; `row_sum(p) / len(p)` is `p.mean(axis=0)`."""
    out = np.zeros(points.shape[1])
    for i in range(points.shape[0]):
        for j in range(points.shape[1]):
            out[j] += points[i, j]
    return out


def _typical_count(counts: np.ndarray) -> float:
    """`np.median(np.take(counts, inverse))`, the count of the voxel a typical point lies in, from
    the voxel counts alone: each voxel's count repeated count times, sorted."""
    c = np.sort(counts)
    cum = np.cumsum(c)                          # points in voxels up to each, sorted by count
    n = int(cum[-1])
    pick = np.searchsorted(cum, [(n - 1) // 2, n // 2], side="right")   # sorted positions of the middle pair
    return float((c[pick[0]] + c[pick[1]]) / 2.0)


def _decode(code, low, span) -> np.ndarray:
    """Voxel keys (v, 3) of codes made by `_voxel_codes`."""
    return np.column_stack(np.unravel_index(code, tuple(span))) + low


def thin_per_voxel(points, origin, size: float, cap: int) -> np.ndarray:
    """Indices of at most `cap` points per voxel (the first ones in input order), sorted.

    Keeps the contact-area search bounded for dense clouds (1M points) without changing it at
    the paper's density (~7 points per 10 mm voxel).
    """
    code = _voxel_codes(points, origin, size)[0]
    _, inverse, counts = group_codes(code)
    if counts.max(initial=0) <= cap:             # nothing to thin (the paper's density)
        return np.arange(len(code))
    order = stable_group_order(inverse, len(counts))
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    rank = np.arange(len(code)) - np.repeat(starts, counts)
    return np.sort(order[rank < cap])


def face_groups(normals: np.ndarray) -> np.ndarray:
    """(n,) int in 0..5: the nearest of the six directions +-a_k, a_k the principal axes of the
    cloud's normals (eigenvectors of sum n n^T; a box's or a slab's face normals).

    Points of one voxel in different groups lie on different faces: the two faces of a wall
    thinner than the voxel, or a slab's side and its top. Deterministic (no seed): eigh of 3 x 3.
    """
    if len(normals) == 0:
        return np.zeros(0, dtype=np.int64)
    axes = np.linalg.eigh(normals.T @ normals)[1]
    along = normals @ axes
    k = np.abs(along).argmax(axis=1)
    return 2 * k + (np.take_along_axis(along, k[:, None], axis=1)[:, 0] > 0)


def voxelize(points, normals, labels, cluster, cluster_axes, origin, config: PlannerConfig = PlannerConfig()) -> VoxelGrid:
    """Integrate points into `config.voxel_size` voxels anchored at `origin` (the cloud's centroid).

    Voxels with fewer than `voxel_min_points` points, or whose normals disagree
    (coherence below `voxel_min_coherence`, e.g. an edge mixing two faces), cannot carry a plate
    and are dropped here, as 5.1.2 allows. With `voxel_split_faces` (our addition) the points of
    such an incoherent voxel are integrated per face group of their normal instead, so that both
    faces of a wall thinner than a voxel, or a slab's side beside its top, survive as voxels of
    their own; coherent voxels are the paper's.
    """
    code, low, span = _voxel_codes(points, origin, config.voxel_size)
    n_sub = 6 if config.voxel_split_faces else 1      # per (cell, face group)
    if config.voxel_split_faces:
        # Only voxels the coherence filter would drop are split: the paper's voxels stay as they are.
        _, inv0, counts0 = group_codes(code)
        nsum0 = group_sums(inv0, np.ascontiguousarray(normals, dtype=float), len(counts0))
        mixed = np.linalg.norm(nsum0, axis=1) / counts0 < config.voxel_min_coherence
        code = code * n_sub + np.where(np.take(mixed, inv0), face_groups(normals), 0)
    uniq, inverse, counts = group_codes(code)
    v = len(counts)
    sums = group_sums(inverse, np.ascontiguousarray(points, dtype=float), v)
    nsum = group_sums(inverse, np.ascontiguousarray(normals, dtype=float), v)
    length = np.linalg.norm(nsum, axis=1)
    coherence = length / counts
    vlabels = _majority(inverse, labels, v, 3)
    n_clusters = len(cluster_axes)
    vcluster = _majority(inverse, cluster + 1, v, n_clusters + 1) - 1
    axes = np.where((vcluster >= 0)[:, None], cluster_axes[np.maximum(vcluster, 0)] if n_clusters else 0.0, 0.0)
    # Sparse voxels off a face (noise tails in dense clouds) would put a pad plane beside the surface.
    # The count of the voxel a typical point lies in (not the median voxel, which the tails outnumber).
    typical = _typical_count(counts)
    min_count = max(config.voxel_min_points, config.voxel_min_count_frac * typical)
    keep = (counts >= min_count) & (coherence >= config.voxel_min_coherence)
    means = sums / counts[:, None]
    cells = uniq // n_sub
    return VoxelGrid(keys=_decode(cells, low, span)[keep], centers=means[keep],
                     normals=(nsum / np.maximum(length, 1e-12)[:, None])[keep], coherence=coherence[keep],
                     counts=counts[keep], labels=vlabels[keep], axes=np.asarray(axes)[keep], occupied_centers=means)
