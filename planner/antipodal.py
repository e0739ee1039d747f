"""The antipodal baseline (issue 5): GPD / Dex-Net-style sampling of point pairs inside friction cones.

Not the paper's method; the classic sampler it is compared with, on the same oriented points and
the same gripper. Steps, all vectorised over pairs and poses:

1. *Pairs.* `num_samples` anchor points are drawn at random (seeded). For each anchor i, every
   cloud point j is tested at once: the line d = (p_j - p_i) / |p_j - p_i| must lie inside the
   friction cone of both contacts, angle(d, -n_i) <= atan(mu) and angle(d, n_j) <= atan(mu)
   (outward normals: the pad at i pushes along -n_i, which must be near d; the pad at j pushes
   along -n_j, which must be near -d), and `min_width <= |p_j - p_i| <= max_opening`. One partner is drawn uniformly from the valid ones.
   Why the cloud and not ray casting on the mesh: the baseline then sees exactly the (noisy,
   possibly partial or estimated) oriented points the paper planner sees, so the comparison is
   fair, it works on raw clouds where no mesh exists, and it needs no ray engine (trimesh's
   pure-Python intersector, without embree, is the slow step of a mesh sampler).
2. *Poses.* Closing axis x = d, centre = the pair's midpoint, width = |p_j - p_i|; `num_approaches`
   approach directions z evenly spaced about the axis (random phase per pair), y = z cross x.
3. *Clearance* (`check_clearance`), GPD's test of the open hand: in each pose's frame, a pose is
   rejected when cloud points lie in the palm box (|x| <= max_opening / 2 + thickness,
   |y| <= finger_width / 2, -finger_length / 2 - palm_clearance - palm_depth <= z < -finger_length / 2)
   or in an open finger (max_opening / 2 <= |x| <= max_opening / 2 + thickness, |y| <= finger_width / 2,
   |z| <= finger_length / 2). `check_sweep` (off by default, stricter than the classic sampler) also
   rejects poses where the closing pads would meet points outside the pair's slab
   (|x| > width / 2 + contact_tolerance) before the pair. With `table_z`, a pose whose hand box
   reaches below the table is rejected too.
4. *Score* = antipodality, 1 - max(angle_i, angle_j) / atan(mu), in [0, 1]; best first.
   Contact area is a cheap estimate: the 5 mm cells (`contact_cell`) of each pad's face that hold
   a cloud point within `contact_tolerance` of the pad plane, times the cell area; it undercounts
   on sparse clouds and is not used for acceptance.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from opgrasp.errors import OpgraspError
from opgrasp.planner.cloud import OrientedCloud
from opgrasp.planner.grasps import GraspSet
from opgrasp.planner.gripper import Gripper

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
    keep_rejected: bool = False     # also return clearance-rejected poses, accepted=False with a reason

    def __post_init__(self):
        for name in ("num_samples", "num_approaches"):
            if int(getattr(self, name)) != getattr(self, name) or getattr(self, name) < 1:
                raise OpgraspError(f"antipodal {name} must be an integer >= 1, got {getattr(self, name)}")
        if not self.friction_coef > 0:
            raise OpgraspError(f"friction coefficient must be > 0, got {self.friction_coef}")
        for name in ("min_width", "contact_tolerance", "contact_cell"):
            if not getattr(self, name) >= 0 or (name == "contact_cell" and self.contact_cell == 0):
                raise OpgraspError(f"antipodal {name} must be >= 0 (contact_cell > 0), got {getattr(self, name)}")
        if self.max_grasps is not None and self.max_grasps < 0:
            raise OpgraspError(f"max_grasps must be >= 0 or None, got {self.max_grasps}")


def _rng(seed) -> np.random.Generator:
    return seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)


def sample_pairs(cloud: OrientedCloud, *, max_width: float, config: AntipodalConfig = AntipodalConfig(),
                 rng=0) -> tuple[np.ndarray, np.ndarray]:
    """Antipodal point pairs: (m, 2) int indices (anchor, partner) and (m,) antipodality in [0, 1].

    A pair is kept when its line lies in both friction cones and its length is in
    [min_width, max_width] (m). At most one pair per anchor; anchors without a partner are dropped.
    """
    rng = _rng(rng)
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


