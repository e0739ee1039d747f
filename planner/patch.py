"""The patch a rigid pad really presses on a curved surface (issue 9): its torque radius.

The contact band (planner/contact.py) reads every point within `contact_tolerance` of the pad
plane, so on a rounded face (radius of curvature R) it reads a disc of radius ~sqrt(2 R tol)
although a rigid pad touches about one point. The surface's shape under the pad is read from
the touching points' normals, which are far less noisy for it than their positions (5 deg per
point against 2.5 mm): a least-squares fit of the normals' in-pad components against the points'
in-pad coordinates, n_t = S q + b, gives the 2 x 2 shape operator S, whose eigenvalues are the
principal curvatures k_i (a sphere of radius R: 1 / R twice; a cylinder: 1 / R and 0).
Along each principal direction the surface stays within the conforming depth delta of the pad
over a half-extent a_i = sqrt(2 delta / k_i), clipped to the touched patch's own half-extent
(2 sigma of its points along that direction: a uniformly covered disc of radius r has sigma r / 2);
a concave direction (k_i < 0) keeps the patch's extent, since a flat pad bridging a hollow bears
on its rim. The torque radius is that of a uniformly pressed ellipse with semi-axes a_1, a_2,
scaled so a disc of radius a reads a (the disc model of planner/rank.py), at most the area
model's sqrt(area / pi) and at least `patch_min_radius` (point contact still resists torsion).
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from opgrasp.planner.config import PlannerConfig
from opgrasp.planner.contact import _query_radius, ball_pairs
from opgrasp.planner.gripper import Gripper

MIN_POINTS = 6        # fewer touching points than this: no fit (3 unknowns per normal component)
_DISC = 256           # quadrature points of the unit disc (a sunflower: uniform, deterministic)


def _unit_disc(n: int = _DISC) -> np.ndarray:
    """(n, 2) points spread uniformly over the unit disc (Vogel's sunflower)."""
    i = np.arange(n) + 0.5
    rho, phi = np.sqrt(i / n), i * np.pi * (3 - np.sqrt(5))
    return np.stack([rho * np.cos(phi), rho * np.sin(phi)], axis=1)


def ellipse_torque_radius(a1, a2) -> np.ndarray:
    """Radius R of the disc whose (2/3) R equals the mean distance from the centre over a uniform
    ellipse of semi-axes a1, a2: the disc model's R for a disc (a1 = a2), 0.64 a for a line."""
    disc = _unit_disc()
    mean = np.sqrt((np.asarray(a1)[..., None] * disc[:, 0]) ** 2 + (np.asarray(a2)[..., None] * disc[:, 1]) ** 2).mean(-1)
    return mean / np.hypot(disc[:, 0], disc[:, 1]).mean()


def pad_shapes(poses, widths, points, normals, gripper: Gripper, config: PlannerConfig = PlannerConfig(),
               tree: cKDTree | None = None) -> dict:
    """Per pad of each (k, 4, 4) pose (pads at its centre -/+ widths / 2 along x, as contact.py):
    curvature (k, 2, 2) principal curvatures (1/m, ascending), extent (k, 2, 2) the touched
    points' half-extent (m, 2 sigma) along each principal direction, error (k, 2, 2) the
    curvatures' standard errors (from the fit's residuals), count (k, 2) touching points.
    Pads with fewer than MIN_POINTS points get NaN curvature."""
    poses = np.asarray(poses, dtype=float).reshape(-1, 4, 4)
    k = len(poses)
    pad, q, t = _touching(poses, np.asarray(widths, dtype=float), points, normals, gripper, config, tree)
    curv, ext, err, count = _fit(pad, q, t, 2 * k)
    back = lambda a: a.reshape(2, k, *a.shape[1:]).swapaxes(0, 1)
    return {"curvature": back(curv), "extent": back(ext), "error": back(err), "count": back(count)}


def _touching(poses, widths, points, normals, gripper: Gripper, config: PlannerConfig, tree):
    """Every (pad, point) pair where the point touches the pad (contact.py's definition at the
    pose's own rotation): pad index p = side * k + pose, the point's in-pad coordinates q (y, z)
    and its normal's in-pad components t, (m, 2) each."""
    k = len(poses)
    sign = np.repeat([-1.0, 1.0], k)
    x, y, z = (np.tile(poses[:, :3, i], (2, 1)) for i in range(3))
    centers = np.tile(poses[:, :3, 3], (2, 1)) + (sign * np.tile(widths / 2, 2))[:, None] * x
    tree = cKDTree(points) if tree is None else tree
    pad, j = ball_pairs(tree, centers, _query_radius(gripper, config))
    rel, nrm = points[j] - centers[pad], normals[j]
    dot = lambda a, b: np.einsum("ij,ij->i", a, b)
    u, v = dot(rel, y[pad]), dot(rel, z[pad])
    touch = ((np.abs(dot(rel, x[pad])) <= config.contact_tolerance) & (sign[pad] * dot(nrm, x[pad]) >= config.facing_cos)
             & (np.abs(u) <= gripper.finger_width / 2) & (np.abs(v) <= gripper.finger_length / 2))
    pad, nrm = pad[touch], nrm[touch]
    q = np.stack([u[touch], v[touch]], axis=1)
    t = np.stack([dot(nrm, y[pad]), dot(nrm, z[pad])], axis=1)
    return pad, q, t


def _fit(pad, q, t, n_pads: int):
    """Per pad the least-squares fit t = S q + b (S symmetrised): principal curvatures, extents,
    standard errors (n_pads, 2) and counts (n_pads,)."""
    count = np.bincount(pad, minlength=n_pads).astype(float)
    safe = np.maximum(count, 1)[:, None]
    q = q - (_sums(pad, q, n_pads) / safe)[pad]                # centred per pad
    t = t - (_sums(pad, t, n_pads) / safe)[pad]
    cov = _sums(pad, (q[:, :, None] * q[:, None, :]).reshape(-1, 4), n_pads).reshape(-1, 2, 2)
    cross = _sums(pad, (q[:, :, None] * t[:, None, :]).reshape(-1, 4), n_pads).reshape(-1, 2, 2)
    ok = (count >= MIN_POINTS) & (np.linalg.det(cov) > 1e-18)
    # t = S q  ->  cross = cov S^T, so S^T = cov^-1 cross; the shape operator is symmetric.
    st = np.zeros((n_pads, 2, 2))
    st[ok] = np.linalg.solve(cov[ok], cross[ok])
    resid = t - np.einsum("ia,iab->ib", q, st[pad])
    # Residual variance per normal component (3 parameters per component fitted).
    noise = np.bincount(pad, weights=(resid ** 2).sum(axis=1), minlength=n_pads) / (2 * np.maximum(count - 3, 1))
    curv, ext, err = (np.full((n_pads, 2), np.nan) for _ in range(3))
    if ok.any():
        kappa, vec = np.linalg.eigh((st[ok] + st[ok].transpose(0, 2, 1)) / 2)
        curv[ok] = kappa
        spread = np.einsum("pai,pab,pbi->pi", vec, cov[ok], vec)       # sum of squares along each direction
        ext[ok] = 2 * np.sqrt(np.maximum(spread, 0) / count[ok][:, None])
        err[ok] = np.sqrt(noise[ok][:, None] / np.maximum(spread, 1e-18))   # a slope's standard error
    return curv, ext, err, count


def _sums(index, values, n) -> np.ndarray:
    """(n, c) per-index column sums of (m, c) values."""
    return np.stack([np.bincount(index, weights=values[:, c], minlength=n) for c in range(values.shape[1])], axis=1)


def torque_radius(curvature, extent, areas, config: PlannerConfig = PlannerConfig()) -> np.ndarray:
    """(k,) the torque radius of the smaller pad: per pad the ellipse over which the surface stays
    within `patch_depth` of the pad (see above), at most sqrt(area / pi), at least `patch_min_radius`;
    a pad without a fit (NaN curvature) keeps sqrt(area / pi). The fitted curvatures are used as
    they are: discounting their noise (k - 2 standard errors) ranked outcomes worse on random_urdfs
    (AUC 0.878 -> 0.860, experiments/results/accept/README.md)."""
    old = np.sqrt(np.asarray(areas) / np.pi)
    kappa = np.asarray(curvature)
    convex = np.where(kappa > 0, kappa, 0.0)
    with np.errstate(divide="ignore"):
        conform = np.sqrt(2 * config.patch_depth / convex)     # inf where flat or concave
    a = np.minimum(conform, extent)
    r = np.minimum(ellipse_torque_radius(a[..., 0], a[..., 1]), old)
    r = np.where(np.isnan(r), old, np.maximum(r, config.patch_min_radius))
    return r.min(axis=1)
