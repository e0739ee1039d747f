"""Classify a recorded trial (`TrialRecord`) into an outcome, from the recorded state alone.

Outcomes, checked in this order:
- `unstable`: the simulation diverged (non-finite state, a MuJoCo warning, time not advancing).
- `collision`: before the close finished, the hand touched the table or the palm touched the
  object; or during the approach a hand contact pushed off the closing axis (a pad tip on the
  object); or the object was pushed more than `push_bound` before the pads started closing.
- `missed`: after closing (end of squeeze) a pad has no contact with the object.
- `dropped`: at the end, a pad has lost the object, or (table) the object's centre of mass rose
  less than `lift_fraction` x `lift_height`.
- `slipped`: held, but at the end the object moved more than `slip_bound` or turned more than
  `tilt_bound` relative to the hand, since the end of the squeeze.
- `lifted`: otherwise (table: picked up and held; float: held through every pull). Success.
"""
from __future__ import annotations

import math

import numpy as np

from .trial import APPROACH, CLOSE, HOLD, LIFT, PULL, SQUEEZE, TrialRecord

OUTCOMES = ("lifted", "dropped", "slipped", "missed", "collision", "unstable")


def _mats(quats: np.ndarray) -> np.ndarray:
    """(n, 4) [w x y z] unit quaternions -> (n, 3, 3) rotation matrices."""
    w, x, y, z = quats.T
    out = np.empty((len(quats), 3, 3))   # filled in place: judging runs beside the rollout threads
    out[:, 0, 0], out[:, 0, 1], out[:, 0, 2] = 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)
    out[:, 1, 0], out[:, 1, 1], out[:, 1, 2] = 2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)
    out[:, 2, 0], out[:, 2, 1], out[:, 2, 2] = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
    return out


def relative_motion(rec: TrialRecord, ref: int, rots: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Per-sample COM displacement (m) and rotation angle (rad) of the object in the hand frame,
    relative to sample `ref` (`rots`: the object's rotation matrices, if already computed)."""
    rots = _mats(rec.object_quat) if rots is None else rots
    com = rec.object_pos + rots @ rec.object_com
    rel_pos = (com - rec.hand_pos) @ rec.hand_rot          # hand frame
    rel_rot = np.einsum("ji,njk->nik", rec.hand_rot, rots)  # hand_rot^T @ R_obj
    slip = np.linalg.norm(rel_pos - rel_pos[ref], axis=1)
    delta = np.einsum("nij,kj->nik", rel_rot, rel_rot[ref])  # R_rel(t) @ R_rel(ref)^T
    cos = np.clip((np.trace(delta, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    return slip, np.arccos(cos)


def classify(rec: TrialRecord, physics) -> dict:
    """Outcome and measurements of one trial: the results-file entry (without `index`)."""
    p = physics
    n = len(rec.time)
    rots = _mats(rec.object_quat) if n else np.zeros((0, 3, 3))
    com_z = (rec.object_pos + rots @ rec.object_com)[:, 2] if n else np.zeros(0)
    squeezed = np.flatnonzero(rec.phase == SQUEEZE)
    if len(squeezed) == 0:
        squeezed = np.flatnonzero(rec.phase == CLOSE)
    ref = int(squeezed[-1]) if len(squeezed) else max(n - 1, 0)
    out = {"outcome": None, "success": False, "lift_m": 0.0, "slip_m": 0.0, "slip_max_m": 0.0,
           "tilt_deg": 0.0, "sim_seconds": round(rec.sim_seconds, 6),
           "contacts": [int(c) for c in rec.pad_contacts[ref]] if n else [0, 0],
           "contacts_end": [int(c) for c in rec.pad_contacts[-1]] if n else [0, 0],
           "grip_width": round(float(rec.max_opening - rec.pad_q[ref].sum()), 6) if n else None,
           "grip_width_end": round(float(rec.max_opening - rec.pad_q[-1].sum()), 6) if n else None,
           "detail": ""}
    if rec.diverged or n == 0:
        out.update(outcome="unstable", detail=rec.diverge_reason or "no samples",
                   grip_width=None, grip_width_end=None)
        return out
    out["lift_m"] = round(float(com_z[-1] - com_z[0]), 6)
    slip, tilt = relative_motion(rec, ref, rots)
    after = slice(ref, n)
    out["slip_m"] = round(float(slip[-1]), 6)
    out["slip_max_m"] = round(float(slip[after].max()), 6)
    out["tilt_deg"] = round(math.degrees(float(tilt[-1])), 4)

    before_close = rec.phase <= SQUEEZE    # phase ids are in protocol order (START, APPROACH, CLOSE, SQUEEZE, ...)
    approach = rec.phase <= APPROACH
    app_idx = np.flatnonzero(approach)
    pushed = 0.0
    if len(app_idx):
        com = rec.object_pos + rots @ rec.object_com
        pushed = float(np.linalg.norm(com[app_idx[-1]] - com[0]))
    if (rec.hand_table[before_close] > 0).any():
        out.update(outcome="collision", detail="hand touched the table before the close finished")
    elif (rec.palm_object[before_close] > 0).any():
        out.update(outcome="collision", detail="palm touched the object before the close finished")
    elif (rec.blocking[approach] > 0).any():
        out.update(outcome="collision", detail="hand pushed the object off the closing axis while approaching")
    elif pushed > p.push_bound:
        out.update(outcome="collision", detail=f"object pushed {pushed * 1000:.1f} mm before closing")
    elif min(out["contacts"]) == 0:
        out.update(outcome="missed", detail="a pad has no contact with the object after closing")
    elif min(out["contacts_end"]) == 0:
        out.update(outcome="dropped", detail="a pad lost the object")
    elif rec.protocol == "table" and out["lift_m"] < p.lift_fraction * rec.lift_height:
        out.update(outcome="dropped", detail="object did not rise with the hand")
    elif slip[-1] > p.slip_bound or tilt[-1] > p.tilt_bound:
        out.update(outcome="slipped", detail="object moved relative to the hand beyond the slip/tilt bound")
    else:
        out.update(outcome="lifted", success=True)
    return out


__all__ = ["OUTCOMES", "classify", "relative_motion", "LIFT", "HOLD", "PULL"]
