"""The plate hand's geometry and the names of the reasons a hand pose is rejected: one home for
both, used by the search's clearance test, the antipodal baseline and the simulator's scene.

Gripper frame (DESIGN.md): +z approach, +x closing, origin midway between the pad faces. The hand
is three boxes: the palm behind the plates, as wide as the fully open hand whatever the opening
(it is rigid), and two plates whose inner faces sit at x = -/+ opening / 2: fully open, or a
pre-grasp opening (issue 9, `pregrasp_opening`). `grow` enlarges the boxes outward, backward and
at the palm's front by a margin, but not at the plates' inner faces, which touch the object.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from opgrasp.planner.gripper import Gripper


class Reason(enum.IntEnum):
    """Why a hand pose is rejected; 0 accepted. `REASONS[code]` is the name written into stats
    ("rejected") and grasp files (--keep-rejected)."""

    ACCEPTED = 0   # ""
    AREA = 1       # a pad touches less than the threshold area (the paper's criterion)
    WIDTH = 2      # the faces are farther apart than the opening
    PALM = 3       # the palm (or what comes behind it) would hit the object on the way in
    FINGER = 4     # an open plate would hit it on the way in, or while closing
    SUPPORT = 5    # the hand would cross the support plane (the table)
    CONE = 6       # the approach is outside the allowed cone
    HOLD = 7       # the pads' predicted hold on the object at its mass is too small (`min_hold_margin`)


REASONS = ("", "area", "width", "palm", "finger", "support", "cone", "hold")


@dataclass(frozen=True)
class Box:
    """Axis-aligned box of the gripper frame, m: corners lo, hi (3,) and centre, half extents (3,).

    Both pairs are computed from the gripper's dimensions directly, not from each other, so the
    planner's bounds and the simulator's boxes are bit for bit what each computed before.
    """

    lo: np.ndarray
    hi: np.ndarray
    center: np.ndarray
    half: np.ndarray


@dataclass(frozen=True)
class Hand:
    """palm, plate_neg (at -x), plate_pos (at +x); gripper frame, m."""

    palm: Box
    plate_neg: Box
    plate_pos: Box

    @property
    def boxes(self) -> tuple[Box, Box, Box]:
        return self.palm, self.plate_neg, self.plate_pos

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) of the box around all three."""
        return np.min([b.lo for b in self.boxes], axis=0), np.max([b.hi for b in self.boxes], axis=0)

    def corners(self) -> np.ndarray:
        """(8, 3) corners of `bounds()` (x slowest, z fastest): a convex hull's plane test needs no more."""
        lo, hi = self.bounds()
        return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


def pregrasp_opening(widths, gripper: Gripper, margin: float | None) -> np.ndarray:
    """(k,) m, the plate separation the hand approaches with: `widths` + `margin`, at most the
    full opening; margin None: fully open (the paper's hand)."""
    widths = np.asarray(widths, dtype=float)
    if margin is None:
        return np.full(widths.shape, float(gripper.max_opening))
    return np.minimum(float(gripper.max_opening), widths + float(margin))


def hand_boxes(gripper: Gripper, opening: float | None = None, grow: float = 0.0) -> Hand:
    """The hand's boxes with the plates `opening` apart (default: fully open), grown by `grow` m.
    The palm keeps the fully open hand's width at any opening."""
    half_open = (gripper.max_opening if opening is None else float(opening)) / 2
    t, w, l = gripper.finger_thickness, gripper.finger_width / 2, gripper.finger_length / 2
    outer = half_open + t + grow
    palm_outer = gripper.max_opening / 2 + t + grow
    palm_front = -(l + gripper.palm_clearance)
    palm = Box(lo=np.array([-palm_outer, -(w + grow), palm_front - gripper.palm_depth - grow]),
               hi=np.array([palm_outer, w + grow, palm_front + grow]),
               center=np.array([0.0, 0.0, -(l + gripper.palm_clearance + 0.5 * gripper.palm_depth)]),
               half=np.array([palm_outer, w + grow, 0.5 * gripper.palm_depth + grow]))
    plate_half = np.array([0.5 * (t + grow), w + grow, l + grow])
    plate_x = half_open + 0.5 * (t + grow)
    plate_pos = Box(lo=np.array([half_open, -(w + grow), -l - grow]), hi=np.array([outer, w + grow, l + grow]),
                    center=np.array([plate_x, 0.0, 0.0]), half=plate_half)
    plate_neg = Box(lo=np.array([-outer, -(w + grow), -l - grow]), hi=np.array([-half_open, w + grow, l + grow]),
                    center=np.array([-plate_x, 0.0, 0.0]), half=plate_half.copy())
    return Hand(palm=palm, plate_neg=plate_neg, plate_pos=plate_pos)


def hand_hull_corners(gripper: Gripper, openings=None) -> np.ndarray:
    """Points whose convex hull is the hand's, gripper frame, m: (8, 3), the corners of the fully
    open hand's `bounds()`, when `openings` is None; else (k, 24, 3), the palm's 8 corners and each
    plate's 8 at each of the k openings (m), for a plane test (the support) at a pre-grasp opening."""
    full = hand_boxes(gripper)
    if openings is None:
        return full.corners()
    openings = np.asarray(openings, dtype=float).reshape(-1)
    def box_corners(b):
        return np.array([[x, y, z] for x in (b.lo[0], b.hi[0]) for y in (b.lo[1], b.hi[1]) for z in (b.lo[2], b.hi[2])])
    closed = hand_boxes(gripper, opening=0.0)      # plates at x = 0 .. +/- t; shifted out by opening / 2
    plates = np.concatenate([box_corners(closed.plate_neg), box_corners(closed.plate_pos)])
    sign = np.repeat([-1.0, 1.0], 8)                # the -x plate's corners, then the +x plate's
    out = np.repeat(np.concatenate([box_corners(full.palm), plates])[None], len(openings), axis=0)
    out[:, 8:, 0] += sign[None, :] * openings[:, None] / 2
    return out
