"""Opposing-voxel pruning (paper 5.1.3): keep a voxel only if a plate laid on it has a partner plate.

For voxel a with normal n, the partner b lies along -n, has a normal within `opposing_max_angle`
of -n, and sits in a search region chosen by a's shape label (5.1.1, fig. 2):
- plane: normals are accurate, a straight prism as wide as the finger;
- cylinder: the normal is uncertain around the axis only, the prism widens across it by
  d * tan(cone_half_angle) at depth d, and stays finger-wide along the axis;
- other: uncertain in both directions, a cone of half-angle `cone_half_angle` around the finger.
The nearest such b (by depth d along -n) must lie within the hand's maximum opening; a b closer
than half a voxel (the far face of a thin wall, `opposing_min_depth`) only when no deeper one exists,
and (issue 9) for a cylinder or other voxel, a b opposed only within `opposing_fallback_angle`
only when no b within `opposing_max_angle` exists (the tilted sides of a rounded or faceted rim).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from opgrasp.planner.config import PlannerConfig
from opgrasp.planner.contact import bounds
from opgrasp.planner.gripper import Gripper
from opgrasp.planner.hough import CYLINDER, PLANE
from opgrasp.planner.voxels import VoxelGrid

@dataclass(frozen=True)
class Opposing:
    """keep : (v,) bool; partner : (v,) int (-1: none); depth : (v,) float, m, (c_a - c_b) . n_a."""

    keep: np.ndarray
    partner: np.ndarray
    depth: np.ndarray


def _opposed_ball_pairs(c, n, query, radius, plane, half_w: float, tan_cone: float, reach: float,
                        min_depth: float, max_angle: float) -> tuple[np.ndarray, np.ndarray]:
    """(a, b) with c_b within radius_a of query_a and n_b within `max_angle` of -n_a.

    The candidates come from a compiled scan of a grid of the voxel centres (`_candidates`):
    per voxel a, the cells under its search region (the part of its ball near the line along
    -n_a, deeper than `min_depth`; plane (v,) bool: a plane's region), tested with a rounding margin.
    Both exact conditions are applied after, in numpy, as before (issue 12: this replaces a
    6-D KD-tree query and numpy filters over ~10x more pairs).
    """
    origin, high = bounds(c)
    extent = high - origin
    size = max(half_w, float(np.cbrt(np.prod(extent + half_w) / (1 << 22))))   # cells of a plate's half width, <= 4M
    shape = np.floor(extent / size).astype(np.int64) + 1
    keys = np.minimum(np.floor((c - origin) / size).astype(np.int64), shape - 1)
    code = (keys[:, 0] * shape[1] + keys[:, 1]) * shape[2] + keys[:, 2]
    order = np.argsort(code, kind="stable")
    start = np.concatenate([[0], np.cumsum(np.bincount(code, minlength=int(np.prod(shape))))]).astype(np.int64)
    a, b = _candidates(c, n, query, radius, plane, half_w, tan_cone, reach, min_depth, np.cos(max_angle),
                       origin, size, shape, start, order)
    # Gathers by np.take and masks by flatnonzero: several times faster than fancy/boolean indexing.
    opposed = np.flatnonzero(np.einsum("ij,ij->i", np.take(n, a, axis=0), np.take(n, b, axis=0)) <= -np.cos(max_angle))
    a, b = np.take(a, opposed), np.take(b, opposed)
    off = np.take(c, b, axis=0) - np.take(query, a, axis=0)
    inside = np.flatnonzero(np.einsum("ij,ij->i", off, off) <= np.take(radius, a) ** 2)
    return np.take(a, inside), np.take(b, inside)


@njit(cache=True, nogil=True)
def _candidates(c, n, query, radius, plane, half_w, tan_cone, reach, min_depth, cos_max, origin, size, shape,
                start, order):   # pragma: no cover (compiled)
    """Pairs (a, b) that may pass: opposed normals, b in a's ball, deeper than `min_depth` along
    -n_a and within `half_w` of that line (a plane; else hypot(half_w, the cone's half width),
    what `find_opposing`'s regions allow); every test loosened by 1e-9 relative."""
    v = c.shape[0]
    cap = 4 * v + 16
    out_a = np.empty(cap, np.int64)
    out_b = np.empty(cap, np.int64)
    k = 0
    lo = np.zeros(3, np.int64)
    hi = np.zeros(3, np.int64)
    loose = 1.0 + 1e-9
    for a in range(v):
        r = radius[a]
        t0 = max(min_depth, reach / 2 - r)                 # depth range the ball allows
        t1 = reach / 2 + r
        wide = half_w if plane[a] else math.hypot(half_w, half_w + t1 * tan_cone)
        for d in range(3):
            side = wide * math.sqrt(max(1.0 - n[a, d] * n[a, d], 0.0)) * loose + 1e-12
            e0, e1 = c[a, d] - t0 * n[a, d], c[a, d] - t1 * n[a, d]
            low = max(min(e0, e1) - side, query[a, d] - r * loose)
            high = min(max(e0, e1) + side, query[a, d] + r * loose)
            lo[d] = max(int(math.floor((low - origin[d]) / size)), 0)
            hi[d] = min(int(math.floor((high - origin[d]) / size)), shape[d] - 1)
        if lo[0] > hi[0] or lo[1] > hi[1] or lo[2] > hi[2]:
            continue
        for i in range(lo[0], hi[0] + 1):
            for j in range(lo[1], hi[1] + 1):
                base = (i * shape[1] + j) * shape[2]
                for q in range(start[base + lo[2]], start[base + hi[2] + 1]):
                    b = order[q]
                    if n[a, 0] * n[b, 0] + n[a, 1] * n[b, 1] + n[a, 2] * n[b, 2] > -cos_max + 1e-9:
                        continue
                    o0, o1, o2 = c[b, 0] - query[a, 0], c[b, 1] - query[a, 1], c[b, 2] - query[a, 2]
                    if o0 * o0 + o1 * o1 + o2 * o2 > r * r * loose:
                        continue
                    w0, w1, w2 = c[b, 0] - c[a, 0], c[b, 1] - c[a, 1], c[b, 2] - c[a, 2]
                    depth = -(w0 * n[a, 0] + w1 * n[a, 1] + w2 * n[a, 2])
                    if depth <= min_depth - 1e-9:
                        continue
                    l0, l1, l2 = w0 + depth * n[a, 0], w1 + depth * n[a, 1], w2 + depth * n[a, 2]
                    bound = half_w if plane[a] else math.hypot(half_w, half_w + max(depth, 0.0) * tan_cone)
                    if l0 * l0 + l1 * l1 + l2 * l2 > bound * bound * loose + 1e-18:
                        continue
                    if k == cap:                               # full: double both
                        cap *= 2
                        grown_a, grown_b = np.empty(cap, np.int64), np.empty(cap, np.int64)
                        grown_a[:k], grown_b[:k] = out_a, out_b
                        out_a, out_b = grown_a, grown_b
                    out_a[k], out_b[k] = a, b
                    k += 1
    return out_a[:k].copy(), out_b[:k].copy()


@njit(cache=True, nogil=True)
def _first_pairs(a, b, d, thin, wide, v):   # pragma: no cover (compiled)
    """(v,) per voxel the index of its first pair in the order (wide, thin, d, b), -1 where it has
    none: what a lexsort by voxel then those keys puts first (a pair's (a, b) is unique, so there
    are no ties), without sorting them all (issue 12: the sort was a fifth of the pruning)."""
    best = np.full(v, -1, np.int64)
    for i in range(a.shape[0]):
        j = best[a[i]]
        if j < 0 or (wide[i], thin[i], d[i], b[i]) < (wide[j], thin[j], d[j], b[j]):
            best[a[i]] = i
    return best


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
    min_depth = config.voxel_size / 2 if config.opposing_min_depth is None else config.opposing_min_depth
    fallback = config.opposing_fallback_angle
    max_angle = config.opposing_max_angle if fallback is None else max(config.opposing_max_angle, fallback)
    a, b = _opposed_ball_pairs(c, n, c - n * (reach / 2), radius, voxels.labels == PLANE, half_w,
                               float(np.tan(config.cone_half_angle)), reach, min_depth, max_angle)

    c_a, c_b, n_a, axes_a = (np.take(arr, idx, axis=0) for arr, idx in ((c, a), (c, b), (n, a), (voxels.axes, a)))
    d = np.einsum("ij,ij->i", c_a - c_b, n_a)
    lateral = (c_b - c_a) + d[:, None] * n_a
    label = np.take(voxels.labels, a)
    axis = axes_a - np.einsum("ij,ij->i", axes_a, n_a)[:, None] * n_a
    axis_len = np.linalg.norm(axis, axis=1)
    axis = axis / np.maximum(axis_len, 1e-12)[:, None]
    along = np.abs(np.einsum("ij,ij->i", lateral, axis))
    across = np.sqrt(np.maximum(np.einsum("ij,ij->i", lateral, lateral) - along ** 2, 0.0))
    cone = half_w + np.maximum(d, 0.0) * np.tan(config.cone_half_angle)
    total = np.linalg.norm(lateral, axis=1)
    in_region = np.where(label == PLANE, total <= half_w,
                         np.where((label == CYLINDER) & (axis_len > 0.5),
                                  (along <= half_w) & (across <= cone), total <= cone))
    ok = np.flatnonzero(in_region & (d > min_depth))
    a, b, d = np.take(a, ok), np.take(b, ok), np.take(d, ok)
    # By voxel, nearest first (ties: lower b); a partner within half a voxel (the other face of a
    # thin wall) only where the voxel has no deeper one, so a pipe's outer face still pairs across
    # the body and its inner face across the wall (never both in the paper preset).
    thin = d <= config.voxel_size / 2
    # Partners only the fallback angle admits come last: a voxel that had one within
    # `opposing_max_angle` keeps it, the others (a rounded or faceted rim) get the nearest wider one.
    # Plane voxels' normals are accurate (the paper's straight prism): they never take a wider one.
    wide = np.einsum("ij,ij->i", np.take(n, a, axis=0), np.take(n, b, axis=0)) > -np.cos(config.opposing_max_angle)
    keep_pair = np.flatnonzero(~wide | (np.take(voxels.labels, a) != PLANE))
    a, b, d, thin, wide = a[keep_pair], b[keep_pair], d[keep_pair], thin[keep_pair], wide[keep_pair]
    first = _first_pairs(a, b, d, thin, wide, v)    # per voxel, as np.lexsort((b, d, thin, wide, a)) orders them
    first = first[first >= 0]
    partner[a[first]] = b[first]
    depth[a[first]] = d[first]
    keep = depth <= gripper.max_opening
    return Opposing(keep=keep, partner=np.where(keep, partner, -1), depth=depth)
