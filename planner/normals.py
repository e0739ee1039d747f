"""Normals for raw point clouds (issue 5): local PCA over k nearest neighbours, oriented outward.

A raw cloud (a depth camera's points, a scan) has positions only; the planner needs oriented
points. Each point's normal is the direction of least variance of its k nearest neighbours
(Hoppe et al. 1992), computed for all points at once (batched 3x3 covariances, `numpy.linalg.eigh`).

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

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from opgrasp.errors import OpgraspError
from opgrasp.planner.cloud import OrientedCloud
from opgrasp.planner.objects import MAX_EXTENT_M

_CHUNK = 65536  # points per batch of covariances: bounds memory at ~ _CHUNK * k * 3 floats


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


def neighbours(points: np.ndarray, k: int) -> np.ndarray:
    """(n, k) int, indices of each point's k nearest neighbours (itself first), by a cKDTree."""
    _, index = cKDTree(points).query(points, k=k)
    return np.asarray(index, dtype=np.intp).reshape(len(points), k)


def pca_normals(points: np.ndarray, index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unoriented normals and surface variation of each neighbourhood.

    points : (n, 3) float, m
    index : (n, k) int, neighbour indices
    Returns normals (n, 3) unit, sign arbitrary, and variation (n,) = l0 / (l0 + l1 + l2) in
    [0, 1/3] (0 on a plane, 1/3 for isotropic scatter), the eigenvalues of the local covariance.
    """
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


def orient_normals(points: np.ndarray, normals: np.ndarray, index: np.ndarray, *, viewpoint=None,
                   config: NormalConfig = NormalConfig()) -> np.ndarray:
    """Flip normals outward by the module's rule (prior from viewpoint or centroid, then consistency).

    points, normals : (n, 3) float; index : (n, k) int neighbours
    viewpoint : None, (3,) or (n, 3) float, m, object frame
    Returns (n, 3) unit normals.
    """
    if viewpoint is None:
        ray = points - points.mean(axis=0)             # outward from the centroid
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
                     config: NormalConfig = NormalConfig()) -> OrientedCloud:
    """Oriented points from a raw N x 3 cloud: PCA normals over k neighbours, oriented outward.

    points : (n, 3) float, m, object frame
    k : neighbours per point (overrides `config.k`; default 16)
    viewpoint : None, (3,) or (n, 3) float, m; the camera centre(s) the points were seen from
    """
    if k is not None:
        config = NormalConfig(k=k, ambiguous_cos=config.ambiguous_cos,
                              propagation_rounds=config.propagation_rounds)
    p = _check_points(points, config.k)
    index = neighbours(p, config.k)
    normals, _ = pca_normals(p, index)
    return OrientedCloud(p, orient_normals(p, normals, index, viewpoint=viewpoint, config=config))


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
