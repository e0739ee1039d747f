"""Plate contact area (paper 5.2): how much of each pad the object's surface covers.

Definition used throughout opgrasp: a pad is the `finger_width` x `finger_length` rectangle of
the plate's contact face, at x = -width/2 (pad 0) and x = +width/2 (pad 1) of the gripper frame.
An oriented point touches a pad when it lies within `contact_tolerance` of the pad's plane, its
normal faces the pad (within acos(`facing_cos`) = 60 deg of the pad's inward direction) and it projects inside the
rectangle. The rectangle is divided into `contact_cell` squares; the contact area is the total
area of the squares that hold at least one touching point. With the paper's density (~10 points
per cm^2) and 5 mm cells a fully covered pad reads about 0.9 of its area (empty cells by chance).

Speed: one compiled kernel (`_count_cells`, numba) visits, per pad, the points of the few grid
cells its ball overlaps (`PointGrid`), tests the tolerance and facing once, and marks the pad cells
of every rotation; no (pad, point) pair arrays are made. `_touching_points` and `_covered_cells`
are the same definition in vectorised numpy: the reference the kernel is tested against.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.spatial import cKDTree

from opgrasp.planner.config import PlannerConfig
from opgrasp.planner.gripper import Gripper


def ball_pairs(tree: cKDTree, centers: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """All (i, j) with tree point j within `radius` of centers[i], as two flat index arrays.

    One sparse tree-against-tree query: the pairs come back as arrays, not as a Python list per
    centre. In no particular order.
    """
    pairs = cKDTree(centers).sparse_distance_matrix(tree, radius, output_type="ndarray")
    return pairs["i"].astype(np.int64), pairs["j"].astype(np.int64)


@dataclass(frozen=True)
class PointGrid:
    """Oriented points bucketed into cubic cells over their bounding box, in cell order.

    points, normals : (n, 3), sorted by cell; origin : (3,) m, the lowest corner; size : m;
    shape : (3,) int, cells per axis; start : (cells + 1,) int, the points of cell c are
    start[c]:start[c + 1]. Cells along z are consecutive, so a box of cells is one run per (x, y).
    columns : (6, n), points and normals transposed: the contact kernel reads each coordinate as
    a contiguous run, which the compiler vectorises (~1.8x faster than rows of three, issue 12).
    """

    points: np.ndarray
    normals: np.ndarray
    origin: np.ndarray
    size: float
    shape: np.ndarray
    start: np.ndarray
    columns: np.ndarray


_MAX_GRID_CELLS = 1 << 22   # 4M cells (32 MB of starts): a larger bounding box gets coarser cells


def bounds(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lowest and highest corner of (n, 3) points, column by column: numpy's `min(axis=0)` over
    rows of three is ~10x slower."""
    return (np.array([points[:, i].min() for i in range(points.shape[1])]),
            np.array([points[:, i].max() for i in range(points.shape[1])]))


def point_grid(points, normals, size: float) -> PointGrid:
    """Bucket points into cells of at least `size` m (coarser if the box would need too many)."""
    points, normals = np.asarray(points, dtype=float), np.asarray(normals, dtype=float)
    origin, high = bounds(points) if len(points) else (np.zeros(3), np.zeros(3))
    extent = high - origin
    size = max(float(size), float(np.cbrt(np.prod(extent + size) / _MAX_GRID_CELLS)))
    shape = np.floor(extent / size).astype(np.int64) + 1
    sorted_points, sorted_normals, start, columns = _bucket(np.ascontiguousarray(points),
                                                            np.ascontiguousarray(normals), origin, size, shape)
    return PointGrid(sorted_points, sorted_normals, origin, size, shape, start, columns)


@njit(cache=True, nogil=True)
def _bucket(points, normals, origin, size, shape):   # pragma: no cover (compiled)
    """Counting sort of the points by cell (x, then y, then z; input order within a cell, as a
    stable argsort of the cell codes): sorted points, normals, the cells' starts, and both sorted
    arrays as (6, n) columns (`PointGrid.columns`), written in the same pass."""
    n = points.shape[0]
    code = np.empty(n, np.int64)
    start = np.zeros(shape[0] * shape[1] * shape[2] + 1, np.int64)
    for i in range(n):
        k0 = min(int(np.floor((points[i, 0] - origin[0]) / size)), shape[0] - 1)
        k1 = min(int(np.floor((points[i, 1] - origin[1]) / size)), shape[1] - 1)
        k2 = min(int(np.floor((points[i, 2] - origin[2]) / size)), shape[2] - 1)
        code[i] = (k0 * shape[1] + k1) * shape[2] + k2
        start[code[i] + 1] += 1
    for c in range(1, start.shape[0]):
        start[c] += start[c - 1]
    fill = start[:-1].copy()
    out_p = np.empty_like(points)
    out_n = np.empty_like(normals)
    columns = np.empty((6, n))
    for i in range(n):
        j = fill[code[i]]
        fill[code[i]] += 1
        for d in range(3):          # element by element: a row slice per point costs more
            out_p[j, d] = points[i, d]
            out_n[j, d] = normals[i, d]
            columns[d, j] = points[i, d]
            columns[3 + d, j] = normals[i, d]
    return out_p, out_n, start, columns


def contact_grid(points, normals, gripper: Gripper, config: PlannerConfig) -> PointGrid:
    """The grid the contact kernel searches: cells of a quarter of the pad's query radius (7 mm
    for the plate hand; measured on the box: whole-radius cells scan ~1.5x more points than half-
    radius ones, and quarter-radius cells take ~10 % less time than half-radius ones)."""
    return point_grid(points, normals, _query_radius(gripper, config) / 4)


def pad_contact_areas(centers, x_axes, widths, e1, e2, angles, points, normals, tree=None,
                      gripper: Gripper = Gripper(), config: PlannerConfig = PlannerConfig()) -> np.ndarray:
    """Contact area of both pads for m grasp centres x r rotations about the closing axis.

    centers : (m, 3) grasp centres; x_axes : (m, 3) unit closing axes; widths : (m,) pad separation
    e1, e2 : (m, 3) unit, the approach axis is z = cos(a) e1 + sin(a) e2 for a in `angles` (r,)
    tree : a `PointGrid` of (points, normals) to reuse; anything else (None, a cKDTree) builds one.
    Returns (m, r, 2) float, m^2.
    """
    # A pad rotated by 180 deg about x covers the same rectangle (mirrored cells): evaluate each
    # angle modulo pi once when the cell grid is symmetric, and copy.
    cell = config.contact_cell
    symmetric = all(abs(size / cell - round(size / cell)) < 1e-9 for size in (gripper.finger_width, gripper.finger_length))
    all_angles = np.asarray(angles, dtype=float)
    key = np.round(np.mod(all_angles, np.pi if symmetric else 2 * np.pi), 9)
    unique, back = np.unique(key, return_inverse=True)
    m = len(centers)
    if m == 0:
        return np.zeros((0, len(all_angles), 2))
    radius = _query_radius(gripper, config)
    grid = tree if isinstance(tree, PointGrid) else contact_grid(points, normals, gripper, config)
    # Both pads of every centre: pad p = side * m + centre, side 0 at -x.
    sign = np.repeat([-1.0, 1.0], m)
    twice = (lambda a: np.concatenate([a, a]))       # np.tile(a, (2, 1)), without its overhead
    x2 = twice(np.asarray(x_axes, dtype=float))
    half = np.asarray(widths, dtype=float) / 2
    pad_centers = twice(np.asarray(centers, dtype=float)) + (sign * twice(half))[:, None] * x2
    n_y = int(np.ceil(gripper.finger_width / cell - 1e-9))
    n_z = int(np.ceil(gripper.finger_length / cell - 1e-9))
    count = _count_cells(pad_centers, x2, sign, twice(np.asarray(e1, dtype=float)), twice(np.asarray(e2, dtype=float)),
                         np.cos(unique), np.sin(unique), grid.columns, grid.origin, grid.size,
                         grid.shape, grid.start, radius, config.contact_tolerance, config.facing_cos,
                         gripper.finger_width / 2, gripper.finger_length / 2, cell, n_y, n_z)
    areas = np.minimum(count * cell * cell, gripper.pad_area).reshape(2, m, len(unique)).transpose(1, 2, 0)
    return areas[:, back.reshape(-1)]


@njit(cache=True, nogil=True)
def _count_cells(pad_centers, x_axes, sign, e1, e2, cos_a, sin_a, columns, origin, size, shape, start,
                 radius, tol, facing_cos, half_w, half_l, cell, n_y, n_z):   # pragma: no cover (compiled)
    """(pads, r) pad cells holding a touching point; the arithmetic of `_touching_points` and
    `_covered_cells`, operation for operation, so the counts are theirs.

    Branch-free (issue 12): whether a point passes the ball, tolerance and facing tests is random,
    so a branch per test is mispredicted about half the time. Each pad's scanned points are tested
    with no branch, the passing ones' (u, v) compacted into a buffer, and their cell slots for
    each rotation computed in a loop the compiler vectorises before the scattered marks
    (an outside point marks the spare slot): ~2x faster on the box."""
    n_pads, r = pad_centers.shape[0], cos_a.shape[0]
    n_cells = n_y * n_z
    counts = np.zeros((n_pads, r), np.int64)
    spare = r * n_cells                                 # the slot outside points mark
    covered = np.zeros(r * n_cells + 1, np.bool_)
    r2 = radius * radius
    lo = np.zeros(3, np.int64)
    hi = np.zeros(3, np.int64)
    n = columns.shape[1]
    px, py, pz, nx, ny, nz = columns[0], columns[1], columns[2], columns[3], columns[4], columns[5]
    us, vs = np.empty(n), np.empty(n)
    ext_y = max(half_w, n_y * cell - half_w)        # the cell grid's half extents (it may overhang)
    ext_z = max(half_l, n_z * cell - half_l)
    slots = np.empty(n, np.int64)
    for p in range(n_pads):
        covered[:] = False
        c0, c1, c2 = pad_centers[p, 0], pad_centers[p, 1], pad_centers[p, 2]
        x0, x1, x2 = x_axes[p, 0], x_axes[p, 1], x_axes[p, 2]
        a0, a1, a2 = e1[p, 0], e1[p, 1], e1[p, 2]
        b0, b1, b2 = e2[p, 0], e2[p, 1], e2[p, 2]
        s = sign[p]
        for d in range(3):
            # Only the ball's slab within `tol` of the pad plane can touch: its extent along world
            # axis d is radius * sqrt(1 - x_d^2) + tol * |x_d| (a hair wider for rounding), which
            # scans ~1/3 of the ball's cube of cells for a face-aligned pad.
            xd = x_axes[p, d]
            # The pad's cell grid, turned to each rotation, within `tol` of its plane is
            # smaller still (a back-off's single rotation: ~1/4 fewer points scanned).
            rect = 0.0
            for a in range(r):
                ydir = sin_a[a] * e1[p, d] - cos_a[a] * e2[p, d]
                zdir = cos_a[a] * e1[p, d] + sin_a[a] * e2[p, d]
                rect = max(rect, abs(ydir) * ext_y + abs(zdir) * ext_z)
            reach = min(radius, radius * np.sqrt(max(1.0 - xd * xd, 0.0)) + tol * abs(xd),
                        rect + tol * abs(xd)) * (1 + 1e-9) + 1e-12
            lo[d] = max(int(np.floor((pad_centers[p, d] - reach - origin[d]) / size)), 0)
            hi[d] = min(int(np.floor((pad_centers[p, d] + reach - origin[d]) / size)), shape[d] - 1)
        if lo[0] > hi[0] or lo[1] > hi[1] or lo[2] > hi[2]:
            continue                                    # the slab misses the points' box
        m = 0
        for i in range(lo[0], hi[0] + 1):
            for j in range(lo[1], hi[1] + 1):
                base = (i * shape[1] + j) * shape[2]
                for q in range(start[base + lo[2]], start[base + hi[2] + 1]):
                    r0 = px[q] - c0
                    r1 = py[q] - c1
                    r2_ = pz[q] - c2
                    touch = ((r0 * r0 + r1 * r1 + r2_ * r2_ <= r2) & (abs(r0 * x0 + r1 * x1 + r2_ * x2) <= tol)
                             & (s * (nx[q] * x0 + ny[q] * x1 + nz[q] * x2) >= facing_cos))
                    us[m] = r0 * a0 + r1 * a1 + r2_ * a2
                    vs[m] = r0 * b0 + r1 * b1 + r2_ * b2
                    m += touch                          # kept only where it touches
        for a in range(r):
            ca, sa, first = cos_a[a], sin_a[a], a * n_cells
            for t in range(m):
                iy = np.floor((us[t] * sa - vs[t] * ca + half_w) / cell)
                iz = np.floor((us[t] * ca + vs[t] * sa + half_l) / cell)
                cy = min(max(iy, 0.0), n_y - 1.0)
                cz = min(max(iz, 0.0), n_z - 1.0)
                inside = (cy == iy) & (cz == iz)
                slots[t] = (first + int(cy) * n_z + int(cz)) * inside + spare * (1 - inside)
            for t in range(m):
                covered[slots[t]] = True
        for a in range(r):
            counts[p, a] = covered[a * n_cells:(a + 1) * n_cells].sum()
    return counts


def _query_radius(gripper: Gripper, config: PlannerConfig) -> float:
    """Radius of the ball around a pad centre that holds every point the pad can touch.

    The definition's ball is half the pad's diagonal plus the tolerance; a point within the
    tolerance of the plane and on the cell grid is also within the corner of the grid slab,
    sqrt(grid half-diagonal^2 + tolerance^2), which is smaller: ~15 % fewer pairs, same points.
    """
    cell, tol = config.contact_cell, config.contact_tolerance
    defined = np.hypot(gripper.finger_width, gripper.finger_length) / 2 + tol
    half_grid = [max(size / 2, np.ceil(size / cell - 1e-9) * cell - size / 2)
                 for size in (gripper.finger_width, gripper.finger_length)]
    corner = np.sqrt(half_grid[0] ** 2 + half_grid[1] ** 2 + tol ** 2) * (1 + 1e-9)   # margin for rounding
    return float(min(defined, corner))


def _touching_points(pad_centers, x_axes, sign, e1, e2, points, normals, tree: cKDTree, gripper: Gripper,
                     config: PlannerConfig):
    """(pad, u, v) of every (pad, point) pair where the point touches the pad at some rotation.

    u, v : the point's offset from the pad centre along e1, e2 (rotation-invariant). Gathers use
    `np.take` and masks `flatnonzero`: several times faster than fancy or boolean indexing of rows.
    """
    pad, j = ball_pairs(tree, pad_centers, _query_radius(gripper, config))
    x = np.take(x_axes, pad, axis=0)
    rel = np.take(points, j, axis=0) - np.take(pad_centers, pad, axis=0)
    near = np.abs(np.einsum("ij,ij->i", rel, x)) <= config.contact_tolerance
    facing = np.take(sign, pad) * np.einsum("ij,ij->i", np.take(normals, j, axis=0), x) >= config.facing_cos
    hit = np.flatnonzero(near & facing)
    pad, rel = np.take(pad, hit), np.take(rel, hit, axis=0)
    u = np.einsum("ij,ij->i", rel, np.take(e1, pad, axis=0))
    v = np.einsum("ij,ij->i", rel, np.take(e2, pad, axis=0))
    return pad, u, v


def _covered_cells(pad, u, v, angles, n_pads: int, gripper: Gripper, cell: float) -> np.ndarray:
    """(n_pads * r,) number of pad cells holding a touching point, per pad and rotation."""
    r = len(angles)
    n_y = int(np.ceil(gripper.finger_width / cell - 1e-9))
    n_z = int(np.ceil(gripper.finger_length / cell - 1e-9))
    u, v = u[:, None], v[:, None]
    z = u * np.cos(angles) + v * np.sin(angles)          # along the approach axis
    y = u * np.sin(angles) - v * np.cos(angles)          # along y = z x x
    iy = np.floor((y + gripper.finger_width / 2) / cell)
    iz = np.floor((z + gripper.finger_length / 2) / cell)
    inside = (iy >= 0) & (iy < n_y) & (iz >= 0) & (iz < n_z)
    code = ((pad[:, None] * r + np.arange(r)) * (n_y * n_z)).astype(np.float64) + iy * n_z + iz
    covered = np.zeros(n_pads * r * n_y * n_z, dtype=bool)
    covered[np.take(code, np.flatnonzero(inside)).astype(np.int64)] = True
    return covered.reshape(n_pads * r, n_y * n_z).sum(axis=1)


def offered_cells(poses: np.ndarray, radius: np.ndarray, half_depth: np.ndarray, grid: PointGrid,
                  gripper: Gripper, cell: float, limit: np.ndarray | None = None) -> np.ndarray:
    """(k,) pad cells of each (k, 4, 4) pose into which a point of `grid` projects that lies within
    `radius` (k,) of the pose's centre and within `half_depth` (k,) of its pad midplane along x: the
    silhouette `offer.offered_areas` defines (its numpy path is the reference), in one compiled pass.

    limit : (k,) cells; a pose's count stops as soon as it exceeds its limit (the caller only asks
    whether it does), so it is exact up to the limit and above it otherwise."""
    poses = np.ascontiguousarray(poses, dtype=float).reshape(-1, 4, 4)
    n_y = int(np.ceil(gripper.finger_width / cell - 1e-9))
    n_z = int(np.ceil(gripper.finger_length / cell - 1e-9))
    limit = np.full(len(poses), np.inf) if limit is None else np.ascontiguousarray(limit, dtype=float)
    return _offer_cells(poses, np.ascontiguousarray(radius, dtype=float), np.ascontiguousarray(half_depth, dtype=float),
                        grid.points, grid.origin, grid.size, grid.shape, grid.start,
                        gripper.finger_width / 2, gripper.finger_length / 2, cell, n_y, n_z, limit)


@njit(cache=True, nogil=True)
def _offer_cells(poses, radius, half_depth, points, origin, size, shape, start, half_w, half_l, cell,
                 n_y, n_z, limit):   # pragma: no cover (compiled)
    """Per pose, the points of the grid cells under the box of the pad cells (within the ball),
    tested as offer.py's numpy path does, operation for operation."""
    k = poses.shape[0]
    n_cells = n_y * n_z
    counts = np.zeros(k, np.int64)
    covered = np.zeros(n_cells + 1, np.bool_)
    lo = np.zeros(3, np.int64)
    hi = np.zeros(3, np.int64)
    # Half extents of the pad cells' box in y and z (the cell grid may overhang the pad).
    ext_y = max(half_w, n_y * cell - half_w)
    ext_z = max(half_l, n_z * cell - half_l)
    for p in range(k):
        covered[:] = False
        R = poses[p]
        rad = radius[p]
        for d in range(3):
            # The box's extent along world axis d (capped by the ball), a hair wider for rounding.
            reach = abs(R[d, 0]) * half_depth[p] + abs(R[d, 1]) * ext_y + abs(R[d, 2]) * ext_z
            reach = min(reach, rad) * (1 + 1e-9) + 1e-12
            lo[d] = max(int(np.floor((R[d, 3] - reach - origin[d]) / size)), 0)
            hi[d] = min(int(np.floor((R[d, 3] + reach - origin[d]) / size)), shape[d] - 1)
        if lo[0] > hi[0] or lo[1] > hi[1] or lo[2] > hi[2]:
            continue
        r2 = rad * rad
        # A grid cell is scanned only when it may meet the pose's box: its centre within the box's
        # half extent plus the cell's half extent along each of the box's axes (a tilted box's
        # axis-aligned bounds hold several times the points it does).
        h = size / 2 * (1 + 1e-6) + 1e-9
        ax = h * (abs(R[0, 0]) + abs(R[1, 0]) + abs(R[2, 0])) + half_depth[p]
        ay = h * (abs(R[0, 1]) + abs(R[1, 1]) + abs(R[2, 1])) + ext_y
        az = h * (abs(R[0, 2]) + abs(R[1, 2]) + abs(R[2, 2])) + ext_z
        count = 0
        for i in range(lo[0], hi[0] + 1):
            if count > limit[p]:
                break
            g0 = origin[0] + (i + 0.5) * size - R[0, 3]
            for j in range(lo[1], hi[1] + 1):
                if count > limit[p]:
                    break
                g1 = origin[1] + (j + 0.5) * size - R[1, 3]
                base = (i * shape[1] + j) * shape[2]
                for kz in range(lo[2], hi[2] + 1):
                    if start[base + kz] == start[base + kz + 1]:
                        continue
                    g2 = origin[2] + (kz + 0.5) * size - R[2, 3]
                    if (abs(g0 * R[0, 0] + g1 * R[1, 0] + g2 * R[2, 0]) > ax
                            or abs(g0 * R[0, 1] + g1 * R[1, 1] + g2 * R[2, 1]) > ay
                            or abs(g0 * R[0, 2] + g1 * R[1, 2] + g2 * R[2, 2]) > az):
                        continue
                    count += _offer_mark(points, start[base + kz], start[base + kz + 1], R, r2, half_depth[p],
                                         half_w, half_l, cell, n_y, n_z, covered)
                    if count > limit[p]:
                        break
        counts[p] = count
    return counts


@njit(cache=True, nogil=True, inline="always")
def _offer_mark(points, q0, q1, R, r2, half_depth, half_w, half_l, cell, n_y, n_z, covered):   # pragma: no cover
    """Mark the pad cells of points q0:q1 that lie in the ball and between the pads (offer.py's
    tests); the number of cells newly marked."""
    new = 0
    for q in range(q0, q1):
        r0 = points[q, 0] - R[0, 3]
        r1 = points[q, 1] - R[1, 3]
        r2_ = points[q, 2] - R[2, 3]
        if r0 * r0 + r1 * r1 + r2_ * r2_ > r2:
            continue
        if abs(r0 * R[0, 0] + r1 * R[1, 0] + r2_ * R[2, 0]) > half_depth:
            continue
        u = r0 * R[0, 2] + r1 * R[1, 2] + r2_ * R[2, 2]
        v = -(r0 * R[0, 1] + r1 * R[1, 1] + r2_ * R[2, 1])
        iy = np.floor((u * 0.0 - v * 1.0 + half_w) / cell)
        iz = np.floor((u * 1.0 + v * 0.0 + half_l) / cell)
        if iy >= 0 and iy < n_y and iz >= 0 and iz < n_z:
            slot = int(iy) * n_z + int(iz)
            new += not covered[slot]
            covered[slot] = True
    return new
