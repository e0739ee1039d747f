"""The antipodal baseline (issue 5): GPD / Dex-Net-style sampling of point pairs inside friction cones.

Not the paper's method; the classic sampler it is compared with, on the same oriented points and
the same gripper. Steps, vectorised over pairs and points (small loops over approaches and depths):

1. *Pairs.* `num_samples` anchor points are drawn at random (seeded). For each anchor i, every
   cloud point j is tested at once: the line d = (p_j - p_i) / |p_j - p_i| must lie inside the
   friction cone of both contacts, angle(d, -n_i) <= atan(mu) and angle(d, n_j) <= atan(mu)
   (outward normals: the pad at i pushes along -n_i, which must be near d; the pad at j pushes
   along -n_j, which must be near -d), and min_width <= |p_j - p_i| <= max_opening. One partner
   is drawn uniformly from the valid ones; anchors without one are dropped.
   Why the cloud and not ray casting on the mesh: the baseline then sees exactly the (noisy,
   possibly partial or estimated) oriented points the paper planner sees, so the comparison is
   fair; it works on raw clouds where no mesh exists; and it needs no ray engine (without embree,
   trimesh's pure-Python intersector is the slow step of a mesh sampler).
2. *Poses.* Closing axis x = d, width = |p_j - p_i|; `num_approaches` approach directions z evenly
   spaced about the axis (random phase per pair), y = z cross x. The hand starts centred on the
   pair's midpoint and, as GPD does, is pulled back along -z in `depth_steps` even steps until
   clear (at most finger_length / 2 - contact_tolerance, so the pair stays on the pads).
3. *Clearance* (`check_clearance`), GPD's test of the open hand, in the pose's frame: points in the
   palm box (|x| <= max_opening / 2 + thickness, |y| <= finger_width / 2,
   -finger_length / 2 - palm_clearance - palm_depth <= z < -finger_length / 2) or in an open
   finger (max_opening / 2 <= |x| <= max_opening / 2 + thickness, |y| <= finger_width / 2,
   |z| <= finger_length / 2) reject the depth. `check_sweep` (off by default; stricter than the
   classic sampler) also rejects it when the closing pads would first meet points outside the
   pair's slab (|x| > width / 2 + contact_tolerance). With `table_z`, a pose whose hand box reaches
   below the table is rejected too. The boxes are `planner/hand.py`'s, and the reasons its names
   (`REASONS`): "palm", "finger" (an open plate, or a closing pad meeting another surface first),
   "support" (below the table), as the paper planner writes them.
4. *Score* = antipodality, 1 - max(angle_i, angle_j) / atan(mu), in [0, 1]; best first.
   Contact area is a cheap estimate, not used for acceptance: the `contact_cell` cells of each
   pad's face holding a cloud point within `contact_tolerance` of the pad plane, times the cell
   area (it undercounts on sparse clouds).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from opgrasp.errors import OpgraspError
from opgrasp.planner.cloud import OrientedCloud, as_generator
from opgrasp.planner.grasps import GraspSet
from opgrasp.planner.gripper import Gripper
from opgrasp.planner.hand import REASONS, Reason, hand_boxes, pregrasp_opening

_CHUNK = 2 ** 21  # elements of an (anchors x points) or (poses x points) block: bounds memory


@dataclass(frozen=True)
class AntipodalConfig:
    """Tunables of the antipodal baseline; SI units."""

    num_samples: int = 500          # anchor points drawn (each yields at most one pair)
    friction_coef: float = 0.5      # mu; cone half-angle atan(mu) = 26.6 deg (Dex-Net's sampler default)
    num_approaches: int = 8         # approach directions per pair, evenly spaced about the axis
    min_width: float = 0.005        # m; closer pairs are one surface's neighbours, not two contacts
    check_clearance: bool = True    # reject poses whose palm or open fingers hit cloud points (GPD)
    check_sweep: bool = False       # also reject when closing pads meet points outside the pair first
    contact_tolerance: float = 0.005  # m; points this far outside the pair's slab do not block the pads
    contact_cell: float = 0.005     # m; pad grid for the contact-area estimate
    table_z: float | None = None    # m; reject poses whose hand box goes below this height (None: no table)
    max_grasps: int | None = None   # keep at most this many, best first (None: all)
    depth_steps: int = 4            # hand positions tried along -approach, from centred to pair-at-fingertip
    keep_rejected: bool = False     # also return clearance-rejected poses, accepted=False with a reason
    # Pre-grasp opening (issue 9), the paper planner's rule for a fair comparison: an accepted pose
    # approaches with its plates at width + this margin (at most the full opening) where the plates
    # at that opening clear the cloud as the open ones did (GPD's finger test), else fully open.
    # None: always fully open (classic GPD).
    pregrasp_margin: float | None = None

    def __post_init__(self):
        for name in ("num_samples", "num_approaches", "depth_steps"):
            if int(getattr(self, name)) != getattr(self, name) or getattr(self, name) < 1:
                raise OpgraspError(f"antipodal {name} must be an integer >= 1, got {getattr(self, name)}")
        if not self.friction_coef > 0:
            raise OpgraspError(f"friction coefficient must be > 0, got {self.friction_coef}")
        for name in ("min_width", "contact_tolerance", "contact_cell"):
            if not getattr(self, name) >= 0 or (name == "contact_cell" and self.contact_cell == 0):
                raise OpgraspError(f"antipodal {name} must be >= 0 (contact_cell > 0), got {getattr(self, name)}")
        if self.pregrasp_margin is not None and not self.pregrasp_margin >= 0:
            raise OpgraspError(f"pre-grasp margin must be >= 0 m (or None: fully open), got {self.pregrasp_margin}")
        if self.max_grasps is not None and self.max_grasps < 0:
            raise OpgraspError(f"max_grasps must be >= 0 or None, got {self.max_grasps}")




def sample_pairs(cloud: OrientedCloud, *, max_width: float, config: AntipodalConfig = AntipodalConfig(),
                 rng=0) -> tuple[np.ndarray, np.ndarray]:
    """Antipodal point pairs: (m, 2) int indices (anchor, partner) and (m,) antipodality in [0, 1].

    A pair is kept when its line lies in both friction cones and its length is in
    [min_width, max_width] (m). At most one pair per anchor; anchors without a partner are dropped.
    """
    rng = as_generator(rng)
    p, n = cloud.points, cloud.normals
    cos_cone = math.cos(math.atan(config.friction_coef))
    anchors = rng.choice(len(p), size=min(config.num_samples, len(p)), replace=False)
    partners = np.full(len(anchors), -1)
    quality = np.zeros(len(anchors))
    rows = max(1, _CHUNK // max(len(p), 1))
    for start in range(0, len(anchors), rows):          # blocks of anchors, all points at once
        a = anchors[start:start + rows]
        d = p[None, :, :] - p[a, None, :]                # (r, n, 3), anchor -> point
        dist = np.linalg.norm(d, axis=2)
        safe = np.where(dist > 0, dist, 1.0)
        cos_a = -np.einsum("rj,rnj->rn", n[a], d) / safe   # line vs -n_anchor
        cos_b = np.einsum("nj,rnj->rn", n, d) / safe       # line vs +n_partner
        valid = (dist >= max(config.min_width, 1e-9)) & (dist <= max_width) & \
                (cos_a >= cos_cone) & (cos_b >= cos_cone)
        keys = np.where(valid, rng.random(valid.shape), -1.0)   # uniform choice among the valid
        pick = np.argmax(keys, axis=1)
        found = valid[np.arange(len(a)), pick]
        worst = np.minimum(cos_a, cos_b)[np.arange(len(a)), pick]
        partners[start:start + rows] = np.where(found, pick, -1)
        angle = np.arccos(np.clip(worst, -1.0, 1.0))
        quality[start:start + rows] = np.clip(1.0 - angle / math.atan(config.friction_coef), 0.0, 1.0)
    keep = partners >= 0
    return np.column_stack([anchors[keep], partners[keep]]), quality[keep]




@dataclass(frozen=True)
class AntipodalGrasps:
    """The baseline's output: grasps and the cloud pairs they came from, row for row.

    grasps : GraspSet, best first; shapes "other"
    pairs : (k, 2) int, cloud indices of the pad at -x and the pad at +x (the pair's two contacts)
    depths : (k,) float, m, how far the hand was pulled back along -approach from the pair's midpoint
    """

    grasps: GraspSet
    pairs: np.ndarray
    depths: np.ndarray


def _frames(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closing axis x (a -> b) and two unit vectors u, v spanning its normal plane, each (m, 3)."""
    x = (b - a) / np.linalg.norm(b - a, axis=1, keepdims=True)
    ref = np.eye(3)[np.argmin(np.abs(x), axis=1)]       # the world axis least aligned with x
    u = ref - np.sum(ref * x, axis=1, keepdims=True) * x
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return x, u, np.cross(x, u)


def _clear_depths(cloud: OrientedCloud, centres, x, u, v, theta, widths, gripper: Gripper,
                  config: AntipodalConfig):
    """For every (pair, approach): chosen depth index (-1: none clear), Reason, pad areas (m^2).

    centres, x, u, v : (m, 3); theta : (m, a) rad; widths : (m,) m.
    """
    m, n_app = theta.shape
    hand = hand_boxes(gripper)
    half_open, hx, hy, hz = hand.plate_pos.lo[0], hand.plate_pos.hi[0], hand.plate_pos.hi[1], hand.plate_pos.hi[2]
    # GPD's palm test spans from the palm's back to the plates' back edge (the gap included).
    palm_lo, palm_hi = hand.palm.lo[2], hand.plate_pos.lo[2]
    shifts = np.linspace(0.0, max(hz - config.contact_tolerance, 0.0), config.depth_steps)
    cell = config.contact_cell
    ny, nz = max(1, math.ceil(2 * hy / cell)), max(1, math.ceil(2 * hz / cell))
    choice = np.full((m, n_app), -1)
    first_reason = np.zeros((m, n_app), np.int64)
    areas = np.zeros((m, n_app, 2))
    p = cloud.points
    rows = max(1, _CHUNK // max(len(p), 1))
    for start in range(0, m, rows):                      # blocks of pairs, all points at once
        sl = slice(start, start + rows)
        rel = p[None, :, :] - centres[sl, None, :]       # (r, n, 3)
        qa = np.einsum("rnj,rj->rn", rel, x[sl])         # along the closing axis: same for all approaches
        bu = np.einsum("rnj,rj->rn", rel, u[sl])
        bv = np.einsum("rnj,rj->rn", rel, v[sl])
        ax = np.abs(qa)
        in_x = ax <= hx
        finger_x = in_x & (ax >= half_open)
        outside_pair = in_x & (ax > widths[sl, None] / 2 + config.contact_tolerance)
        on_plane = np.abs(ax - widths[sl, None] / 2) <= config.contact_tolerance
        for j in range(n_app):
            c, s_ = np.cos(theta[sl, j])[:, None], np.sin(theta[sl, j])[:, None]
            qz = c * bu + s_ * bv                        # z = cos u + sin v
            qy = s_ * bu - c * bv                        # y = z x x = sin u - cos v
            slab = in_x & (np.abs(qy) <= hy)
            found = np.zeros(qz.shape[0], bool)
            for d, shift in enumerate(shifts):           # the hand pulled back by `shift`: z' = z + shift
                z = qz + shift
                here = np.zeros(qz.shape[0], np.int64)     # this depth's Reason, worst last
                if config.check_sweep:     # a closing pad meets another surface first: a plate hit
                    here[(slab & outside_pair & (np.abs(z) <= hz)).any(axis=1)] = Reason.FINGER
                if config.check_clearance:
                    here[(slab & finger_x & (np.abs(z) <= hz)).any(axis=1)] = Reason.FINGER
                    here[(slab & (z >= palm_lo) & (z < palm_hi)).any(axis=1)] = Reason.PALM
                take = ~found & (here == 0)
                choice[sl, j][take] = d
                reason = np.where(found | take, 0, here)
                found |= take
                if found.all():
                    break
            first_reason[sl, j] = reason
            # Contact area at the chosen depth: occupied pad cells near each pad plane.
            shift = shifts[np.maximum(choice[sl, j], 0)][:, None]
            z = qz + shift
            r_i, n_i = np.nonzero(slab & on_plane & (np.abs(z) <= hz))
            if len(r_i):
                side = (qa[r_i, n_i] > 0).astype(np.intp)
                iy = np.clip(((qy[r_i, n_i] + hy) / cell).astype(np.intp), 0, ny - 1)
                iz = np.clip(((z[r_i, n_i] + hz) / cell).astype(np.intp), 0, nz - 1)
                cells = np.unique(((r_i * 2 + side) * ny + iy) * nz + iz) // (ny * nz)
                areas[sl, j] = np.bincount(cells, minlength=2 * qz.shape[0]).reshape(-1, 2) * cell ** 2
    return choice, first_reason, areas, shifts


def pregrasp_openings(cloud: OrientedCloud, poses: np.ndarray, widths: np.ndarray, gripper: Gripper,
                      margin: float | None) -> np.ndarray:
    """(k,) m, each pose's plate separation on the way in: width + `margin` (at most the full
    opening) where both plates at that opening hold no cloud point (the finger box of
    `_clear_depths` at the narrower opening), else inf (fully open, as the pose was accepted).
    margin None: all inf."""
    out = np.full(len(poses), np.inf)
    if margin is None or not len(poses):
        return out
    opening = pregrasp_opening(widths, gripper, margin)
    hand = hand_boxes(gripper)
    t, hy, hz = gripper.finger_thickness, hand.plate_pos.hi[1], hand.plate_pos.hi[2]
    narrower = np.flatnonzero(opening < gripper.max_opening)
    rows = max(1, _CHUNK // max(len(cloud.points), 1))
    for start in range(0, len(narrower), rows):           # blocks of poses, all points at once
        k = narrower[start:start + rows]
        q = np.einsum("rji,rnj->rni", poses[k, :3, :3], cloud.points[None] - poses[k, None, :3, 3])
        ax, half = np.abs(q[..., 0]), opening[k, None] / 2
        hit = (ax >= half) & (ax <= half + t) & (np.abs(q[..., 1]) <= hy) & (np.abs(q[..., 2]) <= hz)
        clear = ~hit.any(axis=1)
        out[k[clear]] = opening[k[clear]]
    return out


def sample_antipodal(cloud: OrientedCloud, gripper: Gripper = Gripper(), *,
                     config: AntipodalConfig = AntipodalConfig(), seed=0) -> AntipodalGrasps:
    """Antipodal grasps on an oriented cloud with the pairs they came from; best first.

    cloud : outward unit normals, object frame; seed : int or numpy Generator (same seed, same grasps).
    Only clear poses (accepted=True) unless `config.keep_rejected`.
    """
    rng = as_generator(seed)
    pairs, quality = sample_pairs(cloud, max_width=gripper.max_opening, config=config, rng=rng)
    if len(pairs) == 0:
        return AntipodalGrasps(GraspSet.empty(), np.zeros((0, 2), int), np.zeros(0))
    a, b = cloud.points[pairs[:, 0]], cloud.points[pairs[:, 1]]
    x, u, v = _frames(a, b)
    n_app = config.num_approaches
    step = 2 * np.pi / n_app
    theta = rng.random(len(x))[:, None] * step + np.arange(n_app)[None, :] * step   # (m, a)
    centres = (a + b) / 2
    widths = np.linalg.norm(b - a, axis=1)
    choice, reasons, areas, shifts = _clear_depths(cloud, centres, x, u, v, theta, widths, gripper, config)
    z = np.cos(theta)[..., None] * u[:, None, :] + np.sin(theta)[..., None] * v[:, None, :]  # (m, a, 3)
    xx = np.broadcast_to(x[:, None, :], z.shape)
    depth = shifts[np.maximum(choice, 0)]                                                # (m, a) m
    poses = np.zeros((len(x), n_app, 4, 4))
    poses[..., :3, 0], poses[..., :3, 1], poses[..., :3, 2] = xx, np.cross(z, xx), z
    poses[..., :3, 3] = centres[:, None, :] - depth[..., None] * z
    poses[..., 3, 3] = 1.0
    poses, depth, reasons = poses.reshape(-1, 4, 4), depth.reshape(-1), reasons.reshape(-1)
    areas = areas.reshape(-1, 2)
    if config.table_z is not None:
        corners = np.einsum("kij,cj->kci", poses[:, :3, :3], hand_boxes(gripper).corners()) + poses[:, None, :3, 3]
        low = corners[..., 2].min(axis=1) < config.table_z
        reasons[low & (reasons == 0)] = Reason.SUPPORT
    accepted = reasons == 0
    reasons = np.array(REASONS, dtype=object)[reasons]
    keep = np.ones(len(poses), bool) if config.keep_rejected else accepted
    k = int(keep.sum())
    openings = np.full(len(poses), np.inf)
    openings[accepted] = pregrasp_openings(cloud, poses[accepted], np.repeat(widths, n_app)[accepted], gripper,
                                           config.pregrasp_margin)
    grasps = GraspSet(poses[keep], np.repeat(widths, n_app)[keep], areas[keep],
                      np.repeat(quality, n_app)[keep], np.full(k, "other", dtype=object),
                      accepted[keep], reasons[keep], openings[keep])
    # Best first: accepted before rejected, then antipodality, then the smaller pad's area.
    order = np.lexsort((-grasps.contact_area, -grasps.scores, ~grasps.accepted), axis=0)
    if config.max_grasps is not None:
        order = order[:config.max_grasps]
    return AntipodalGrasps(grasps.subset(order), np.repeat(pairs, n_app, axis=0)[keep][order], depth[keep][order])


def plan_antipodal(cloud: OrientedCloud, gripper: Gripper = Gripper(), *,
                   config: AntipodalConfig = AntipodalConfig(), seed=0) -> GraspSet:
    """The baseline's grasps alone (`sample_antipodal(...).grasps`), ready for the grasp file."""
    return sample_antipodal(cloud, gripper, config=config, seed=seed).grasps
