"""Normals for raw point clouds (issue 5): local PCA over k nearest neighbours, oriented outward.

A raw cloud (a depth camera's points, a scan) has positions only; the planner needs oriented
points. Each point's normal is the direction of least variance of its k nearest neighbours
(Hoppe et al. 1992). Neighbours of a large cloud come from an exact compiled grid search, of a
small one from a cKDTree queried in the tree's own point order (nearby queries share cache
lines); the 3x3 covariances and their smallest eigenvectors are one compiled loop (`_pca_kernel`:
the closed-form eigenvalues of a symmetric 3x3 matrix, Smith 1961, and the eigenvector as the
longest cross product of two rows of A - l I), ~10x faster than batched `numpy.linalg.eigh`.
Both use every core unless `workers` says otherwise. A progress bar shows past
`_PROGRESS_POINTS` points (about a second).

Orientation rule (PCA gives a line, not a direction):
1. *Prior.* With a `viewpoint` (the camera centre; one (3,) point or one per point for merged
   views), a normal is flipped to face the viewpoint: a surface seen from there faces it, so for
   a single depth view this is exact. Without one, a normal is flipped to point away from the
   cloud's centroid: exact for convex objects (any interior point sees every face from behind).
2. *Consistency.* A point whose normal is nearly perpendicular to the prior's ray
   (|cos| < `ambiguous_cos`) is decided by its neighbours instead: for `propagation_rounds`
   rounds it takes the sign of sum_j (n_i . n_j) s_j over its neighbours, confident points never
   change. This fixes the grazing points of thin or flat objects (a plate's face seen edge-on
   from the centroid), where noise alone decides the prior's sign.

Limits: without a viewpoint, a non-convex surface that faces the centroid (a mug's inner wall,
the inside of a bowl, the concave side of a banana) gets a confident, wrong, inward normal that
consistency does not overturn; give viewpoints for such clouds. Normals at sharp edges are the
average of both faces (up to 45 deg off), over a band about one neighbourhood radius wide; a wall
thinner than that radius (a 4 mm plate at k = 16 and 10 points/cm^2) mixes both of its faces and
its normals are unreliable in direction and sign. In a merged multi-view cloud, an edge between
faces seen from different cameras can get an averaged normal facing away from its point's camera.
Position noise tilts normals by roughly atan(noise / neighbourhood radius): raise k for noisy clouds.
"""
from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numba import njit, prange
from scipy.spatial import cKDTree

from opgrasp.errors import OpgraspError
from opgrasp.planner.cloud import OrientedCloud, reuse_freed_memory
from opgrasp.planner.contact import bounds
from opgrasp.planner.voxels import row_sum
from opgrasp.planner.objects import MAX_EXTENT_M

_CHUNK = 65536  # points per batch of the reference PCA: bounds memory at ~ _CHUNK * k * 3 floats
_PROGRESS_POINTS = 500_000   # clouds this large take about a second or more: show a progress bar
_QUERY_BLOCKS = 20           # progress steps of the neighbour query


@dataclass(frozen=True)
class NormalConfig:
    """Tunables of normal estimation; no units unless stated."""

    k: int = 16                    # neighbours per point, the point itself included
    ambiguous_cos: float = 0.2     # |cos(normal, prior ray)| below this: decided by neighbours
    propagation_rounds: int = 8    # rounds of neighbour voting for ambiguous points

    def __post_init__(self):
        if int(self.k) != self.k or self.k < 3:
            raise OpgraspError(f"normal estimation needs k >= 3 neighbours, got k={self.k}; pass --normal-k 16")
        if not 0 <= self.ambiguous_cos < 1:
            raise OpgraspError(f"ambiguous_cos must be in [0, 1), got {self.ambiguous_cos}")
        if self.propagation_rounds < 0:
            raise OpgraspError(f"propagation_rounds must be >= 0, got {self.propagation_rounds}")


def _check_points(points, k: int) -> np.ndarray:
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise OpgraspError(f"a raw cloud must be N x 3 (x y z); got an array of shape {p.shape}")
    if not np.isfinite(p).all():
        bad = int((~np.isfinite(p).all(axis=1)).sum())
        raise OpgraspError(f"the cloud has {bad} points with NaN or inf; remove them before estimating normals")
    if len(p) < k:
        raise OpgraspError(f"the cloud has {len(p)} points, fewer than k={k} neighbours; "
                           "give a denser cloud or a smaller k")
    return p


def neighbours(points: np.ndarray, k: int, workers: int = -1, progress: bool | None = None) -> np.ndarray:
    """(n, k) int, indices of each point's k nearest neighbours (nearest first: itself, unless
    another point coincides with it).

    Large clouds (`_GRID_POINTS` and more) use `grid_neighbours`, a compiled exact search over a
    uniform grid, ~5x faster than the cKDTree; smaller ones a cKDTree queried in tree order.
    workers : threads (-1: every core). progress : a tqdm bar (None: for large clouds).
    """
    progress = len(points) >= _PROGRESS_POINTS if progress is None else progress
    if len(points) >= _GRID_POINTS:
        return grid_neighbours(points, k, workers=workers, progress=progress)
    tree = cKDTree(points)
    order = tree.indices                          # the points in tree-leaf order: cache friendly
    index = np.empty((len(points), k), dtype=np.intp)
    blocks = np.array_split(np.arange(len(points)), _QUERY_BLOCKS if progress else 1)
    bar = _bar(len(points), "neighbours") if progress else None
    for block in blocks:
        rows = order[block]
        _, found = tree.query(points[rows], k=k, workers=workers)
        index[rows] = np.asarray(found, dtype=np.intp).reshape(len(rows), k)
        if bar is not None:
            bar.update(len(rows))
    if bar is not None:
        bar.close()
    return index


_GRID_POINTS = 50_000      # from here the grid search beats the cKDTree
_GRID_SAMPLE = 20_000      # points whose k-th neighbour distance sizes the grid's cells


def grid_neighbours(points: np.ndarray, k: int, workers: int = -1, progress: bool = False) -> np.ndarray:
    """Exact k nearest neighbours by a uniform grid: rings of cells around each point's cell are
    searched until the k-th distance found is within the searched cube (whose outside lies at
    least ring x cell away). The cell is the k-th neighbour distance a subsample predicts for the
    full cloud (surface scaling), so one ring usually suffices; any cell size stays exact."""
    points = np.ascontiguousarray(points, dtype=np.float64)
    n = len(points)
    rng = np.random.default_rng(0)                # sizing only: the result does not depend on it
    sub = points[rng.choice(n, min(n, _GRID_SAMPLE), replace=False)]
    reach = float(np.median(cKDTree(sub).query(sub, k=min(k, len(sub)))[0][:, -1]))
    origin, high = bounds(points)
    extent = high - origin
    # 1.5 x the predicted k-th distance: one ring of cells then holds the k nearest for most points
    size = max(1.5 * reach * np.sqrt(len(sub) / n), float(np.cbrt(np.prod(extent + 1e-9) / (4.0 * n))), 1e-9)
    shape = np.floor(extent / size).astype(np.int64) + 1
    keys = np.minimum(np.floor((points - origin) / size).astype(np.int64), shape - 1)
    code = (keys[:, 0] * shape[1] + keys[:, 1]) * shape[2] + keys[:, 2]
    order = np.argsort(code, kind="stable")
    start = np.concatenate([[0], np.cumsum(np.bincount(code, minlength=int(np.prod(shape))))]).astype(np.int64)
    index = np.empty((n, k), dtype=np.int64)
    with _threads(workers):
        blocks = np.array_split(order, _QUERY_BLOCKS if progress else 1)   # queries in cell order
        bar = _bar(n, "neighbours") if progress else None
        in_cells = points[order]
        for block in blocks:
            _grid_knn(points, in_cells, order, start, shape, origin, size, np.ascontiguousarray(block), index)
            if bar is not None:
                bar.update(len(block))
        if bar is not None:
            bar.close()
    return index.astype(np.intp, copy=False)


@njit(cache=True, parallel=True, nogil=True)
def _grid_knn(points, cell_points, cell_index, start, shape, origin, size, queries, out):   # pragma: no cover
    k = out.shape[1]
    chunk = 256                                  # queries per task: scratch arrays once per task
    for t in prange((queries.shape[0] + chunk - 1) // chunk):
        best_d = np.empty(k)
        best_j = np.empty(k, np.int64)
        c = np.empty(3, np.int64)
        for qi in range(t * chunk, min((t + 1) * chunk, queries.shape[0])):
            _knn_one(points, cell_points, cell_index, start, shape, origin, size, queries[qi], out, best_d, best_j, c)


@njit(cache=True, nogil=True, inline="always")
def _knn_one(points, cell_points, cell_index, start, shape, origin, size, i, out, best_d, best_j, c):   # pragma: no cover
    """The k nearest of point i into out[i] (best_d, best_j, c: scratch)."""
    k = out.shape[1]
    best_d[:] = np.inf
    best_j[:] = -1
    for d in range(3):
        c[d] = min(max(int(np.floor((points[i, d] - origin[d]) / size)), 0), shape[d] - 1)
    found = 0
    ring = 0
    while True:
        lo0, hi0 = max(c[0] - ring, 0), min(c[0] + ring, shape[0] - 1)
        lo1, hi1 = max(c[1] - ring, 0), min(c[1] + ring, shape[1] - 1)
        lo2, hi2 = max(c[2] - ring, 0), min(c[2] + ring, shape[2] - 1)
        for a in range(lo0, hi0 + 1):
            for b in range(lo1, hi1 + 1):
                shell = abs(a - c[0]) == ring or abs(b - c[1]) == ring
                base = (a * shape[1] + b) * shape[2]
                for z in range(lo2, hi2 + 1):
                    if not shell and abs(z - c[2]) != ring:
                        continue                 # inside: searched in an earlier ring
                    for q in range(start[base + z], start[base + z + 1]):
                        d0 = cell_points[q, 0] - points[i, 0]
                        d1 = cell_points[q, 1] - points[i, 1]
                        d2 = cell_points[q, 2] - points[i, 2]
                        dist = d0 * d0 + d1 * d1 + d2 * d2
                        if found == k and dist >= best_d[k - 1]:
                            continue
                        j = min(found, k - 1)        # insertion into the sorted k best
                        while j > 0 and best_d[j - 1] > dist:
                            best_d[j] = best_d[j - 1]
                            best_j[j] = best_j[j - 1]
                            j -= 1
                        best_d[j] = dist
                        best_j[j] = cell_index[q]
                        if found < k:
                            found += 1
        # Distance from the point to the searched cube's outside (a face at the grid's edge
        # has nothing beyond it): every unsearched point lies at least this far.
        gap = np.inf
        for d, lo, hi in ((0, lo0, hi0), (1, lo1, hi1), (2, lo2, hi2)):
            if lo > 0:
                gap = min(gap, points[i, d] - (origin[d] + lo * size))
            if hi < shape[d] - 1:
                gap = min(gap, origin[d] + (hi + 1) * size - points[i, d])
        if gap == np.inf or (found == k and best_d[k - 1] <= gap * gap):
            break
        ring += 1
    for j in range(k):
        out[i, j] = best_j[j]


def _bar(total: int, what: str):
    from tqdm import tqdm
    return tqdm(total=total, desc=f"normals: {what}", unit="pt", unit_scale=True, leave=False)


def pca_normals(points: np.ndarray, index: np.ndarray, workers: int = -1) -> tuple[np.ndarray, np.ndarray]:
    """Unoriented normals and surface variation of each neighbourhood.

    points : (n, 3) float, m
    index : (n, k) int, neighbour indices
    Returns normals (n, 3) unit, sign arbitrary, and variation (n,) = l0 / (l0 + l1 + l2) in
    [0, 1/3] (0 on a plane, 1/3 for isotropic scatter), the eigenvalues of the local covariance.
    """
    points = np.ascontiguousarray(points, dtype=np.float64)
    index = np.ascontiguousarray(index, dtype=np.int64)
    normals = np.empty((len(points), 3))
    variation = np.empty(len(points))
    with _threads(workers):
        _pca_kernel(points, index, normals, variation)
    return normals, variation


@contextmanager
def _threads(workers: int | None):
    """numba's thread count for a block: `workers` (< 1 or None: every core), restored after."""
    import numba
    before = numba.get_num_threads()
    numba.set_num_threads(before if workers is None or workers < 1 else min(workers, numba.config.NUMBA_NUM_THREADS))
    try:
        yield
    finally:
        numba.set_num_threads(before)


def pca_normals_eigh(points: np.ndarray, index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`pca_normals` by batched `numpy.linalg.eigh`: the reference the kernel is tested against."""
    normals = np.empty((len(points), 3))
    variation = np.empty(len(points))
    for start in range(0, len(points), _CHUNK):  # batches, not points: bounds memory
        nb = points[index[start:start + _CHUNK]]                    # (m, k, 3)
        centred = nb - nb.mean(axis=1, keepdims=True)
        cov = np.einsum("mki,mkj->mij", centred, centred) / index.shape[1]
        values, vectors = np.linalg.eigh(cov)                      # ascending eigenvalues
        normals[start:start + _CHUNK] = vectors[:, :, 0]
        total = values.sum(axis=1)
        variation[start:start + _CHUNK] = np.where(total > 0, values[:, 0] / np.where(total > 0, total, 1), 0.0)
    return normals, variation


@njit(cache=True, nogil=True, parallel=True)
def _pca_kernel(points, index, normals, variation):   # pragma: no cover (compiled)
    n, k = index.shape
    for i in prange(n):
        m0 = m1 = m2 = 0.0
        for j in range(k):
            q = index[i, j]
            m0 += points[q, 0]
            m1 += points[q, 1]
            m2 += points[q, 2]
        m0, m1, m2 = m0 / k, m1 / k, m2 / k
        a00 = a01 = a02 = a11 = a12 = a22 = 0.0
        for j in range(k):
            q = index[i, j]
            d0, d1, d2 = points[q, 0] - m0, points[q, 1] - m1, points[q, 2] - m2
            a00 += d0 * d0
            a01 += d0 * d1
            a02 += d0 * d2
            a11 += d1 * d1
            a12 += d1 * d2
            a22 += d2 * d2
        a00, a01, a02, a11, a12, a22 = a00 / k, a01 / k, a02 / k, a11 / k, a12 / k, a22 / k
        low, total = _smallest_eigenvalue(a00, a01, a02, a11, a12, a22)
        variation[i] = low / total if total > 0 else 0.0
        _eigenvector(a00 - low, a01, a02, a11 - low, a12, a22 - low, normals[i])


@njit(cache=True, inline="always")
def _smallest_eigenvalue(a00, a01, a02, a11, a12, a22):   # pragma: no cover (compiled)
    """Smallest eigenvalue (clipped at 0) and trace of a symmetric positive semi-definite 3x3.

    Smith's closed form: with q = tr / 3 and B = (A - q I) / p, the eigenvalues are
    q + 2 p cos(acos(det(B) / 2) / 3 + 2 pi j / 3).
    """
    total = a00 + a11 + a22
    q = total / 3.0
    off = a01 * a01 + a02 * a02 + a12 * a12
    b00, b11, b22 = a00 - q, a11 - q, a22 - q
    p = np.sqrt((b00 * b00 + b11 * b11 + b22 * b22 + 2.0 * off) / 6.0)
    if p <= 1e-300:
        return max(q, 0.0), total               # a multiple of the identity
    det = (b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02)
           + a02 * (a01 * a12 - b11 * a02)) / (p * p * p)
    r = min(max(det / 2.0, -1.0), 1.0)
    low = q + 2.0 * p * np.cos(np.arccos(r) / 3.0 + 2.0 * np.pi / 3.0)
    return max(low, 0.0), total


@njit(cache=True, inline="always")
def _eigenvector(m00, m01, m02, m11, m12, m22, out):   # pragma: no cover (compiled)
    """Unit null vector of the symmetric M = A - l I: the longest cross product of two of its rows."""
    # The three cross products of pairs of rows (scalars: no allocation per point).
    a0, a1, a2 = m01 * m12 - m02 * m11, m02 * m01 - m00 * m12, m00 * m11 - m01 * m01   # r0 x r1
    b0, b1, b2 = m01 * m22 - m02 * m12, m02 * m02 - m00 * m22, m00 * m12 - m01 * m02   # r0 x r2
    c0, c1, c2 = m11 * m22 - m12 * m12, m12 * m02 - m01 * m22, m01 * m12 - m11 * m02   # r1 x r2
    la, lb, lc = a0 * a0 + a1 * a1 + a2 * a2, b0 * b0 + b1 * b1 + b2 * b2, c0 * c0 + c1 * c1 + c2 * c2
    if lb > la and lb >= lc:
        a0, a1, a2, la = b0, b1, b2, lb
    elif lc > la:
        a0, a1, a2, la = c0, c1, c2, lc
    if la > 1e-300:
        length = np.sqrt(la)
        out[0], out[1], out[2] = a0 / length, a1 / length, a2 / length
        return
    # Rank <= 1 (all points on a line, or one point): any unit vector perpendicular to a nonzero row.
    r = np.empty(3)
    r[0], r[1], r[2] = m00, m01, m02
    if m11 * m11 + m01 * m01 + m12 * m12 > r[0] * r[0] + r[1] * r[1] + r[2] * r[2]:
        r[0], r[1], r[2] = m01, m11, m12
    if m22 * m22 + m02 * m02 + m12 * m12 > r[0] * r[0] + r[1] * r[1] + r[2] * r[2]:
        r[0], r[1], r[2] = m02, m12, m22
    if r[0] * r[0] + r[1] * r[1] + r[2] * r[2] <= 1e-300:
        out[0], out[1], out[2] = 0.0, 0.0, 1.0
        return
    j = 0 if abs(r[0]) <= abs(r[1]) and abs(r[0]) <= abs(r[2]) else (1 if abs(r[1]) <= abs(r[2]) else 2)
    e = np.zeros(3)
    e[j] = 1.0
    v0, v1, v2 = r[1] * e[2] - r[2] * e[1], r[2] * e[0] - r[0] * e[2], r[0] * e[1] - r[1] * e[0]
    length = np.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    out[0], out[1], out[2] = v0 / length, v1 / length, v2 / length


def orient_normals(points: np.ndarray, normals: np.ndarray, index: np.ndarray, *, viewpoint=None,
                   config: NormalConfig = NormalConfig(), centroid=None) -> np.ndarray:
    """Flip normals outward by the module's rule (prior from viewpoint or centroid, then consistency).

    points, normals : (n, 3) float; index : (n, k) int neighbours
    viewpoint : None, (3,) or (n, 3) float, m, object frame
    centroid : (3,) the points' mean when the caller has it (of the points in input order)
    Returns (n, 3) unit normals.
    """
    if viewpoint is None:
        ray = points - (points.mean(axis=0) if centroid is None else centroid)   # outward from the centroid
    else:
        v = np.asarray(viewpoint, dtype=float)
        if v.shape not in ((3,), points.shape) or not np.isfinite(v).all():
            raise OpgraspError(f"viewpoint must be 3 finite numbers (X Y Z, m) or one per point; got shape {v.shape}")
        ray = v - points                                # towards the camera
    length = np.linalg.norm(ray, axis=1)
    cos = np.einsum("ij,ij->i", normals, ray) / np.where(length > 0, length, 1.0)
    sign = np.where(cos < 0, -1.0, 1.0)
    ambiguous = np.abs(cos) < config.ambiguous_cos
    if ambiguous.any() and config.propagation_rounds > 0:
        rows = np.flatnonzero(ambiguous)
        nb = index[rows, 1:]                                       # neighbours, self excluded
        agree = np.einsum("mj,mkj->mk", normals[rows], normals[nb])  # n_i . n_j, unoriented
        for _ in range(config.propagation_rounds):
            vote = np.sum(agree * sign[nb], axis=1)
            new = np.where(vote < 0, -1.0, np.where(vote > 0, 1.0, sign[rows]))
            if np.array_equal(new, sign[rows]):
                break
            sign[rows] = new
    return normals * sign[:, None]


def estimate_normals(points, *, k: int | None = None, viewpoint=None,
                     config: NormalConfig = NormalConfig(), workers: int = -1,
                     progress: bool | None = None) -> OrientedCloud:
    """Oriented points from a raw N x 3 cloud: PCA normals over k neighbours, oriented outward.

    points : (n, 3) float, m, object frame
    k : neighbours per point (overrides `config.k`; default 16)
    viewpoint : None, (3,) or (n, 3) float, m; the camera centre(s) the points were seen from
    workers : threads of the neighbour query (-1: every core); progress : None shows a bar on
        large clouds
    """
    if k is not None:
        config = NormalConfig(k=k, ambiguous_cos=config.ambiguous_cos,
                              propagation_rounds=config.propagation_rounds)
    p = _check_points(points, config.k)
    reuse_freed_memory(len(p))   # large clouds: big temporaries reuse the heap (cloud.py)
    centroid = row_sum(p) / len(p)                  # p.mean(axis=0), value for value
    # Large clouds are processed in cell order: a point's neighbours then lie near it in memory
    # (the gathers of the neighbour search, PCA and orientation hit the cache); the normals go
    # back to the input order. The same neighbours, so the same normals.
    perm = _cell_order(p) if len(p) >= _GRID_POINTS else None
    q = p if perm is None else p[perm]
    view = viewpoint
    if perm is not None and viewpoint is not None and np.shape(viewpoint) == p.shape:
        view = np.asarray(viewpoint, dtype=float)[perm]
    index = neighbours(q, config.k, workers=workers, progress=progress)
    normals, _ = pca_normals(q, index, workers=workers)
    oriented = orient_normals(q, normals, index, viewpoint=view, config=config, centroid=centroid)
    if perm is not None:
        oriented[perm] = oriented.copy()
    return OrientedCloud(p, oriented)


def _cell_order(points: np.ndarray) -> np.ndarray:
    """Indices of the points sorted by cells of ~64 points' volume (x, then y, then z)."""
    origin, high = bounds(points)
    extent = high - origin + 1e-9
    size = float(np.cbrt(np.prod(extent) / len(points))) * 4
    shape = np.floor(extent / size).astype(np.int64) + 1
    keys = np.minimum(np.floor((points - origin) / size).astype(np.int64), shape - 1)
    return np.argsort((keys[:, 0] * shape[1] + keys[:, 1]) * shape[2] + keys[:, 2])


# -- reading raw clouds -----------------------------------------------------------------------

_PCD_KEYS = {"VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT", "POINTS", "DATA"}


def _read_text(path: Path) -> np.ndarray:
    """x y z from a PCD ASCII file or a plain text table (.xyz / .txt / .csv / .pts)."""
    try:
        lines = path.read_text().splitlines()
    except UnicodeDecodeError:
        raise OpgraspError(f"{path} is not text; save the cloud as ASCII (DATA ascii), PLY or .npy")
    columns = (0, 1, 2)
    body_start = 0
    for i, line in enumerate(lines):
        words = line.replace(",", " ").split()
        if not words or words[0].startswith("#"):
            body_start = i + 1
            continue
        key = words[0].upper()
        if key in _PCD_KEYS:
            if key == "FIELDS":
                names = [w.lower() for w in words[1:]]
                if not {"x", "y", "z"} <= set(names):
                    raise OpgraspError(f"{path}: FIELDS has no x y z ({' '.join(names)}); the cloud needs positions")
                columns = tuple(names.index(c) for c in "xyz")
            if key == "DATA" and (len(words) < 2 or words[1].lower() != "ascii"):
                raise OpgraspError(f"{path}: only 'DATA ascii' PCD files are read; convert it (pcl_convert_pcd_ascii_binary) or use PLY / .npy")
            body_start = i + 1
            continue
        try:
            [float(w) for w in words]
        except ValueError:
            if i == body_start:            # a header line such as "x y z"
                body_start = i + 1
                continue
            raise OpgraspError(f"{path}, line {i + 1}: cannot read '{line.strip()[:40]}' as numbers")
        break
    body = [line.replace(",", " ") for line in lines[body_start:]]
    try:
        table = np.loadtxt(body, comments="#", usecols=columns, ndmin=2, dtype=float)
    except ValueError as exc:
        raise OpgraspError(f"{path}: {exc}; expected one 'x y z' per line")
    if len(table) == 0:
        raise OpgraspError(f"{path} holds no points; expected one 'x y z' per line")
    return table


def load_raw_cloud(path, *, scale: float | None = None, drop_nonfinite: bool = False) -> np.ndarray:
    """(n, 3) float positions, m, from PLY (vertices), PCD ASCII, .xyz / .txt / .csv or .npy (N x 3).

    scale : multiplies the positions (0.001 for millimetres); without it a cloud larger than
        2 m across is refused as probably millimetres.
    drop_nonfinite : drop NaN / inf rows (organised depth clouds mark invalid pixels so)
        instead of refusing the file.
    """
    path = Path(path)
    if not path.is_file():
        raise OpgraspError(f"cloud file not found: {path}; check the path given to --cloud")
    suffix = path.suffix.lower()
    if suffix == ".npy":
        try:
            data = np.load(path, allow_pickle=False)
        except Exception as exc:
            raise OpgraspError(f"cannot read {path}: {exc}; save an N x 3 float array with numpy.save")
        data = np.asarray(data, dtype=float)
        if data.ndim != 2 or data.shape[1] != 3:
            hint = " (an N x 6 array already has normals: pass it with --points)" if data.ndim == 2 and data.shape[1] == 6 else ""
            raise OpgraspError(f"{path} holds an array of shape {data.shape}; expected N x 3 (x y z){hint}")
    elif suffix == ".ply":
        import trimesh
        try:
            loaded = trimesh.load(path, process=False)
        except Exception as exc:
            raise OpgraspError(f"cannot read {path}: {exc}; export the cloud as PLY with x y z vertices")
        data = np.asarray(getattr(loaded, "vertices", np.zeros((0, 3))), dtype=float).reshape(-1, 3)
    elif suffix in (".pcd", ".xyz", ".txt", ".csv", ".pts", ".asc"):
        data = _read_text(path)
    else:
        raise OpgraspError(f"unsupported cloud file '{suffix}'; use .ply, .pcd (ASCII), .xyz / .txt or .npy (N x 3)")
    finite = np.isfinite(data).all(axis=1)
    if not finite.all():
        if not drop_nonfinite:
            raise OpgraspError(f"{path} has {int((~finite).sum())} points with NaN or inf; "
                               "remove them (or drop them with drop_nonfinite=True)")
        data = data[finite]
    if len(data) == 0:
        raise OpgraspError(f"{path} holds no points; a raw cloud needs at least a few hundred")
    if scale is not None:
        if not scale > 0:
            raise OpgraspError(f"cloud scale must be > 0, got {scale}")
        data = data * float(scale)
    else:
        extent = float(np.max(data.max(axis=0) - data.min(axis=0)))
        if extent > MAX_EXTENT_M:
            raise OpgraspError(f"{path} is {extent:g} across, which looks like millimetres; "
                               "pass scale 0.001 (or scale 1 if it really is metres)")
    return data
