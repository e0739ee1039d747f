"""Grasp candidate search (paper 5.2): rotate the hand about each kept voxel's normal, keep poses
whose two pads both touch more than the threshold area, whose width fits, and whose hand clears.

Pose of voxel a with opposing voxel b: closing axis x = (n_b - n_a) / |n_b - n_a| (from a's
face into the object, both faces' normals averaged), width d = (c_b - c_a) . x, centre
c_a + x d / 2 (midway between the faces, laterally at a), approach axis
z = cos(k step) e1 + sin(k step) e2 for k = 0 .. 2 pi / step - 1, y = z x x.
e1 is the Hough frame's pole projected off x (the object's own axis), so the object frame's
rotations carry the candidates with it.

Clearance (the paper leaves it out; physics needs it): the hand comes in along +z with the
plates open at `max_opening`, so any part of the object in the palm's footprint behind the pads,
or in the plates' slabs anywhere up to the pads' front edge, would be hit on the way in. Issue 9:
the plates may instead be at the pose's pre-grasp opening, width + `pregrasp_margin` (the palm
keeps its width); a pose is searched (back-offs included) at the opening `pregrasp_order` puts
first, and where it fails there at the other. Its `openings` entry says which it got; the grasp
file carries it and the simulator opens the pads to it.
Closing, a plate sweeps from its open position to the contact face: an obstacle there is a plate
hit too. The object is represented by the mean points of all occupied voxels, and the hand is
grown by `clearance_margin` for it. Rejected poses are retried backed off along -approach
(`backoff`; our addition, the paper centres the pads on the contact). With a support plane
(`support_plane`, e.g. the table) the hand's palm and open plates must stay above it, and the hand
may not come in from below it; `approach_cone` limits the approach direction.

Speed (issue 12): contact areas for every pose come from one compiled kernel over a point grid
(`contact.py`); the clearance test is a compiled loop that ends a pose at its first palm hit (most
rejected poses), so the obstacles are scanned in full only for poses that may pass. The hand's
boxes and the reason names come from `hand.py`, shared with the baseline and the simulator.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from numba import njit

from opgrasp.planner.config import PlannerConfig
from opgrasp.planner.contact import PointGrid, contact_grid, pad_contact_areas
from opgrasp.planner.gripper import Gripper
from opgrasp.planner.hand import REASONS, Reason, hand_boxes, hand_hull_corners, pregrasp_opening
from opgrasp.planner.offer import area_accepted
from opgrasp.planner.opposing import Opposing
from opgrasp.planner.voxels import VoxelGrid

__all__ = ["REASONS", "Reason", "Candidates", "hand_clearance", "hand_corners", "support_violations",
           "tilt_clearance", "raise_for_tilt",
           "search_candidates"]


@dataclass(frozen=True)
class Candidates:
    """All searched poses (m voxels x r rotations, flattened).

    poses : (k, 4, 4) gripper -> object; widths : (k,) m; areas : (k, 2) m^2
    voxel : (k,) int, index into the VoxelGrid; reason : (k,) int, a `Reason` (0 = accepted; its
        name is REASONS[reason])
    backoff : (k,) float, m, how far the accepted hand was moved back along -approach (0: the
        paper's pose, pads centred on the contact)
    openings : (k,) float, m, the plates' separation on the way in at which the pose was
        accepted: the full opening or its pre-grasp opening, width + `pregrasp_margin` (issue 9;
        a rejected pose: the opening `pregrasp_order` tries first)
    fallback : (k,) bool, accepted only by issue 9's coverage additions: its voxel's partner lies
        outside `opposing_max_angle` (`opposing_fallback_angle`), or the pose passed only when the
        strict search had rejected it and the offered-area test read its touch in the
        `offer_tolerance` band. The pipeline ranks these last (`rank_fallback_last`).
    """

    poses: np.ndarray
    widths: np.ndarray
    areas: np.ndarray
    voxel: np.ndarray
    reason: np.ndarray
    backoff: np.ndarray
    openings: np.ndarray
    fallback: np.ndarray

    @property
    def accepted(self) -> np.ndarray:
        return self.reason == Reason.ACCEPTED


def _approach_basis(x: np.ndarray, reference: np.ndarray, fallback: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit e1, e2 perpendicular to each x (m, 3), e1 from `reference` projected off x."""
    ref = np.where((np.abs(x @ reference) > 0.9)[:, None], fallback, reference)
    e1 = ref - np.einsum("ij,ij->i", ref, x)[:, None] * x
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    return e1, np.cross(x, e1)


def hand_clearance(poses: np.ndarray, obstacles: np.ndarray, gripper: Gripper, margin: float = 0.0,
                   widths: np.ndarray | None = None, openings: np.ndarray | None = None,
                   hint: np.ndarray | None = None) -> np.ndarray:
    """(k,) reason for (k, 4, 4) poses: 0 clear, Reason.PALM, or Reason.FINGER (a plate hit).

    obstacles : (u, 3) points of the object, object frame. margin : m, the hand grows by this
    outward, backward and at the palm's front (not at the plates' inner faces, which touch the
    object): obstacles are voxel means 10 mm apart, so a palm corner can clip the surface between
    them (seen in MuJoCo on a box edge). The hand comes in along +z: an obstacle in the grown
    palm's footprint anywhere behind its front is a palm hit, one in an open plate's slab behind
    its tip a plate hit. widths : (k,) m, pad separation at contact: when given, the plates'
    closing sweep is checked too (an obstacle between a plate's open position and its contact
    face, more than 2 x `margin` off the face, would be hit while closing). openings : (k,) m,
    the plates' separation on the way in (a pre-grasp opening); None: fully open. The palm keeps
    its full width at any opening. hint : (k,) int64, in and out: per pose an obstacle to test
    first (-1: none); on return, the obstacle its palm hit (-1: no palm hit). The back-offs pass
    each pose's hit on to its shifted pose, which mostly hits it again (issue 12).
    """
    poses = np.ascontiguousarray(poses, dtype=float).reshape(-1, 4, 4)
    obstacles = np.ascontiguousarray(obstacles, dtype=float).reshape(-1, 3)
    grown, exact = hand_boxes(gripper, grow=margin), hand_boxes(gripper)
    sweep = widths is not None
    half_width = np.asarray(widths, dtype=float) / 2 if sweep else np.zeros(len(poses))
    if openings is None:       # fully open: the plates' slabs reach the palm's sides
        half_open = np.full(len(poses), exact.plate_pos.lo[0])
        plate_out = np.full(len(poses), grown.palm.hi[0])
    else:
        half_open = np.asarray(openings, dtype=float).reshape(len(poses)) / 2
        plate_out = half_open + gripper.finger_thickness + margin
    hint = _NO_HINT if hint is None else hint
    return _clearance_kernel(poses, np.ascontiguousarray(obstacles.T), hint, np.ascontiguousarray(half_width), sweep,
                             grown.palm.hi[0], grown.palm.hi[1], grown.palm.hi[2], grown.plate_pos.hi[2],
                             np.ascontiguousarray(half_open), np.ascontiguousarray(plate_out), 2 * margin,
                             exact.plate_pos.hi[2])


_NO_HINT = np.zeros(0, np.int64)


@njit(cache=True, nogil=True)
def _palm_hit(R, q, ox, oy, oz, off_x, off_y, off_z, slab_x, slab_y, palm_z):   # pragma: no cover (compiled)
    """Whether obstacle q is in pose R's palm footprint behind its front (the block test's terms)."""
    ly = abs(R[0, 1] * ox[q] + R[1, 1] * oy[q] + R[2, 1] * oz[q] - off_y)
    lx = abs(R[0, 0] * ox[q] + R[1, 0] * oy[q] + R[2, 0] * oz[q] - off_x)
    lz = R[0, 2] * ox[q] + R[1, 2] * oy[q] + R[2, 2] * oz[q] - off_z
    return (not ly > slab_y) and (not lx > slab_x) and lz <= palm_z


@njit(cache=True, nogil=True)
def _clearance_kernel(poses, columns, hint, half_width, sweep, slab_x, slab_y, palm_z, tip_z, half_open,
                      plate_out, sweep_gap, sweep_z):   # pragma: no cover (compiled)
    """Per pose, whether any obstacle (columns (3, u)) hits the palm, else any a plate; half_open,
    plate_out (k,): each pose's plate slab, inner face to grown outer face.

    Issue 12: the obstacles are tested in blocks of 64 with no branch per obstacle (the compiler
    vectorises the block), and a pose stops at the first block holding a palm hit. The scan
    starts at the block that stopped the pose before: neighbouring poses (the rotations about one
    voxel's normal) mostly hit the same surface. The answer is whether any obstacle hits, so the
    order changes nothing but the time (paper box: 5.6 -> 2.9 ms per plan). A pose's `hint`
    obstacle (see `hand_clearance`) is tried before any block."""
    k, u = poses.shape[0], columns.shape[1]
    hinted = hint.shape[0] > 0
    out = np.zeros(k, np.int64)
    ox, oy, oz = columns[0], columns[1], columns[2]
    block = 64
    n_blocks = (u + block - 1) // block
    first = 0
    for p in range(k):
        R = poses[p]
        # Rows of R^T (the gripper's axes) and their offsets: local = axis . o - axis . t
        ax0, ax1, ax2 = R[0, 0], R[1, 0], R[2, 0]
        ay0, ay1, ay2 = R[0, 1], R[1, 1], R[2, 1]
        az0, az1, az2 = R[0, 2], R[1, 2], R[2, 2]
        off_x = ax0 * R[0, 3] + ax1 * R[1, 3] + ax2 * R[2, 3]
        off_y = ay0 * R[0, 3] + ay1 * R[1, 3] + ay2 * R[2, 3]
        off_z = az0 * R[0, 3] + az1 * R[1, 3] + az2 * R[2, 3]
        if hinted and hint[p] >= 0 and _palm_hit(R, hint[p], ox, oy, oz, off_x, off_y, off_z, slab_x, slab_y, palm_z):
            out[p] = 3                                   # Reason.PALM, whatever the other obstacles
            continue
        inner, ho, po = half_width[p] + sweep_gap, half_open[p], plate_out[p]
        palm, plate = 0, 0
        for i in range(n_blocks):
            b = first + i - n_blocks if first + i >= n_blocks else first + i
            for q in range(b * block, min(b * block + block, u)):
                ly = abs(ay0 * ox[q] + ay1 * oy[q] + ay2 * oz[q] - off_y)
                lx = abs(ax0 * ox[q] + ax1 * oy[q] + ax2 * oz[q] - off_x)
                lz = az0 * ox[q] + az1 * oy[q] + az2 * oz[q] - off_z
                # comparisons as the scalar tests had them (a NaN fails `>` and `>=` alike)
                inside = (not ly > slab_y) & (not lx > slab_x)
                palm += inside & (lz <= palm_z)
                # a plate: in its open slab behind the tip, or in the closing sweep off its face
                slab = lx >= ho
                plate += inside & ((slab & (lz <= tip_z) & (lx <= po))
                                   | ((not slab) & sweep & (lx > inner) & (abs(lz) <= sweep_z)))
            if palm:
                first = b
                break
        out[p] = 3 if palm else (4 if plate else 0)     # Reason.PALM beats Reason.FINGER
        if hinted:
            hint[p] = -1
            if palm:                                     # the block's first palm hit, for the next try
                for q in range(first * block, min(first * block + block, u)):
                    if _palm_hit(R, q, ox, oy, oz, off_x, off_y, off_z, slab_x, slab_y, palm_z):
                        hint[p] = q
                        break
    return out


def hand_corners(poses: np.ndarray, gripper: Gripper, openings: np.ndarray | None = None) -> np.ndarray:
    """(k, c, 3) points spanning the hand's hull, object frame: the 8 corners of the box around
    the palm and both fully open plates, or (openings (k,) m given) the palm's and each plate's."""
    corners = hand_hull_corners(gripper, openings)
    if openings is None:
        return np.einsum("kij,cj->kci", poses[:, :3, :3], corners) + poses[:, None, :3, 3]
    return np.einsum("kij,kcj->kci", poses[:, :3, :3], corners) + poses[:, None, :3, 3]


def hand_heights(poses: np.ndarray, gripper: Gripper, normal: np.ndarray, openings: np.ndarray | None = None):
    """(k, c) normal . p of the points spanning the hand's hull (`hand_corners`), object frame.
    With openings, as (R^T n) . c + n . t by one matrix product (no per-pose corner arrays)."""
    if openings is None:
        return hand_corners(poses, gripper) @ normal
    local = np.einsum("kji,j->ki", poses[:, :3, :3], normal)            # R^T n, gripper frame
    closed = hand_hull_corners(gripper, np.zeros(1))[0]                 # plates at opening 0
    sign = np.concatenate([np.zeros(8), np.repeat([-1.0, 1.0], 8)])     # palm, -x plate, +x plate
    return (local @ closed.T + (poses[:, :3, 3] @ normal)[:, None]
            + 0.5 * np.asarray(openings, dtype=float)[:, None] * local[:, :1] * sign[None, :])


def support_violations(poses: np.ndarray, gripper: Gripper, plane, margin: float,
                       openings: np.ndarray | None = None) -> np.ndarray:
    """(k,) True where the hand would cross the support plane: a corner below it at the grasp, or
    an approach from the support's side (the hand then sweeps through the support on its way in)."""
    n, d = np.asarray(plane[:3], dtype=float), float(plane[3])
    below = (hand_heights(poses, gripper, n, openings) < d + margin).any(axis=1)
    from_below = poses[:, :3, 2] @ n > 1e-9
    return below | from_below


def tilt_clearance(poses: np.ndarray, gripper: Gripper, plane, tilt: float,
                   openings: np.ndarray | None = None) -> np.ndarray:
    """(k,) m: the height above the support plane of the hand's lowest point when the hand is
    turned by `tilt` (rad) about the worst axis through its grasp centre (a bound). Turned about a
    unit axis a, a hull corner at r from the centre moves by sin(tilt) a x r + (1 - cos(tilt))
    ((a . r) a - r), i.e. down by at most sin(tilt) |r x n| + (1 - cos(tilt)) (|r| + n . r)."""
    n, d = np.asarray(plane[:3], dtype=float), float(plane[3])
    corners = hand_corners(poses, gripper, openings)
    r = corners - poses[:, None, :3, 3]
    drop = (np.sin(tilt) * np.linalg.norm(np.cross(r, n), axis=2)
            + (1.0 - np.cos(tilt)) * (np.linalg.norm(r, axis=2) + r @ n))
    return (corners @ n - d - drop).min(axis=1)


def raise_for_tilt(cands: "Candidates", points, normals, grid: PointGrid, obstacles, gripper: Gripper,
                   config: PlannerConfig) -> "Candidates":
    """`cands` with each accepted pose whose hand, turned by `support_tilt`, would come within
    `support_margin` of the support raised by the shortfall along -approach, where the raised pads
    still hold `support_tilt_keep` of their length on the object and the raised pose passes every
    test; the others unchanged (config.py, `support_tilt`)."""
    poses, areas, backoff = cands.poses.copy(), cands.areas.copy(), cands.backoff.copy()
    n = np.asarray(config.support_plane[:3], dtype=float)
    acc = np.flatnonzero(cands.accepted)
    full = cands.openings[acc] >= gripper.max_opening
    short = np.zeros(len(acc))
    for sel, opens in ((full, None), (~full, cands.openings[acc])):   # fully open: the hand's own box
        if sel.any():
            short[sel] = config.support_margin - tilt_clearance(poses[acc[sel]], gripper, config.support_plane,
                                                                config.support_tilt, None if opens is None else opens[sel])
    down = -(poses[acc, :3, 2] @ n)                 # how fast backing off lifts the hand
    go = np.flatnonzero((down > 0.5) & (short > 0))
    if len(go) == 0:
        return cands
    idx = acc[go]
    # Only where the raised pads still hold `support_tilt_keep` of their length (projected on the
    # support's normal) on the object (config.py).
    held = _held_height(poses[idx], cands.widths[idx], points, gripper, config)
    ok = held - short[go] >= config.support_tilt_keep * gripper.finger_length * down[go]
    idx = idx[ok]
    distance = short[go][ok] / down[go][ok]    # not capped by `support_backoff_max`: the area tests judge it
    reason, shift = np.ones(len(poses), np.int64), np.zeros(len(poses))
    _accept_shifted(idx, distance, poses, cands.widths, areas, reason, shift, points, normals, grid, grid, obstacles,
                    gripper, config, None if bool(np.all(cands.openings[idx] >= gripper.max_opening)) else cands.openings)
    raised = idx[reason[idx] == 0]
    backoff[raised] += shift[raised]
    return dataclasses.replace(cands, poses=poses, areas=areas, backoff=backoff)


def _held_height(poses: np.ndarray, widths: np.ndarray, points: np.ndarray, gripper: Gripper,
                 config: PlannerConfig, chunk: int = 64) -> np.ndarray:
    """(k,) m: how far above the pads' lowest edge the object reaches between the pads (the
    `support_tilt_top_percentile` of its points' heights there along the support's normal, minus
    the edge's height; 0 if none)."""
    n = np.asarray(config.support_plane[:3], dtype=float)
    half = np.array([0.5 * gripper.finger_width, 0.5 * gripper.finger_length])    # the pad, across and along
    out = np.zeros(len(poses))
    height = points @ n
    for s in range(0, len(poses), chunk):
        p = poses[s:s + chunk]
        local = np.matmul(points[None] - p[:, None, :3, 3], p[:, :3, :3])      # gripper frame, (k, N, 3)
        inside = ((np.abs(local[..., 0]) <= (0.5 * widths[s:s + chunk] + config.clearance_margin)[:, None])
                  & (np.abs(local[..., 1]) <= half[0]) & (np.abs(local[..., 2]) <= half[1]))
        # a high percentile, not the maximum: the point noise's outliers reach 3 sigma above the face
        ranked = np.sort(np.where(inside, height[None], -np.inf), axis=1)  # each pose's own points last
        count = inside.sum(axis=1)
        at = len(points) - count + np.round(config.support_tilt_top_percentile / 100 * (count - 1)).astype(int)
        top = np.where(count > 0, ranked[np.arange(len(p)), np.clip(at, 0, len(points) - 1)], -np.inf)
        local_n = p[:, :3, :3].transpose(0, 2, 1) @ n                     # the normal in the gripper frame
        edge = p[:, :3, 3] @ n - np.abs(local_n[:, 1:]) @ half - 0.5 * np.abs(local_n[:, 0]) * widths[s:s + chunk]
        out[s:s + chunk] = np.maximum(top - edge, 0.0)
    return out


def _pose_tests(poses, widths, reason, obstacles, gripper: Gripper, config: PlannerConfig,
                openings=None, hint=None) -> np.ndarray:
    """Apply the cone, support and clearance tests, cheapest first, to poses whose `reason` is 0;
    openings (k,) m: the plates' separation on the way in, None fully open; hint (k,) int64: the
    clearance test's per-pose obstacle hints, in and out (`hand_clearance`)."""
    sub = (lambda i: None) if openings is None else (lambda i: openings[i])
    reason = reason.copy()
    if config.approach_cone is not None:
        axis = np.asarray(config.approach_cone[:3], dtype=float)
        axis /= np.linalg.norm(axis)
        outside = poses[:, :3, 2] @ axis < np.cos(config.approach_cone[3])
        reason = np.where((reason == 0) & outside, Reason.CONE, reason)
    if config.support_plane is not None:
        test = np.flatnonzero(reason == 0)
        hit = support_violations(poses[test], gripper, config.support_plane, config.support_margin, sub(test))
        reason[test[hit]] = Reason.SUPPORT
    if config.check_palm:
        test = np.flatnonzero(reason == 0)
        h = None if hint is None else hint[test]
        reason[test] = hand_clearance(poses[test], obstacles, gripper, config.clearance_margin, widths[test],
                                      sub(test), h)
        if hint is not None:
            hint[test] = h
    return reason


def _back_off(poses, widths, areas, reason, backoff, points, normals, grid: PointGrid, kdtree, obstacles,
              gripper: Gripper, config: PlannerConfig, openings=None, band=None, hint=None):
    """Retry rejected poses with the hand backed off along -approach (the contact then sits
    toward the plates' tips, as GPD does): per pose the first offset at which every test passes.

    Only rejections an offset can change are retried (area, palm, plate, support; not width or
    cone). Support and clearance run first, so the contact area is only computed for the few
    shifted poses that clear.
    """
    for frac in config.backoff:
        if frac <= 0:
            continue
        retry = np.flatnonzero(_retried(reason))
        if len(retry) == 0:
            break
        _accept_shifted(retry, np.full(len(retry), frac * gripper.finger_length), poses, widths, areas, reason,
                        backoff, points, normals, grid, kdtree, obstacles, gripper, config, openings, band, hint)


_RETRIED = (Reason.AREA, Reason.PALM, Reason.FINGER, Reason.SUPPORT)   # what moving the hand back can change


def _retried(reason: np.ndarray) -> np.ndarray:
    """`np.isin(reason, _RETRIED)`, as four comparisons (np.isin's set machinery costs more here)."""
    out = reason == _RETRIED[0]
    for r in _RETRIED[1:]:
        out |= reason == r
    return out


def _accept_shifted(retry, distance, poses, widths, areas, reason, backoff, points, normals, grid, kdtree,
                    obstacles, gripper: Gripper, config: PlannerConfig, openings=None, band=None,
                    hint=None) -> None:
    """Move poses[retry] back by `distance` (m, per pose) along -approach and accept, in place,
    those that pass every test; support and clearance run first, so the contact area is only
    computed for the few shifted poses that clear. band : a `_Band` that keeps, per pose, the
    first shifted pose only the offer band accepts (issue 9)."""
    shifted = poses[retry].copy()
    shifted[:, :3, 3] -= distance[:, None] * shifted[:, :3, 2]
    h = None if hint is None else hint[retry]           # each pose's last palm hit, tried first
    ok = _pose_tests(shifted, widths[retry], np.zeros(len(retry), np.int64), obstacles, gripper, config,
                     None if openings is None else openings[retry], h) == 0
    if hint is not None:
        hint[retry] = h
    retry, shifted, distance = retry[ok], shifted[ok], distance[ok]
    if len(retry) == 0:
        return
    z, x = shifted[:, :3, 2], shifted[:, :3, 0]
    new_areas = pad_contact_areas(shifted[:, :3, 3], x, widths[retry], z, np.cross(x, z), np.zeros(1),
                                  points, normals, grid, gripper, config)[:, 0]
    if band is None:
        good = area_accepted(new_areas, shifted, widths[retry], points, kdtree, gripper, config)
    else:
        good, loose = area_accepted(new_areas, shifted, widths[retry], points, kdtree, gripper, config, band=True)
        band.keep(retry, loose & ~good, shifted, new_areas, distance)
    retry = retry[good]
    poses[retry], areas[retry], reason[retry], backoff[retry] = shifted[good], new_areas[good], 0, distance[good]


def _back_off_to_support(poses, widths, areas, reason, backoff, points, normals, grid, kdtree, obstacles,
                         gripper: Gripper, config: PlannerConfig, openings=None, band=None, hint=None):
    """Retry still-rejected poses backed off just far enough that the hand's lowest corner clears
    the support by `support_margin` (issue 9: a phone or a wrench lying flat is held at the plates'
    tips). Only approaches toward the support, and at most `support_backoff_max` x finger_length."""
    n, d = np.asarray(config.support_plane[:3], dtype=float), float(config.support_plane[3])
    retry = np.flatnonzero(_retried(reason))
    down = -(poses[retry, :3, 2] @ n)                 # how fast backing off lifts the hand
    lowest = hand_heights(poses[retry], gripper, n, None if openings is None else openings[retry]).min(axis=1) - d
    distance = (config.support_margin + 1e-4 - lowest) / np.maximum(down, 1e-9)
    fit = (down > 0.5) & (distance > 0) & (distance <= config.support_backoff_max * gripper.finger_length)
    _accept_shifted(retry[fit], distance[fit], poses, widths, areas, reason, backoff, points, normals, grid, kdtree,
                    obstacles, gripper, config, openings, band, hint)


def search_candidates(voxels: VoxelGrid, opposing: Opposing, points, normals, frame: np.ndarray,
                      gripper: Gripper, config: PlannerConfig = PlannerConfig(),
                      tree: PointGrid | None = None) -> Candidates:
    """Evaluate every rotation of the hand about every kept voxel's normal (then back-offs).

    tree : a `contact.PointGrid` of (points, normals) to reuse; None (or an old cKDTree) builds one.
    """
    idx = np.flatnonzero(opposing.keep)
    steps = max(int(round(2 * np.pi / config.rotation_step)), 1)
    angles = np.arange(steps) * (2 * np.pi / steps)
    m = len(idx)
    # Closing axis from both faces' evidence: -n_a and n_b average the two voxels' normal noise.
    x = voxels.normals[opposing.partner[idx]] - voxels.normals[idx]
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    widths = np.einsum("ij,ij->i", voxels.centers[opposing.partner[idx]] - voxels.centers[idx], x)
    # Both faces of a wall thinner than the point noise can pair with their centroids swapped along
    # x (an espresso cup's 2 mm wall read -1.5 mm): the wall is then thinner than we can measure,
    # so it is 0 wide, not negative (which the grasp file refuses). The paper's half-voxel depth
    # keeps its widths positive.
    widths = np.maximum(widths, 0.0)
    centers = voxels.centers[idx] + x * (widths / 2)[:, None]
    e1, e2 = _approach_basis(x, frame[2], frame[0])
    grid = tree if isinstance(tree, PointGrid) else contact_grid(points, normals, gripper, config)
    areas = pad_contact_areas(centers, x, widths, e1, e2, angles, points, normals, grid, gripper, config)

    threshold = config.min_contact_area_frac * gripper.pad_area
    reason = np.where(areas.min(axis=2) < threshold, Reason.AREA, Reason.ACCEPTED)
    reason = np.where((widths > gripper.max_opening)[:, None], Reason.WIDTH, reason).reshape(-1)

    z = np.cos(angles)[None, :, None] * e1[:, None, :] + np.sin(angles)[None, :, None] * e2[:, None, :]
    xx = np.broadcast_to(x[:, None, :], z.shape)
    y = np.cross(z, xx)
    poses = np.zeros((m, steps, 4, 4))
    poses[..., :3, 0], poses[..., :3, 1], poses[..., :3, 2] = xx, y, z
    poses[..., :3, 3] = centers[:, None, :]
    poses[..., 3, 3] = 1.0
    poses = poses.reshape(-1, 4, 4)
    all_widths, areas = np.repeat(widths, steps), areas.reshape(-1, 2)
    full = np.full(len(poses), float(gripper.max_opening))
    narrow = pregrasp_opening(all_widths, gripper, config.pregrasp_margin)
    # Issue 9: the plates at the pre-grasp opening clear where fully open ones cannot (the lower
    # plate under the table on a slanted face, the inner plate against the far side of a donut's
    # hole); `pregrasp_order` says which opening a pose tries first and whether it tries the other.
    order = "open" if config.pregrasp_margin is None else config.pregrasp_order
    first, second = {"open": (full, None), "open_first": (full, narrow), "pregrasp_first": (narrow, full),
                     "pregrasp_only": (narrow, None)}[order]
    obstacles = voxels.occupied_centers
    out_poses, out_areas, out_reason, backoff, openings, band = _search_openings(
        poses, all_widths, areas, reason, first, second, narrow, points, normals, grid, obstacles, gripper, config)
    # Issue 9: a pose the strict search rejected takes the first pose (opening, then back-off) that
    # the offer band accepted, and every accepted pose of a voxel whose partner only
    # `opposing_fallback_angle` admits is a fallback too.
    fallback = np.zeros(len(poses), bool)
    if band is not None:
        got = np.flatnonzero((out_reason != Reason.ACCEPTED) & band.found)
        out_poses[got], out_areas[got], backoff[got], openings[got] = band.poses[got], band.areas[got], band.backoff[got], band.openings[got]
        out_reason[got] = Reason.ACCEPTED
        fallback[got] = True
    wide = np.einsum("ij,ij->i", voxels.normals[idx], voxels.normals[opposing.partner[idx]]) > -np.cos(config.opposing_max_angle)
    fallback = (fallback | np.repeat(wide, steps)) & (out_reason == Reason.ACCEPTED)
    return Candidates(poses=out_poses, widths=all_widths, areas=out_areas, voxel=np.repeat(idx, steps),
                      reason=out_reason, backoff=backoff, openings=openings, fallback=fallback)


class _Band:
    """Per pose, the first pose that only the offer band accepted (issue 9): kept while the strict
    search goes on, taken only where that search rejects the pose in the end."""

    def __init__(self, poses: np.ndarray, openings: np.ndarray):
        self.found = np.zeros(len(poses), bool)
        self.poses, self.areas = poses.copy(), np.zeros((len(poses), 2))
        self.backoff, self.openings = np.zeros(len(poses)), openings.copy()

    def keep(self, index, new, poses, areas, distance) -> None:
        """Record poses[new] etc. for pose numbers index[new] that have none yet."""
        new = np.flatnonzero(new & ~self.found[index])
        i = index[new]
        self.found[i], self.poses[i], self.areas[i] = True, poses[new], areas[new]
        self.backoff[i] = distance if np.isscalar(distance) else distance[new]

    def merge(self, index, other: "_Band") -> None:
        """Take `other`'s records (of poses index) where this has none."""
        new = np.flatnonzero(other.found & ~self.found[index])
        i = index[new]
        self.found[i], self.poses[i], self.areas[i] = True, other.poses[new], other.areas[new]
        self.backoff[i], self.openings[i] = other.backoff[new], other.openings[new]


def _search_openings(poses, widths, areas, reason, first, second, narrow, points, normals, grid, obstacles,
                     gripper: Gripper, config: PlannerConfig):
    """`_clear_poses` at the `first` openings (k,) m, then the rejected poses again at `second`
    (None: not). Returns poses, areas, reason, backoff (m), openings (m), per pose, and the `_Band`
    (None without `offer_tolerance`)."""
    args = (points, normals, grid, grid, obstacles, gripper, config)   # the offer's silhouette runs on the grid too
    openings = first.copy()
    out_poses, out_areas, out_reason, backoff, band = _clear_poses(poses, widths, areas, reason, first, *args)
    if second is not None:        # rejected poses again at the other opening, back-offs included
        retry = np.flatnonzero((out_reason != 0) & (out_reason != Reason.WIDTH) & (out_reason != Reason.CONE)
                               & (narrow < gripper.max_opening))
        p2, a2, r2, b2, band2 = _clear_poses(poses[retry], widths[retry], areas[retry], reason[retry], second[retry],
                                             *args)
        ok = r2 == 0
        got = retry[ok]
        out_poses[got], out_areas[got], out_reason[got], backoff[got] = p2[ok], a2[ok], 0, b2[ok]
        openings[got] = second[got]
        if band is not None:
            band.merge(retry, band2)
    return out_poses, out_areas, out_reason, backoff, openings, band


def _clear_poses(poses, widths, areas, reason, openings, points, normals, grid, kdtree, obstacles,
                 gripper: Gripper, config: PlannerConfig):
    """The offered-area test, the cone, support and clearance tests and the back-offs of poses
    whose area and width tests gave `reason`, the plates `openings` (k,) m apart on the way in.
    Returns new arrays: poses (backed off where accepted so), areas, reason, backoff (m), and a
    `_Band` of the poses only the offer band accepts (None without `offer_tolerance`)."""
    band = _Band(poses, openings) if config.offer_criterion and config.offer_tolerance is not None else None
    poses, areas, reason = poses.copy(), areas.copy(), reason.copy()
    full = bool(np.all(openings >= gripper.max_opening))
    opens = None if full else openings     # None: the fully open hand's own (faster) tests
    cleared = np.zeros(0, np.int64)
    if config.offer_criterion:     # issue 9: a narrow or low feature covers what it offers
        # The offer costs a wide tree query: only for poses that clear the hand, tested first.
        # (With `offer_tolerance` the touch is read in a wider band: a pose under the floor here may pass.)
        floor = config.offer_floor if config.offer_tolerance is None else 0.0
        test = np.flatnonzero((reason == 1) & (areas.min(axis=1) >= floor))
        test = test[_pose_tests(poses[test], widths[test], np.zeros(len(test), np.int64), obstacles, gripper, config,
                                None if opens is None else opens[test]) == 0]
        if band is None:
            cleared = test[area_accepted(areas[test], poses[test], widths[test], points, kdtree, gripper, config)]
        else:
            good, loose = area_accepted(areas[test], poses[test], widths[test], points, kdtree, gripper, config,
                                        band=True)
            band.keep(test, loose & ~good, poses[test], areas[test], 0.0)
            cleared = test[good]
        reason[cleared] = Reason.AREA   # held back from the tests below, which they passed
    hint = np.full(len(poses), -1, np.int64)     # each pose's palm hit, for its backed-off tries
    reason = _pose_tests(poses, widths, reason, obstacles, gripper, config, opens, hint)
    reason[cleared] = 0
    backoff = np.zeros(len(poses))
    _back_off(poses, widths, areas, reason, backoff, points, normals, grid, kdtree, obstacles, gripper, config, opens,
              band, hint)
    if config.support_backoff and config.support_plane is not None:
        _back_off_to_support(poses, widths, areas, reason, backoff, points, normals, grid, kdtree, obstacles,
                             gripper, config, opens, band, hint)
    return poses, areas, reason, backoff, band
