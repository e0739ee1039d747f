"""What the object offers a pad (our addition to the paper's contact-area test, issue 9).

The paper accepts a pose when both pads touch at least half of the pad's area. A feature
narrower than the pad (a 15 mm handle under a 25 mm pad) or lower than it (an 8 mm phone whose
side the plates' tips reach) can never pass, however well it is held. Here a pad's *offer* is the
object's silhouette in the pad's rectangle: the cells (the contact grid of `contact.py`) into which
some point lying between the two pad planes (within `contact_tolerance` outside them) projects.
A pose is accepted when each pad touches at least `offer_min_frac` of its offer and at least
`offer_floor` m^2 (the paper's test still accepts what it accepted).

The numbers (stated choices, set on the everyday set, experiments/results/everyday/): the
position noise (sigma 2.5 mm) spreads the silhouette of the 9 mm phone to 225-375 mm^2 where
the pads at the plates' tips touch 50-275 mm^2, so `offer_min_frac` is 0.4 (0.5 finds 0
grasps on the phone); the floor of 3 cells (75 mm^2) keeps a contact that noise alone could
fake off both pads. Friction holds the weight whatever the area (2 mu F = 40 N against 1-5 N
here); what a small patch loses is torque, which the ranking weighs (rank.py).

The touch band (issue 9, `offer_tolerance`, 5 mm = 2 sigma of the position noise): the silhouette
spreads with the noise at every edge, the touch (points within 2.5 mm of the pad plane) does not,
and the plane sits at voxel centres that a rounded edge pulls inward. On the phone, pads at the
plates' tips (2 mm above the table) touched 0-150 mm^2 (median 75) of an offer of 250-400 mm^2:
0 of 33 such poses passed; read within 5 mm, 14 do. The search (search.py) uses the band only for
poses its strict test rejects at every opening and back-off, and ranks them last.
"""
from __future__ import annotations

import dataclasses

import numpy as np
from scipy.spatial import cKDTree

from opgrasp.planner.config import PlannerConfig
from opgrasp.planner.contact import PointGrid, _covered_cells, ball_pairs, offered_cells, pad_contact_areas
from opgrasp.planner.gripper import Gripper

_CHUNK = 256   # poses per tree query: bounds the (pairs,) temporaries on dense clouds


def offered_areas(poses: np.ndarray, widths: np.ndarray, points: np.ndarray, tree: cKDTree,
                  gripper: Gripper, config: PlannerConfig = PlannerConfig(), limit=None) -> np.ndarray:
    """(k,) m^2, the object's silhouette between the pads of (k, 4, 4) poses, in pad cells.

    The two pads face each other across the same slab, so one silhouette serves both.
    tree : a `contact.PointGrid` of `points` (the search's: one compiled pass, issue 12) or a
    cKDTree (the vectorised numpy definition, the kernel's reference). limit : (k,) m^2, with a
    grid only: a pose's area is exact up to its limit, and above the limit where it exceeds it.
    """
    cell, tol = config.contact_cell, config.contact_tolerance
    if isinstance(tree, PointGrid):
        w = np.asarray(widths, dtype=float)
        chunk_max = np.maximum.reduceat(w, np.arange(0, len(w), _CHUNK)) if len(w) else w
        radius = np.hypot(np.hypot(gripper.finger_width, gripper.finger_length) / 2,
                          np.repeat(chunk_max, _CHUNK)[:len(w)] / 2 + tol)   # the numpy path's ball, per chunk
        cells = None if limit is None else np.asarray(limit, dtype=float) / (cell * cell) * (1 + 1e-9) + 1e-9
        count = offered_cells(poses, radius, w / 2 + tol, tree, gripper, cell, cells)
        return np.minimum(count * cell * cell, gripper.pad_area)
    out = np.zeros(len(poses))
    for start in range(0, len(poses), _CHUNK):
        part = slice(start, start + _CHUNK)
        p, w = poses[part], np.asarray(widths, dtype=float)[part]
        radius = float(np.hypot(np.hypot(gripper.finger_width, gripper.finger_length) / 2, w.max() / 2 + tol))
        i, j = ball_pairs(tree, p[:, :3, 3], radius)
        rel = np.take(points, j, axis=0) - np.take(p[:, :3, 3], i, axis=0)
        depth = np.abs(np.einsum("ij,ij->i", rel, np.take(p[:, :3, 0], i, axis=0)))
        inside = np.flatnonzero(depth <= np.take(w, i) / 2 + tol)
        i, rel = np.take(i, inside), np.take(rel, inside, axis=0)
        # In `_covered_cells` at angle 0 the approach coordinate is u and the y coordinate is -v.
        u = np.einsum("ij,ij->i", rel, np.take(p[:, :3, 2], i, axis=0))
        v = -np.einsum("ij,ij->i", rel, np.take(p[:, :3, 1], i, axis=0))
        out[part] = _covered_cells(i, u, v, np.zeros(1), len(p), gripper, cell) * cell * cell
    return np.minimum(out, gripper.pad_area)


def band_areas(poses: np.ndarray, widths: np.ndarray, points: np.ndarray, normals, tree, gripper: Gripper,
               config: PlannerConfig = PlannerConfig()) -> np.ndarray:
    """(k, 2) m^2, what each pad of (k, 4, 4) poses touches within `offer_tolerance` of its plane
    (the contact area of `contact.py` with that band). tree : a `contact.PointGrid` of (points,
    normals) to reuse, or anything else (normals then needed)."""
    band = dataclasses.replace(config, contact_tolerance=config.offer_tolerance)
    grid = tree if isinstance(tree, PointGrid) else None
    if grid is None and normals is None:
        raise ValueError("band_areas needs the points' normals unless tree is a contact.PointGrid")
    x, z = poses[:, :3, 0], poses[:, :3, 2]
    return pad_contact_areas(poses[:, :3, 3], x, np.asarray(widths, dtype=float), z, np.cross(x, z), np.zeros(1),
                             points, normals, grid, gripper, band)[:, 0]


def area_accepted(areas: np.ndarray, poses: np.ndarray, widths: np.ndarray, points: np.ndarray,
                  tree: cKDTree, gripper: Gripper, config: PlannerConfig = PlannerConfig(),
                  normals=None, band: bool = False):
    """(k,) bool: the paper's half-pad test on (k, 2) pad areas, or (with `offer_criterion`) the
    offered-area test on the poses the paper's test rejects.

    band : also return (k,) bool, the poses the offered-area test accepts when their touch is read
    within `offer_tolerance` (issue 9; normals needed unless tree is a `PointGrid`): every pose
    accepted, and those only the band accepts.
    """
    touched = areas.min(axis=1)
    ok = touched >= config.min_contact_area_frac * gripper.pad_area
    if not config.offer_criterion:
        return (ok, ok.copy()) if band else ok
    test = np.flatnonzero(~ok)
    ok[_offer_passes(test, touched, poses, widths, points, tree, gripper, config)] = True
    if not band:
        return ok
    loose = ok.copy()
    test = np.flatnonzero(~ok)
    if config.offer_tolerance is not None and len(test):
        wide = touched.copy()
        wide[test] = band_areas(poses[test], widths[test], points, normals, tree, gripper, config).min(axis=1)
        loose[_offer_passes(test, wide, poses, widths, points, tree, gripper, config)] = True
    return ok, loose


def _offer_passes(test, touched, poses, widths, points, tree, gripper: Gripper, config: PlannerConfig) -> np.ndarray:
    """The indices among `test` whose smaller pad's `touched` (k,) m^2 passes the offered-area test."""
    test = test[touched[test] >= config.offer_floor]
    # The offer is at most the pad (`offered_areas` caps it): a pad touching offer_min_frac of the
    # pad passes without it, and the silhouette is counted only until it rules a pose out.
    sure = touched[test] >= config.offer_min_frac * gripper.pad_area
    passed, test = [test[sure]], test[~sure]
    if len(test):
        limit = (touched[test] / config.offer_min_frac if config.offer_min_frac > 0 else None) if isinstance(tree, PointGrid) else None
        offered = offered_areas(poses[test], widths[test], points, tree, gripper, config, limit)
        passed.append(test[touched[test] >= config.offer_min_frac * offered])
    return np.concatenate(passed)
