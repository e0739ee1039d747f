"""Grasp candidates (`GraspSet`) and the grasp file `*.grasps.json` (format `opgrasp.grasps/1`)."""
from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from opgrasp.errors import OpgraspError

GRASPS_FORMAT = "opgrasp.grasps/1"


@dataclass(frozen=True)
class GraspSet:
    """Plate-grasp poses, best first.

    poses : (k, 4, 4) float, gripper frame -> object frame, m
    widths : (k,) float, m, pad separation at contact
    contact_areas : (k, 2) float, m^2, covered area of each pad (pad at -x, pad at +x)
    scores : (k,) float, ranking score in [0, 1] (higher is better)
    shapes : (k,) str, shape label of the grasped voxel (plane / cylinder / other)
    accepted : (k,) bool, passed the contact-area, width and clearance tests
    reasons : (k,) str, why a rejected pose was rejected ("" when accepted)
    """

    poses: np.ndarray
    widths: np.ndarray
    contact_areas: np.ndarray
    scores: np.ndarray
    shapes: np.ndarray
    accepted: np.ndarray
    reasons: np.ndarray = field(default=None)

    def __post_init__(self):
        k = len(self.poses)
        object.__setattr__(self, "poses", np.asarray(self.poses, dtype=float).reshape(k, 4, 4))
        object.__setattr__(self, "widths", np.asarray(self.widths, dtype=float).reshape(k))
        object.__setattr__(self, "contact_areas", np.asarray(self.contact_areas, dtype=float).reshape(k, 2))
        object.__setattr__(self, "scores", np.asarray(self.scores, dtype=float).reshape(k))
        object.__setattr__(self, "shapes", np.asarray(self.shapes, dtype=object).reshape(k))
        object.__setattr__(self, "accepted", np.asarray(self.accepted, dtype=bool).reshape(k))
        reasons = np.full(k, "", dtype=object) if self.reasons is None else self.reasons
        object.__setattr__(self, "reasons", np.asarray(reasons, dtype=object).reshape(k))

    def __len__(self) -> int:
        return len(self.poses)

    def subset(self, index) -> "GraspSet":
        return GraspSet(self.poses[index], self.widths[index], self.contact_areas[index],
                        self.scores[index], self.shapes[index], self.accepted[index], self.reasons[index])

    @property
    def contact_area(self) -> np.ndarray:
        """(k,) m^2, the smaller of the two pads' areas (the criterion's quantity)."""
        return self.contact_areas.min(axis=1)

    @staticmethod
    def empty() -> "GraspSet":
        return GraspSet(np.zeros((0, 4, 4)), [], np.zeros((0, 2)), [], [], [])


def write_json_atomic(path: str | Path, data: dict) -> None:
    """Write JSON to a temporary file beside `path`, then rename: never a half-written file."""
    path = Path(path)
    if path.is_dir():
        raise OpgraspError(f"{path} is a folder; give a file name to -o")
    if path.parent and not path.parent.exists():
        raise OpgraspError(f"output folder {path.parent} does not exist; create it or choose another -o")
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            json.dump(data, fh, indent=1, allow_nan=False)
            fh.write("\n")
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def grasps_to_list(grasps: GraspSet) -> list[dict]:
    rows = []
    for i in range(len(grasps)):
        row = {"pose": np.round(grasps.poses[i], 9).tolist(), "width": round(float(grasps.widths[i]), 9),
               "contact_area": round(float(grasps.contact_area[i]), 12),
               "contact_areas": np.round(grasps.contact_areas[i], 12).tolist(),
               "score": round(float(grasps.scores[i]), 9), "shape": str(grasps.shapes[i]),
               "accepted": bool(grasps.accepted[i])}
        if grasps.reasons[i]:
            row["reason"] = str(grasps.reasons[i])
        rows.append(row)
    return rows


def grasps_from_list(rows: list[dict]) -> GraspSet:
    if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
        raise OpgraspError("'grasps' must be a list of grasp objects (pose, width, contact_area); re-plan")
    if not rows:
        return GraspSet.empty()
    try:
        areas = [r.get("contact_areas", [r["contact_area"]] * 2) for r in rows]
        return GraspSet(poses=[r["pose"] for r in rows], widths=[r["width"] for r in rows],
                        contact_areas=areas, scores=[r.get("score", 0.0) for r in rows],
                        shapes=[r.get("shape", "other") for r in rows],
                        accepted=[r.get("accepted", True) for r in rows],
                        reasons=[r.get("reason", "") for r in rows])
    except (KeyError, TypeError, ValueError) as exc:
        raise OpgraspError(f"grasp entry is malformed ({exc}); each needs pose (4x4), width, contact_area")


def grasp_file_dict(grasps: GraspSet, object_info: dict, gripper: dict, planner: dict, stats: dict) -> dict:
    """The grasp file's content (DESIGN.md): every writer of grasp files builds it here."""
    return {"format": GRASPS_FORMAT, "units": "m", "object": object_info, "gripper": gripper,
            "planner": planner, "grasps": grasps_to_list(grasps), "stats": stats}


def write_grasp_file(path, *, grasps: GraspSet, object_info: dict, gripper: dict, planner: dict,
                     stats: dict) -> dict:
    """Write a grasp file atomically; returns the written dict."""
    data = grasp_file_dict(grasps, object_info, gripper, planner, stats)
    write_json_atomic(path, data)
    return data


def read_grasp_file(path) -> tuple[dict, GraspSet]:
    """Read and check a grasp file; returns (the whole dict, its grasps)."""
    path = Path(path)
    if not path.is_file():
        raise OpgraspError(f"grasp file not found: {path}; create one with 'opgrasp plan ... -o {path.name}'")
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise OpgraspError(f"{path} is not valid JSON ({exc}); re-create it with 'opgrasp plan'")
    fmt = data.get("format") if isinstance(data, dict) else None
    if fmt != GRASPS_FORMAT:
        raise OpgraspError(f"{path} has format {fmt!r}, this opgrasp reads {GRASPS_FORMAT!r}; "
                           "re-plan with this version or convert the file")
    for key in ("object", "gripper", "grasps"):
        if key not in data:
            raise OpgraspError(f"{path} lacks the required key '{key}'; re-create it with 'opgrasp plan'")
    return data, grasps_from_list(data["grasps"])
