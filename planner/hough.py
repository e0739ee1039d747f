"""Shape labels by the planarity Hough transform with LMedS-robust PCA (paper section 4).

Each oriented point maps to (theta, phi, rho): the spherical angles of its normal and
rho = (x - c) . n, the distance of its tangent plane from the cloud's centroid c (eq. 1; centring
makes labels independent of where the object sits). A plane maps to one point of Hough space, a
cylinder to a curve, a sphere or other curved surface to a surface. Points are voted into coarse
bins; each bin's Hough coordinates get a robust PCA; split faces are merged with their
neighbours; every point gets its cluster's label.

Two choices the paper leaves open, made here:
- Poles. theta/phi scatter normals near the poles over phi. The Hough frame's pole is the
  direction most perpendicular to the normals (smallest eigenvector of sum n n^T): a cylinder's
  axis, a box's smallest face. The two pole bins are single polar caps (no phi split), and every
  PCA runs in a frame of its own whose pole is perpendicular to its cluster's normals, so the
  points it measures sit on that frame's equator, far from any singularity.
- Units. Sigmas are in bin widths (theta/d_theta, phi/d_phi, rho/d_rho), so one threshold serves
  all three axes: a plane's noise cluster stays well inside a bin, a cylinder's curve runs
  across several bins, a sphere spreads over several bins in two directions.
"""
from __future__ import annotations

from dataclasses import dataclass

import math

import numpy as np
from numba import njit

from opgrasp.planner.config import PlannerConfig
from opgrasp.planner.voxels import group_codes, group_sums, key_range, row_sum, stable_group_order

PLANE, CYLINDER, OTHER = 0, 1, 2
LABEL_NAMES = ("plane", "cylinder", "other")
_CHI2_3_MEDIAN = 2.3660    # median of chi-square with 3 degrees of freedom
_CHI2_3_975 = 9.3484       # 97.5 % quantile: LMedS inlier bound (Rousseeuw & Leroy 1987)
_CHI2_3_999 = 16.266       # 99.9 % quantile: beyond it a point is not part of its bin's plane


@dataclass(frozen=True)
class HoughResult:
    """Per-point labels and the per-bin table behind the paper's Tables 1 and 2.

    labels : (n,) int, PLANE / CYLINDER / OTHER per point
    cluster : (n,) int, merged cluster of each point (-1: noise)
    bin_keys : (b,) int, (theta, phi, rho) bin index of each occupied strong bin, as (b, 3)
    bin_votes : (b,) int
    bin_sigmas : (b, 3) float, robust sigmas in bin widths, descending
    bin_cluster : (b,) int
    cluster_labels : (c,) int
    cluster_sigmas : (c, 3) float, robust sigmas of the merged cluster, bin widths
    cluster_votes : (c,) int
    cluster_axes : (c, 3) float, unit, object frame: direction most perpendicular to the
        cluster's normals (a cylinder's axis)
    frame : (3, 3) float, rows = Hough frame axes (x: phi = 0, z: pole) in object frame
    centroid : (3,) float, m
    """

    labels: np.ndarray
    cluster: np.ndarray
    bin_keys: np.ndarray
    bin_votes: np.ndarray
    bin_sigmas: np.ndarray
    bin_cluster: np.ndarray
    cluster_labels: np.ndarray
    cluster_sigmas: np.ndarray
    cluster_votes: np.ndarray
    cluster_axes: np.ndarray
    frame: np.ndarray
    centroid: np.ndarray

    def table(self) -> list[dict]:
        """One row per strong bin, most votes first (the paper's Tables 1 and 2)."""
        order = np.argsort(-self.bin_votes, kind="stable")
        return [{"bin": self.bin_keys[i].tolist(), "votes": int(self.bin_votes[i]),
                 "sigmas": np.round(self.bin_sigmas[i], 4).tolist(),
                 "cluster": int(self.bin_cluster[i]),
                 "label": LABEL_NAMES[self.cluster_labels[self.bin_cluster[i]]]} for i in order]


def _perpendicular_frame(normals: np.ndarray) -> np.ndarray:
    """Rows (x, y, z): z = smallest eigenvector of sum n n^T, x = largest; right-handed."""
    scatter = normals.T @ normals
    _, vecs = np.linalg.eigh(scatter)  # ascending
    # Deterministic signs: the largest |component| of each axis is positive (the first of equal
    # ones, as np.argmax; in Python floats: numpy's calls on three numbers cost more than the eigh).
    z, x = _positive(vecs[:, 0].tolist()), _positive(vecs[:, 2].tolist())
    y = [z[1] * x[2] - z[2] * x[1], z[2] * x[0] - z[0] * x[2], z[0] * x[1] - z[1] * x[0]]   # np.cross(z, x)
    return np.array([x, y, z])


def _positive(v: list) -> list:
    """`v * np.sign(v[np.argmax(np.abs(v))])` for a vector of three floats."""
    big = max(range(3), key=lambda i: abs(v[i]))
    sign = (v[big] > 0) - (v[big] < 0)
    return [c * sign for c in v]


def hough_coordinates(normals: np.ndarray, frame: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """theta in [0, pi] and phi in (-pi, pi] of unit normals expressed in `frame` (rows)."""
    local = normals @ frame.T
    theta = np.arccos(np.clip(local[:, 2], -1.0, 1.0))
    phi = np.arctan2(local[:, 1], local[:, 0])
    return theta, phi


def robust_sigmas(coords: np.ndarray, rng: np.random.Generator, trials: int) -> np.ndarray:
    """Descending robust standard deviations of (n, 3) points (see `robust_fit`)."""
    return robust_fit(coords, rng, trials, members=False)[0]


def robust_fit(coords: np.ndarray, rng: np.random.Generator, trials: int,
               members: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
    """Robust sigmas (descending) and members of (n, 3) points: LMedS minimum-volume ellipsoid.

    Random 4-point subsets give candidate ellipsoids; the one of least volume at the median
    Mahalanobis distance wins; points beyond the chi-square 97.5 % bound are dropped and the PCA
    is taken over the rest. `members` (n,) bool marks points within the 99.9 % bound of the final
    fit: the points that belong to the fitted cluster (None with `members=False`: sigmas only).

    Speed (issue 12): everything after the random draws is one compiled call (`_fit_kernel`: the
    LMedS candidates, the inlier moments, the members); the draws are `_robust_fit_numpy`'s, in
    the same order, and the results agree with it to rounding (tested).
    """
    n = len(coords)
    if n < 8:
        cov = np.cov(coords.T) if n > 1 else np.zeros((3, 3))
        return np.sqrt(np.clip(np.linalg.eigvalsh(cov)[::-1], 0, None)), np.ones(n, bool) if members else None
    coords = np.ascontiguousarray(coords, dtype=float)
    pick = _ALL if n <= 600 else rng.choice(n, 600, replace=False)
    idx = rng.integers(min(n, 600), size=(trials, 4))
    cov, inside = _fit_kernel(coords, pick, idx, members)
    sigmas = np.sqrt(np.clip(np.linalg.eigvalsh(cov)[::-1], 0.0, None))
    return sigmas, (inside if members else None)


_ALL = np.zeros(0, np.int64)     # `_fit_kernel`'s pick for "the whole cloud is the sample"


@njit(cache=True, nogil=True)
def _fit_kernel(coords, pick, idx, members):   # pragma: no cover (compiled)
    """`robust_fit` after its random draws, in one call (issue 12: ~10 numpy and kernel calls per
    bin were most of the Hough's Python time), operation for operation as the numpy steps were:
    the LMedS candidate on the sample (coords[pick], or all of coords when pick is empty), its
    scale cov * max(med, 1e-9) / chi2_median + 1e-9 I, the inlier moments within the 97.5 %
    bound (all points when fewer than 4 are inside), and, with `members`, the points within the
    99.9 % bound of the final fit. Returns the final covariance and the members (or an empty mask)."""
    sample = coords if pick.shape[0] == 0 else coords[pick]
    mean, cov, med = _lmeds_kernel(sample, idx)
    m = max(med, 1e-9)
    scale = np.empty((3, 3))
    for a in range(3):
        for b in range(3):
            scale[a, b] = cov[a, b] * m / _CHI2_3_MEDIAN + (1e-9 if a == b else 0.0)
    count, mean, cov = _inlier_moments(coords, mean, _inverse_matrix(scale), _CHI2_3_975)
    if count < 4:
        count, mean, cov = _inlier_moments(coords, mean, np.zeros((3, 3)), np.inf)
    if not members:
        return cov, np.zeros(0, np.bool_)
    grown = np.empty((3, 3))
    for a in range(3):
        for b in range(3):
            grown[a, b] = cov[a, b] + (1e-9 if a == b else 0.0)
    return cov, _within(coords, mean, _inverse_matrix(grown), _CHI2_3_999)


@njit(cache=True, nogil=True)
def _inverse_matrix(c):   # pragma: no cover (compiled)
    """The inverse of a symmetric 3 x 3 matrix as a (3, 3) array (`_inverse3`: no LAPACK call per bin)."""
    _, i00, i01, i02, i11, i12, i22 = _inverse3(c)
    out = np.empty((3, 3))
    out[0, 0], out[0, 1], out[0, 2] = i00, i01, i02
    out[1, 0], out[1, 1], out[1, 2] = i01, i11, i12
    out[2, 0], out[2, 1], out[2, 2] = i02, i12, i22
    return out


@njit(cache=True, nogil=True)
def _lmeds_kernel(sample, idx):   # pragma: no cover (compiled)
    """(mean, covariance, median squared Mahalanobis distance) of the least-volume candidate: per
    4-point subset its mean and covariance (/3, + 1e-6 I), the median over the sample, volume
    det(cov) x median^3; the first least volume wins (as np.argmin)."""
    m = sample.shape[0]
    xs, ys, zs = sample[:, 0].copy(), sample[:, 1].copy(), sample[:, 2].copy()
    d = np.empty(m)
    mu = np.empty(3)
    c = np.empty((3, 3))
    best_vol = np.inf
    best_mean, best_cov, best_med = np.zeros(3), np.eye(3), 1.0
    for k in range(idx.shape[0]):
        for a in range(3):
            mu[a] = (((sample[idx[k, 0], a] + sample[idx[k, 1], a]) + sample[idx[k, 2], a]) + sample[idx[k, 3], a]) / 4.0
        for a in range(3):
            for b in range(3):
                acc = 0.0
                for q in range(4):
                    acc += (sample[idx[k, q], a] - mu[a]) * (sample[idx[k, q], b] - mu[b])
                c[a, b] = acc / 3.0 + (1e-6 if a == b else 0.0)
        det, i00, i01, i02, i11, i12, i22 = _inverse3(c)
        # A candidate loses when its median is at least `beat` (its volume then is not less than
        # the best's, with a margin for rounding): once h + 1 of the m distances reach `beat` the
        # median does, so most candidates stop early and only new leaders need the median.
        beat = (best_vol / det) ** (1.0 / 3.0) * (1.0 + 1e-9) if best_vol < np.inf else np.inf
        reached = 0
        for lo in range(0, m, 64):          # blocks without branches (SIMD), a test per block
            for j in range(lo, min(lo + 64, m)):
                x0, x1, x2 = xs[j] - mu[0], ys[j] - mu[1], zs[j] - mu[2]
                d[j] = (i00 * x0 * x0 + i11 * x1 * x1 + i22 * x2 * x2
                        + 2.0 * (i01 * x0 * x1 + i02 * x0 * x2 + i12 * x1 * x2))
                reached += d[j] >= beat
            if reached > m // 2:
                break
        if reached > m // 2:
            continue
        med = np.median(d)
        volume = det * med ** 3
        if volume < best_vol:
            best_vol = volume
            best_mean, best_cov, best_med = mu.copy(), c.copy(), med
    return best_mean, best_cov, best_med


@njit(cache=True, nogil=True)
def _group_medians(values, lo, hi):   # pragma: no cover (compiled)
    """np.median of values[lo[g]:hi[g]] for every group g, in one call (issue 12: a numpy call per
    bin was 0.4 ms of the box's Hough); the middle value, or the mean of the middle two."""
    out = np.empty(lo.shape[0])
    for g in range(lo.shape[0]):
        out[g] = np.median(values[lo[g]:hi[g]])
    return out


@njit(cache=True, nogil=True)
def _inverse3(c):   # pragma: no cover (compiled)
    """det and the upper triangle of the inverse of a symmetric 3 x 3 matrix (adjugate / det)."""
    a00 = c[1, 1] * c[2, 2] - c[1, 2] * c[1, 2]
    a01 = c[0, 2] * c[1, 2] - c[0, 1] * c[2, 2]
    a02 = c[0, 1] * c[1, 2] - c[0, 2] * c[1, 1]
    det = c[0, 0] * a00 + c[0, 1] * a01 + c[0, 2] * a02
    a11 = c[0, 0] * c[2, 2] - c[0, 2] * c[0, 2]
    a12 = c[0, 1] * c[0, 2] - c[0, 0] * c[1, 2]
    a22 = c[0, 0] * c[1, 1] - c[0, 1] * c[0, 1]
    return det, a00 / det, a01 / det, a02 / det, a11 / det, a12 / det, a22 / det


@njit(cache=True, nogil=True)
def _inlier_moments(coords, mean, inv, bound):   # pragma: no cover (compiled)
    """Count, mean and covariance (n - 1) of the points within `bound` of the quadratic form
    (p - mean)^T inv (p - mean) (two passes, as np.mean and np.cov)."""
    n = coords.shape[0]
    inside = np.zeros(n, np.bool_)
    s = np.zeros(3)
    count = 0
    for i in range(n):
        x0, x1, x2 = coords[i, 0] - mean[0], coords[i, 1] - mean[1], coords[i, 2] - mean[2]
        q = (inv[0, 0] * x0 * x0 + inv[1, 1] * x1 * x1 + inv[2, 2] * x2 * x2
             + (inv[0, 1] + inv[1, 0]) * x0 * x1 + (inv[0, 2] + inv[2, 0]) * x0 * x2 + (inv[1, 2] + inv[2, 1]) * x1 * x2)
        if q <= bound:
            inside[i] = True
            count += 1
            for a in range(3):
                s[a] += coords[i, a]
    m = s / max(count, 1)
    cov = np.zeros((3, 3))
    for i in range(n):
        if inside[i]:
            x0, x1, x2 = coords[i, 0] - m[0], coords[i, 1] - m[1], coords[i, 2] - m[2]
            cov[0, 0] += x0 * x0
            cov[0, 1] += x0 * x1
            cov[0, 2] += x0 * x2
            cov[1, 1] += x1 * x1
            cov[1, 2] += x1 * x2
            cov[2, 2] += x2 * x2
    cov[1, 0], cov[2, 0], cov[2, 1] = cov[0, 1], cov[0, 2], cov[1, 2]
    return count, m, cov / max(count - 1, 1)


@njit(cache=True, nogil=True)
def _within(coords, mean, inv, bound):   # pragma: no cover (compiled)
    """(n,) bool: (p - mean)^T inv (p - mean) <= bound."""
    n = coords.shape[0]
    out = np.empty(n, np.bool_)
    for i in range(n):
        x0, x1, x2 = coords[i, 0] - mean[0], coords[i, 1] - mean[1], coords[i, 2] - mean[2]
        q = (inv[0, 0] * x0 * x0 + inv[1, 1] * x1 * x1 + inv[2, 2] * x2 * x2
             + (inv[0, 1] + inv[1, 0]) * x0 * x1 + (inv[0, 2] + inv[2, 0]) * x0 * x2 + (inv[1, 2] + inv[2, 1]) * x1 * x2)
        out[i] = q <= bound
    return out


def _robust_fit_numpy(coords: np.ndarray, rng: np.random.Generator, trials: int,
               members: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
    """`robust_fit` in vectorised numpy (the code the kernels replaced): the tests' reference.

    Robust sigmas (descending) and members of (n, 3) points: LMedS minimum-volume ellipsoid.

    Random 4-point subsets give candidate ellipsoids; the one of least volume at the median
    Mahalanobis distance wins; points beyond the chi-square 97.5 % bound are dropped and the PCA
    is taken over the rest. `members` (n,) bool marks points within the 99.9 % bound of the final
    fit: the points that belong to the fitted cluster (None with `members=False`: sigmas only).
    """
    n = len(coords)
    if n < 8:
        cov = np.cov(coords.T) if n > 1 else np.zeros((3, 3))
        return np.sqrt(np.clip(np.linalg.eigvalsh(cov)[::-1], 0, None)), np.ones(n, bool) if members else None
    sample = coords if n <= 600 else coords[rng.choice(n, 600, replace=False)]
    idx = rng.integers(len(sample), size=(trials, 4))
    subsets = sample[idx]                                     # (t, 4, 3)
    means = subsets.mean(axis=1)
    dev = subsets - means[:, None, :]
    covs = np.einsum("tki,tkj->tij", dev, dev) / 3.0 + 1e-6 * np.eye(3)
    med = _row_median(_mahalanobis2(sample, means, np.linalg.inv(covs)))
    volume = np.linalg.det(covs) * med ** 3
    best = int(np.argmin(volume))
    scale = covs[best] * max(med[best], 1e-9) / _CHI2_3_MEDIAN + 1e-9 * np.eye(3)
    inliers = np.compress(_quadratic_form(coords, means[best], np.linalg.inv(scale)) <= _CHI2_3_975, coords, axis=0)
    if len(inliers) < 4:
        inliers = coords
    mean, cov = inliers.mean(axis=0), np.cov(inliers.T)
    sigmas = np.sqrt(np.clip(np.linalg.eigvalsh(cov)[::-1], 0.0, None))
    if not members:
        return sigmas, None
    return sigmas, _quadratic_form(coords, mean, np.linalg.inv(cov + 1e-9 * np.eye(3))) <= _CHI2_3_999


def _row_median(d: np.ndarray) -> np.ndarray:
    """`np.median(d, axis=1)`, value for value (finite input), by one partition per row and the
    smallest of the upper half: several times faster than numpy's two-kth partition."""
    h = d.shape[1] // 2
    if d.shape[1] % 2:
        return np.partition(d, h, axis=1)[:, h]
    part = np.partition(d, h - 1, axis=1)
    return (part[:, h - 1] + part[:, h:].min(axis=1)) / 2.0


def _quadratic_form(coords: np.ndarray, mean: np.ndarray, inv: np.ndarray) -> np.ndarray:
    """(n,) (p - mean)^T inv (p - mean); columns summed in order, as `np.sum(axis=1)` does, without
    numpy's slow reduction over rows of three."""
    diff = coords - mean
    prod = (diff @ inv) * diff
    return prod[:, 0] + prod[:, 1] + prod[:, 2]


def _mahalanobis2(points: np.ndarray, means: np.ndarray, inv: np.ndarray) -> np.ndarray:
    """(t, m) squared Mahalanobis distances of (m, 3) points from t ellipsoids (means, inverse covs).

    (p - mu)^T A (p - mu) = quad(p) . a - 2 (A mu) . p + mu^T A mu: one (t, 10) x (10, m) matrix
    product instead of t small batched ones. Points are centred first so the expanded terms stay
    small; the candidates LMedS keeps are well conditioned, where this agrees to ~1e-15.
    """
    centre = points.mean(axis=0)
    p, mu = points - centre, means - centre
    iu = np.triu_indices(3)
    weight = np.where(iu[0] == iu[1], 1.0, 2.0)                 # off-diagonal terms appear twice
    features = np.column_stack([p[:, iu[0]] * p[:, iu[1]], p, np.ones(len(p))])   # (m, 10)
    a_mu = np.einsum("tij,tj->ti", inv, mu)
    coef = np.column_stack([inv[:, iu[0], iu[1]] * weight, -2.0 * a_mu, np.einsum("ti,ti->t", a_mu, mu)])
    return coef @ features.T


def _local_coords(normals, rho, config: PlannerConfig, normal_sum=None) -> tuple[np.ndarray, np.ndarray]:
    """Hough coordinates in bin widths, in a frame whose equator holds these normals; and its pole.

    normal_sum : (3,) `normals.sum(axis=0)` when the caller has it already.
    """
    frame = _perpendicular_frame(normals)
    mean = row_sum(normals) if normal_sum is None else normal_sum
    # Rotate about the pole so the mean normal sits at phi = 0 (keeps a cluster away from the wrap).
    phi0 = float(np.arctan2(mean @ frame[1], mean @ frame[0]))
    coords = _coords_kernel(np.ascontiguousarray(normals, dtype=float), np.ascontiguousarray(rho, dtype=float),
                            frame, phi0, config.theta_bin, config.phi_bin, config.rho_bin)
    return coords, frame[2]


@njit(cache=True, nogil=True)
def _coords_kernel(normals, rho, frame, phi0, theta_bin, phi_bin, rho_bin):   # pragma: no cover (compiled)
    """(n, 3) theta, phi - phi0 wrapped to [-pi, pi] (as np.angle(exp(1j x))), rho, in bin widths."""
    out = np.empty((normals.shape[0], 3))
    c, s = math.cos(phi0), math.sin(phi0)
    for i in range(normals.shape[0]):
        n0, n1, n2 = normals[i, 0], normals[i, 1], normals[i, 2]
        lx = n0 * frame[0, 0] + n1 * frame[0, 1] + n2 * frame[0, 2]
        ly = n0 * frame[1, 0] + n1 * frame[1, 1] + n2 * frame[1, 2]
        lz = n0 * frame[2, 0] + n1 * frame[2, 1] + n2 * frame[2, 2]
        # phi - phi0 wrapped: the angle in the frame turned by phi0 about the pole (one atan2)
        out[i, 0] = math.acos(min(max(lz, -1.0), 1.0)) / theta_bin
        out[i, 1] = math.atan2(c * ly - s * lx, c * lx + s * ly) / phi_bin
        out[i, 2] = rho[i] / rho_bin
    return out


def _classify(sigmas: np.ndarray, config: PlannerConfig) -> int:
    if sigmas[0] <= config.plane_max_sigma:
        return PLANE
    if sigmas[1] <= config.curve_max_sigma:
        return CYLINDER
    return OTHER


def _bin_index(points, normals, centroid, frame, config: PlannerConfig):
    """rho (n,) = (p - centroid) . n, and (n, 3) integer bins of (theta, phi, rho) in `frame`,
    centred on 0; the two polar caps are single bins (phi index 0). One compiled pass."""
    n_theta = int(round(np.pi / config.theta_bin))
    n_phi = max(int(round(2 * np.pi / config.phi_bin)), 1)
    rho, keys = _bin_kernel(np.ascontiguousarray(points, dtype=float), np.ascontiguousarray(normals, dtype=float),
                            np.asarray(centroid, dtype=float), frame, config.theta_bin, config.phi_bin, config.rho_bin,
                            n_theta, n_phi)
    return rho, keys, n_theta, n_phi


@njit(cache=True, nogil=True)
def _bin_kernel(points, normals, centroid, frame, theta_bin, phi_bin, rho_bin, n_theta, n_phi):   # pragma: no cover
    """What `hough_coordinates` and rint(. / bin) give, per point, without (n,) temporaries."""
    n = points.shape[0]
    rho = np.empty(n)
    keys = np.empty((n, 3), np.int64)
    for i in range(n):
        n0, n1, n2 = normals[i, 0], normals[i, 1], normals[i, 2]
        r = (points[i, 0] - centroid[0]) * n0 + (points[i, 1] - centroid[1]) * n1 + (points[i, 2] - centroid[2]) * n2
        lx = n0 * frame[0, 0] + n1 * frame[0, 1] + n2 * frame[0, 2]
        ly = n0 * frame[1, 0] + n1 * frame[1, 1] + n2 * frame[1, 2]
        lz = n0 * frame[2, 0] + n1 * frame[2, 1] + n2 * frame[2, 2]
        ti = min(max(int(np.rint(math.acos(min(max(lz, -1.0), 1.0)) / theta_bin)), 0), n_theta)
        pj = int(np.rint(math.atan2(ly, lx) / phi_bin)) % n_phi
        rho[i] = r
        keys[i, 0] = ti
        keys[i, 1] = 0 if (ti == 0 or ti == n_theta) else pj
        keys[i, 2] = int(np.rint(r / rho_bin))
    return rho, keys


def _neighbours(key, n_theta, n_phi):
    """Keys of the bins touching `key` (26-neighbourhood; phi wraps; caps touch whole rings)."""
    t, p, r = key
    out = set()
    for dt in (-1, 0, 1):
        tt = t + dt
        if tt < 0 or tt > n_theta:
            continue
        cap = tt == 0 or tt == n_theta
        if cap:
            phis = [0]
        elif t == 0 or t == n_theta:      # from a cap, every phi of the next ring touches
            phis = range(n_phi)
        else:
            phis = [(p + dp) % n_phi for dp in (-1, 0, 1)]
        for pp in phis:
            for dr in (-1, 0, 1):
                nb = (tt, pp, r + dr)
                if nb != (t, p, r):
                    out.add(nb)
    return out


class _UnionFind:
    def __init__(self, n):
        self.parent = list(range(n))

    def find(self, i):
        while self.parent[i] != i:
            self.parent[i] = self.parent[self.parent[i]]
            i = self.parent[i]
        return i

    def union(self, i, j):
        ri, rj = self.find(i), self.find(j)
        if ri != rj:
            self.parent[max(ri, rj)] = min(ri, rj)


def classify_shapes(points: np.ndarray, normals: np.ndarray, config: PlannerConfig = PlannerConfig()) -> HoughResult:
    """Label every oriented point plane / cylinder / other (paper section 4, steps 1-2)."""
    rng = np.random.default_rng(config.seed)
    n = len(points)
    centroid = row_sum(points) / n                 # points.mean(axis=0), value for value
    frame = _perpendicular_frame(normals)
    rho, keys, n_theta, n_phi = _bin_index(points, normals, centroid, frame, config)

    low, span = key_range(keys)
    code = ((keys[:, 0] - low[0]) * span[1] + (keys[:, 1] - low[1])) * span[2] + (keys[:, 2] - low[2])
    uniq_code, inverse, votes = group_codes(code)
    uniq = np.column_stack(np.unravel_index(uniq_code, tuple(span))) + low
    order = stable_group_order(inverse, len(votes))
    starts = np.concatenate([[0], np.cumsum(votes)])
    members = [order[starts[b]:starts[b + 1]] for b in range(len(uniq))]

    min_votes = max(3, int(np.ceil(config.min_bin_votes_frac * n)))
    strong = np.flatnonzero(votes >= min_votes)
    if len(strong) == 0:            # a tiny or very scattered cloud: one cluster of everything
        strong = np.array([int(np.argmax(votes))])
    slot = {tuple(uniq[b]): s for s, b in enumerate(strong)}

    # Per-bin normal sums by bincount: it adds in input order, as `normals[members[b]].sum(axis=0)`
    # does (members are in input order), so the sums are the same, in one pass over the points.
    normal_sums = group_sums(inverse, np.ascontiguousarray(normals, dtype=float), len(uniq))[strong]
    bin_normals = [np.take(normals, members[b], axis=0) for b in strong]
    bin_rho = [np.take(rho, members[b]) for b in strong]
    local = [_local_coords(bin_normals[s], bin_rho[s], config, normal_sums[s]) for s in range(len(strong))]
    fits = [robust_fit(coords, rng, config.lmeds_trials) for coords, _ in local]
    sig = np.array([f[0] for f in fits])
    compact = sig[:, 0] <= config.plane_max_sigma

    # Merge: compact neighbours whose clusters coincide (one face split by a bin boundary: mean
    # normals and rho within half a bin), curved bins with curved neighbours (a curve or surface
    # crossing bins); never a face with a curved surface.
    mean_n = normal_sums / np.linalg.norm(normal_sums, axis=1, keepdims=True)
    mid_rho = _group_medians(rho[order], starts[strong], starts[strong + 1])   # np.median of each bin_rho
    uf = _UnionFind(len(strong))
    adjacency = []
    for s, b in enumerate(strong):
        for nb in _neighbours(tuple(uniq[b]), n_theta, n_phi):
            t = slot.get(nb)
            if t is None or t <= s:
                continue
            adjacency.append((s, t))
            if compact[s] and compact[t]:
                same = (mean_n[s] @ mean_n[t] >= np.cos(config.theta_bin / 2)
                        and abs(mid_rho[s] - mid_rho[t]) <= config.rho_bin / 2)
                if same:
                    uf.union(s, t)
            elif not compact[s] and not compact[t]:
                uf.union(s, t)


    groups = {}
    for s in range(len(strong)):
        groups.setdefault(uf.find(s), []).append(s)

    def summarise(slots):
        if len(slots) == 1:                     # a single bin: reuse its fit and pole
            return sig[slots[0]], local[slots[0]][1], len(bin_rho[slots[0]])
        # Bins' points concatenated in slot order, as the cluster's members are listed.
        coords, axis = _local_coords(np.concatenate([bin_normals[s] for s in slots]),
                                     np.concatenate([bin_rho[s] for s in slots]), config)
        sigmas = robust_sigmas(coords, rng, config.lmeds_trials)
        return sigmas, axis, len(coords)

    summary = {root: summarise(slots) for root, slots in sorted(groups.items())}
    # A short piece of a curve clipped by a bin corner looks compact: join it to the curve when
    # the union is still a curve.
    for s, t in adjacency:
        rs, rt = uf.find(s), uf.find(t)
        if rs == rt or compact[s] == compact[t]:
            continue
        c_root, k_root = (rs, rt) if compact[s] else (rt, rs)
        if _classify(summary[k_root][0], config) != CYLINDER:
            continue
        union = summarise(groups[c_root] + groups[k_root])
        if _classify(union[0], config) == CYLINDER:
            uf.union(c_root, k_root)
            new_root = uf.find(c_root)
            groups[new_root] = groups.pop(c_root) + groups.pop(k_root)
            summary.pop(c_root, None)
            summary.pop(k_root, None)
            summary[new_root] = union

    roots = sorted({uf.find(s) for s in range(len(strong))})
    root_id = {r: i for i, r in enumerate(roots)}
    bin_cluster = np.array([root_id[uf.find(s)] for s in range(len(strong))], dtype=int)
    c_sig = np.array([summary[r][0] for r in roots])
    c_axes = np.array([summary[r][1] for r in roots])
    c_votes = np.array([summary[r][2] for r in roots])
    c_labels = np.array([PLANE if all(compact[s] for s in groups[r]) else _classify(summary[r][0], config)
                         for r in roots], dtype=int)

    # Points: strong bins -> their cluster; weak bins -> the strongest adjacent strong bin's cluster.
    bin_to_cluster = np.full(len(uniq), -1, dtype=int)
    bin_to_cluster[strong] = bin_cluster
    for b in np.setdiff1d(np.arange(len(uniq)), strong):
        best, best_votes = -1, 0
        for nb in _neighbours(tuple(uniq[b]), n_theta, n_phi):
            t = slot.get(nb)
            if t is not None and votes[strong[t]] > best_votes:
                best, best_votes = bin_cluster[t], votes[strong[t]]
        bin_to_cluster[b] = best
    cluster = bin_to_cluster[inverse]
    # A plane bin's outliers (e.g. a curved rim sharing the bin with a face) are not that plane.
    for s, b in enumerate(strong):
        if c_labels[bin_cluster[s]] == PLANE:
            cluster[members[b][~fits[s][1]]] = -1
    labels = np.where(cluster >= 0, c_labels[np.maximum(cluster, 0)], OTHER)
    return HoughResult(labels=labels, cluster=cluster, bin_keys=uniq[strong], bin_votes=votes[strong],
                       bin_sigmas=sig, bin_cluster=bin_cluster, cluster_labels=c_labels,
                       cluster_sigmas=c_sig, cluster_votes=c_votes, cluster_axes=c_axes,
                       frame=frame, centroid=centroid)
