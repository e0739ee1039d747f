"""Oriented points (paper section 3, step 0): positions with unit surface normals, and how to get them."""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import trimesh
from numba import njit

from opgrasp.errors import OpgraspError
from opgrasp.planner.config import SamplingConfig


@dataclass(frozen=True)
class OrientedCloud:
    """points : (n, 3) float, m, object frame; normals : (n, 3) float, unit, outward, object frame."""

    points: np.ndarray
    normals: np.ndarray

    def __post_init__(self):
        p = np.asarray(self.points, dtype=float)
        n = np.asarray(self.normals, dtype=float)
        if p.ndim != 2 or p.shape[1] != 3 or n.shape != p.shape:
            raise OpgraspError(f"oriented points must be N x 6 (x y z nx ny nz); got points {p.shape}, normals {n.shape}")
        if len(p) == 0:
            raise OpgraspError("the point cloud is empty; give at least a few hundred oriented points")
        # One compiled pass (issue 12: the numpy checks were ~0.2 ms of every 8,400-point plan);
        # on a bad row the numpy path below counts the rows for the message.
        unit = _unit_normals(np.ascontiguousarray(p), np.ascontiguousarray(n))
        if unit is None:
            if not (np.isfinite(p).all() and np.isfinite(n).all()):
                bad = int((~np.isfinite(np.hstack([p, n])).all(axis=1)).sum())
                raise OpgraspError(f"the point cloud has {bad} rows with NaN or inf; remove them before planning")
            length = np.linalg.norm(n, axis=1)
            if (length < 1e-6).any():
                raise OpgraspError(f"{int((length < 1e-6).sum())} normals have zero length; "
                                   "every point needs a surface normal (estimate normals first)")
            unit = n / length[:, None]
        object.__setattr__(self, "points", p)
        object.__setattr__(self, "normals", unit)

    def __len__(self) -> int:
        return len(self.points)

    def transformed(self, transform: np.ndarray) -> "OrientedCloud":
        """The cloud moved by a 4x4 rigid transform."""
        t = np.asarray(transform, dtype=float)
        return OrientedCloud(self.points @ t[:3, :3].T + t[:3, 3], self.normals @ t[:3, :3].T)


@njit(cache=True, nogil=True)
def _unit_rows(points, normals, out):   # pragma: no cover (compiled)
    """out = normals / |normals| row by row, in numpy's order of operations (`np.linalg.norm` sums
    the squares left to right); False at the first non-finite value or normal under 1e-6 long."""
    for i in range(points.shape[0]):
        for a in range(3):
            if not (np.isfinite(points[i, a]) and np.isfinite(normals[i, a])):
                return False
        n0, n1, n2 = normals[i, 0], normals[i, 1], normals[i, 2]
        length = np.sqrt((n0 * n0 + n1 * n1) + n2 * n2)
        if length < 1e-6:
            return False
        out[i, 0], out[i, 1], out[i, 2] = n0 / length, n1 / length, n2 / length
    return True


def _unit_normals(points: np.ndarray, normals: np.ndarray) -> np.ndarray | None:
    """Unit normals of an (n, 3) cloud, or None when a value is not finite or a normal has zero
    length (the caller then says which)."""
    out = np.empty_like(normals)
    return out if _unit_rows(points, normals, out) else None


# Arrays of a million points are tens of MB: glibc serves blocks over its mmap threshold (at most
# 32 MB) with a fresh mmap each, which the kernel faults in and zeroes page by page, then unmaps on
# free. From 2 M points every (n, 3) temporary pays that again: planning 5 M points took 1.4x the
# per-point time of 1 M (issue 12). Heap blocks up to 1 GB, and up to 512 MB of freed heap kept,
# let them reuse memory instead: 5 M points then cost 5x 1 M. Results are unchanged.
_MMAP_THRESHOLD = 1 << 30
_TRIM_THRESHOLD = 1 << 29


LARGE_CLOUD = 500_000   # points; below it the temporaries stay under glibc's threshold anyway


def reuse_freed_memory(n_points: int) -> bool:
    """Tune glibc's malloc (see above) once a cloud of `LARGE_CLOUD` points or more arrives; it is
    process-wide, so small clouds leave it alone and `OPGRASP_NO_MALLOC_TUNING=1` turns it off.
    Returns whether the process is tuned (False where not glibc)."""
    import os
    if n_points < LARGE_CLOUD or os.environ.get("OPGRASP_NO_MALLOC_TUNING", "") not in ("", "0"):
        return False
    return _tune_malloc()


@lru_cache(maxsize=1)
def _tune_malloc() -> bool:
    import ctypes
    try:
        libc = ctypes.CDLL("libc.so.6")
        m_trim_threshold, m_mmap_threshold = -1, -3          # mallopt parameters, <malloc.h>
        return bool(libc.mallopt(m_mmap_threshold, _MMAP_THRESHOLD) and libc.mallopt(m_trim_threshold, _TRIM_THRESHOLD))
    except (OSError, AttributeError):
        return False


def as_generator(seed) -> np.random.Generator:
    """A numpy Generator from an int seed (or the Generator itself): randomness is an argument."""
    return seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)


def sample_cloud(mesh: trimesh.Trimesh, config: SamplingConfig = SamplingConfig(), *, seed=0) -> OrientedCloud:
    """Area-weighted surface samples with their face normals, plus the paper's Gaussian noise.

    Normal noise: a Gaussian tangent offset of `normal_noise_sigma` (rad) per tangent axis, then
    renormalised; position noise: isotropic Gaussian of `position_noise_sigma` (m) per axis.
    """
    rng = as_generator(seed)
    crosses, areas = _face_crosses(mesh)
    points, faces = sample_surface(mesh, config.points_count, rng, areas)
    normals = _sampled_face_normals(mesh, faces, crosses)
    if config.normal_noise_sigma > 0:
        offset = rng.normal(scale=config.normal_noise_sigma, size=normals.shape)
        normals = _tangent_noise(np.ascontiguousarray(normals, dtype=float), offset)
    if config.position_noise_sigma > 0:
        points = points + rng.normal(scale=config.position_noise_sigma, size=points.shape)
    return OrientedCloud(np.asarray(points, dtype=float), normals)


def _face_crosses(mesh: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray]:
    """(f, 3) cross products of two edges of every face and (f,) face areas, as
    `mesh.triangles_cross` and `mesh.area_faces` compute them (np.cross's and trimesh's arithmetic,
    operation for operation), in one compiled pass without trimesh's (f, 3, 3) triangle copy."""
    v = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    f = np.ascontiguousarray(mesh.faces, dtype=np.int64)
    crosses, areas = np.empty((len(f), 3)), np.empty(len(f))
    _cross_kernel(v, f, crosses, areas)
    return crosses, areas


@njit(cache=True, nogil=True)
def _cross_kernel(v, f, crosses, areas):   # pragma: no cover (compiled)
    for i in range(f.shape[0]):
        p0, p1, p2 = f[i, 0], f[i, 1], f[i, 2]
        a0, a1, a2 = v[p1, 0] - v[p0, 0], v[p1, 1] - v[p0, 1], v[p1, 2] - v[p0, 2]
        b0, b1, b2 = v[p2, 0] - v[p1, 0], v[p2, 1] - v[p1, 1], v[p2, 2] - v[p1, 2]
        c0 = a1 * b2 - a2 * b1
        c1 = a2 * b0 - a0 * b2
        c2 = a0 * b1 - a1 * b0
        crosses[i, 0], crosses[i, 1], crosses[i, 2] = c0, c1, c2
        areas[i] = np.sqrt(c0 * c0 + c1 * c1 + c2 * c2) / 2.0


def _sampled_face_normals(mesh: trimesh.Trimesh, faces: np.ndarray, crosses: np.ndarray) -> np.ndarray:
    """`mesh.face_normals[faces]`: trimesh's unit normals, computed for the sampled faces only
    (normals a mesh already holds, e.g. from its file, are used as they are)."""
    # The raw cache dict: `in mesh._cache` would hash the whole mesh first (0.1 s at 2M faces);
    # `mesh.face_normals` still verifies what it returns.
    if "face_normals" in getattr(mesh._cache, "cache", mesh._cache):
        return np.asarray(mesh.face_normals[faces], dtype=float)
    if len(crosses) <= len(faces):               # fewer faces than samples: every face once, no sort
        unique, back = None, faces
    else:
        unique, back = np.unique(faces, return_inverse=True)
    normals, valid = trimesh.triangles.normals(crosses=crosses if unique is None else crosses[unique])
    padded = np.zeros((len(crosses) if unique is None else len(unique), 3))
    padded[valid] = normals                      # a degenerate face has a zero normal, as in trimesh
    return padded[back.reshape(-1)]


_CACHED_FACES = 4096   # faces whose area table (32 kB) stays in L1/L2: sorting the queries first only costs


def sample_surface(mesh: trimesh.Trimesh, count: int, rng: np.random.Generator,
                   areas: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """`trimesh.sample.sample_surface(mesh, count, seed=rng)`, draw for draw and bit for bit, but
    the triangles' edge vectors are gathered for the sampled faces only (trimesh builds them for
    every face: most of its time on a 2M-face mesh). Returns points (count, 3) and face indices.
    areas : (f,) `mesh.area_faces` (from `_face_crosses`) when the caller has them."""
    weight_cum = np.cumsum(_face_crosses(mesh)[1] if areas is None else areas)
    pick = rng.random(count) * weight_cum[-1]
    if len(weight_cum) <= _CACHED_FACES:         # the table sits in cache: look up directly
        face_index = np.searchsorted(weight_cum, pick).astype(np.intp, copy=False)
    else:
        order = np.argsort(pick)                 # sorted queries walk the table once: no cache misses
        face_index = np.empty(count, dtype=np.intp)
        face_index[order] = np.searchsorted(weight_cum, pick[order])
    lengths = rng.random((count, 2))
    points = _surface_points(np.ascontiguousarray(mesh.vertices, dtype=np.float64),
                             np.ascontiguousarray(mesh.faces, dtype=np.int64), face_index, lengths)
    return points, face_index


@njit(cache=True, nogil=True)
def _surface_points(vertices, faces, face_index, lengths):   # pragma: no cover (compiled)
    """Per sample: two uniform lengths along the face's edges from its first corner; a pair summing
    past 1 is folded back into the triangle (Weisstein, "Triangle Point Picking", MathWorld).
    trimesh's arithmetic, operation for operation: (e1 l1 + e2 l2) + v0."""
    out = np.empty((face_index.shape[0], 3))
    for i in range(face_index.shape[0]):
        f = face_index[i]
        l1, l2 = lengths[i, 0], lengths[i, 1]
        if l1 + l2 > 1.0:
            l1, l2 = abs(l1 - 1.0), abs(l2 - 1.0)
        for d in range(3):
            o = vertices[faces[f, 0], d]
            out[i, d] = ((vertices[faces[f, 1], d] - o) * l1 + (vertices[faces[f, 2], d] - o) * l2) + o
    return out


@njit(cache=True, nogil=True)
def _tangent_noise(normals, offset):   # pragma: no cover (compiled)
    """Unit normals tilted by the tangent part of `offset`, in numpy's order of operations:
    n + (o - (o . n) n), divided by its norm."""
    out = np.empty_like(normals)
    for i in range(normals.shape[0]):
        n0, n1, n2 = normals[i, 0], normals[i, 1], normals[i, 2]
        dot = (offset[i, 0] * n0 + offset[i, 1] * n1) + offset[i, 2] * n2
        x0 = n0 + (offset[i, 0] - dot * n0)
        x1 = n1 + (offset[i, 1] - dot * n1)
        x2 = n2 + (offset[i, 2] - dot * n2)
        length = np.sqrt((x0 * x0 + x1 * x1) + x2 * x2)
        out[i, 0], out[i, 1], out[i, 2] = x0 / length, x1 / length, x2 / length
    return out


def load_points(path: str | Path) -> OrientedCloud:
    """Oriented points from `.npy` / `.npz` (N x 6) or a PLY with normals."""
    path = Path(path)
    if not path.is_file():
        raise OpgraspError(f"points file not found: {path}; check the path given to --points")
    suffix = path.suffix.lower()
    if suffix in (".npy", ".npz"):
        try:
            data = np.load(path)
        except Exception as exc:
            raise OpgraspError(f"cannot read {path}: {exc}; save an N x 6 float array with numpy.save")
        if suffix == ".npz":
            keys = list(data.keys())
            if "points" in keys and "normals" in keys:
                return OrientedCloud(data["points"], data["normals"])
            if len(keys) != 1:
                raise OpgraspError(f"{path} holds {keys}; give one N x 6 array or 'points' and 'normals'")
            data = data[keys[0]]
        data = np.asarray(data, dtype=float)
        if data.ndim != 2 or data.shape[1] != 6:
            raise OpgraspError(f"{path} holds an array of shape {data.shape}; expected N x 6 (x y z nx ny nz)")
        return OrientedCloud(data[:, :3], data[:, 3:])
    if suffix == ".ply":
        try:
            cloud = trimesh.load(path)
        except Exception as exc:
            raise OpgraspError(f"cannot read {path}: {exc}")
        points = np.asarray(getattr(cloud, "vertices", np.zeros((0, 3))), dtype=float)
        attrs = getattr(cloud, "metadata", {}).get("_ply_raw", {}).get("vertex", {}).get("data")
        if attrs is None or not {"nx", "ny", "nz"} <= set(attrs.dtype.names or ()):
            raise OpgraspError(f"{path} has no per-vertex normals (nx, ny, nz); "
                               "oriented points need normals (a raw cloud needs normal estimation first)")
        normals = np.column_stack([attrs["nx"], attrs["ny"], attrs["nz"]]).astype(float)
        return OrientedCloud(points, normals)
    raise OpgraspError(f"unsupported points file '{suffix}'; use .npy / .npz (N x 6) or .ply with normals")
