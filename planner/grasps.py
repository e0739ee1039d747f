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
    openings : (k,) float, m, the plates' separation as the hand comes in (the pre-grasp opening,
        issue 9); inf = fully open, whatever the gripper's opening (the default, and what a grasp
        file without the field means)
    """

    poses: np.ndarray
    widths: np.ndarray
    contact_areas: np.ndarray
    scores: np.ndarray
    shapes: np.ndarray
    accepted: np.ndarray
    reasons: np.ndarray = field(default=None)
    openings: np.ndarray = field(default=None)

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
        openings = np.full(k, np.inf) if self.openings is None else self.openings
        object.__setattr__(self, "openings", np.asarray(openings, dtype=float).reshape(k))

    def __len__(self) -> int:
        return len(self.poses)

    def subset(self, index) -> "GraspSet":
        return GraspSet(self.poses[index], self.widths[index], self.contact_areas[index],
                        self.scores[index], self.shapes[index], self.accepted[index], self.reasons[index],
                        self.openings[index])

    @property
    def contact_area(self) -> np.ndarray:
        """(k,) m^2, the smaller of the two pads' areas (the criterion's quantity)."""
        return self.contact_areas.min(axis=1)

    @staticmethod
    def empty() -> "GraspSet":
        return GraspSet(np.zeros((0, 4, 4)), [], np.zeros((0, 2)), [], [], [])


def _file_mode(path: Path) -> int:
    """The mode a written file gets: an existing file's own, else what `open` gives (0o666 & ~umask)."""
    try:
        return path.stat().st_mode & 0o7777
    except FileNotFoundError:
        return 0o666 & ~_umask()


def _umask() -> int:
    """The process umask; read from /proc where it is (setting it to read it races with threads)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except OSError:
        pass
    umask = os.umask(0o022)
    os.umask(umask)
    return umask


def write_atomic(path: str | Path, fill) -> None:
    """`fill(tmp_path)` writes a temporary file beside `path`, which then replaces it in one rename.

    Never a half-written output; a failure removes the temporary file. The file's mode follows the
    umask (mkstemp's own 0600 would hide outputs from the user's group) or stays an existing file's.
    """
    path = Path(path)
    if path.is_dir():
        raise OpgraspError(f"{path} is a folder; give a file name to -o")
    if not path.parent.exists():
        raise OpgraspError(f"output folder {path.parent} does not exist; create it or choose another -o")
    mode = _file_mode(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        fill(tmp)
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_json_atomic(path: str | Path, data: dict) -> None:
    """Write JSON atomically (`write_atomic`); NaN is refused, so every file is strict JSON."""
    text = json.dumps(data, indent=1, allow_nan=False) + "\n"
    write_atomic(path, lambda tmp: Path(tmp).write_text(text))


def write_text_atomic(path: str | Path, text: str) -> None:
    write_atomic(path, lambda tmp: Path(tmp).write_text(text))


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
        if np.isfinite(grasps.openings[i]):     # absent: fully open
            row["opening"] = round(float(grasps.openings[i]), 9)
        rows.append(row)
    return rows


def grasps_from_list(rows: list[dict], max_opening: float | None = None) -> GraspSet:
    """The grasp file's `grasps` list as a GraspSet, validated (a bad row names its index).

    Every number finite; each pose a rigid 4x4 transform (rotation, bottom row 0 0 0 1); each
    width in [0, max_opening] when the gripper's opening is given; contact areas >= 0.
    """
    if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
        raise OpgraspError("'grasps' must be a list of grasp objects (pose, width, contact_area); re-plan")
    if not rows:
        return GraspSet.empty()
    try:
        areas = [r.get("contact_areas", [r["contact_area"]] * 2) for r in rows]
        grasps = GraspSet(poses=[r["pose"] for r in rows], widths=[r["width"] for r in rows],
                          contact_areas=areas, scores=[r.get("score", 0.0) for r in rows],
                          shapes=[r.get("shape", "other") for r in rows],
                          accepted=[r.get("accepted", True) for r in rows],
                          reasons=[r.get("reason", "") for r in rows],
                          openings=[r.get("opening", np.inf) for r in rows])
    except (KeyError, TypeError, ValueError) as exc:
        raise OpgraspError(f"grasp entry is malformed ({exc}); each needs pose (4x4), width, contact_area")
    check_grasps(grasps, max_opening)
    return grasps


def not_rigid(poses: np.ndarray) -> np.ndarray:
    """(n,) bool: which (n, 4, 4) poses are not finite rigid transforms (rotation + translation)."""
    poses = np.nan_to_num(np.asarray(poses, dtype=float), nan=np.inf)
    finite = np.isfinite(poses).all(axis=(1, 2))
    rot = np.where(finite[:, None, None], poses, 0.0)[:, :3, :3]
    ortho = np.abs(np.einsum("kji,kjl->kil", rot, rot) - np.eye(3)).max(axis=(1, 2)) > 1e-5
    bottom = np.abs(np.where(finite[:, None], poses[:, 3], 0.0) - [0, 0, 0, 1]).max(axis=1) > 1e-9
    return ~finite | ortho | (np.linalg.det(rot) < 0) | bottom


def check_grasps(grasps: GraspSet, max_opening: float | None = None) -> None:
    """Refuse non-finite numbers, non-rigid poses and widths outside [0, max_opening] (1 um slack)."""
    def refuse(bad, what):
        if bad.any():
            first = int(np.flatnonzero(bad)[0])
            raise OpgraspError(f"{int(bad.sum())} grasp(s) {what} (first: index {first}); re-plan or fix the grasp file")

    finite = (np.isfinite(grasps.poses).all(axis=(1, 2)) & np.isfinite(grasps.widths)
              & np.isfinite(grasps.contact_areas).all(axis=1) & np.isfinite(grasps.scores))
    refuse(~finite, "hold NaN or infinite numbers")
    refuse(not_rigid(grasps.poses), "have a pose that is not a rigid transform")
    refuse(grasps.widths < 0, "have a negative width")
    if max_opening is not None:
        refuse(grasps.widths > max_opening + 1e-6, f"are wider than the gripper's {max_opening * 1000:g} mm opening")
    refuse((grasps.contact_areas < 0).any(axis=1), "have a negative contact area")
    refuse(np.isnan(grasps.openings) | (grasps.openings < grasps.widths - 1e-6),
           "have a pre-grasp opening that is not a number or narrower than their width")
    if max_opening is not None:
        refuse(np.isfinite(grasps.openings) & (grasps.openings > max_opening + 1e-6),
               f"have a pre-grasp opening wider than the gripper's {max_opening * 1000:g} mm")


def grasp_file_dict(grasps: GraspSet, object_info: dict, gripper: dict, planner: dict, stats: dict,
                    support_plane=None) -> dict:
    """The grasp file's content (docs/design-notes.md): every writer of grasp files builds it here.

    support_plane : (nx, ny, nz, d) the grasps were planned for (the table), or None (free-floating);
        `simulate` picks its default protocol from it. Timings (`stats["seconds"]`) are left out,
        so a file's bytes depend only on its inputs and seed.
    """
    support = None if support_plane is None else {"plane": [round(float(v), 12) for v in support_plane]}
    return {"format": GRASPS_FORMAT, "units": "m", "object": object_info, "gripper": gripper,
            "planner": planner, "support": support, "grasps": grasps_to_list(grasps),
            "stats": {k: v for k, v in stats.items() if k != "seconds"}}


def write_grasp_file(path, *, grasps: GraspSet, object_info: dict, gripper: dict, planner: dict,
                     stats: dict, support_plane=None) -> dict:
    """Write a grasp file atomically; returns the written dict."""
    data = grasp_file_dict(grasps, object_info, gripper, planner, stats, support_plane)
    write_json_atomic(path, data)
    return data


def read_grasp_file(path) -> tuple[dict, GraspSet]:
    """Read and check a grasp file; returns (the whole dict, its grasps)."""
    path = Path(path)
    if not path.is_file():
        raise OpgraspError(f"grasp file not found: {path}; create one with 'opgrasp plan ... -o {path.name}'")
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:
        raise OpgraspError(f"{path} is not valid JSON ({exc}); re-create it with 'opgrasp plan'")
    fmt = data.get("format") if isinstance(data, dict) else None
    if fmt != GRASPS_FORMAT:
        raise OpgraspError(f"{path} has format {fmt!r}, this opgrasp reads {GRASPS_FORMAT!r}; "
                           "re-plan with this version or convert the file")
    for key in ("object", "gripper", "grasps"):
        if key not in data:
            raise OpgraspError(f"{path} lacks the required key '{key}'; re-create it with 'opgrasp plan'")
    support = data.get("support")
    if support is not None:
        plane = support.get("plane") if isinstance(support, dict) else None
        try:
            plane = np.asarray(plane, dtype=float).reshape(4)
        except (TypeError, ValueError):
            plane = np.full(4, np.nan)
        if not np.isfinite(plane).all() or abs(np.linalg.norm(plane[:3]) - 1) > 1e-6:
            raise OpgraspError(f"{path}: 'support' must be null or {{\"plane\": [nx, ny, nz, d]}} with a unit "
                               "normal; re-plan")
    opening = data["gripper"].get("max_opening") if isinstance(data["gripper"], dict) else None
    opening = float(opening) if isinstance(opening, (int, float)) and np.isfinite(opening) else None
    return data, grasps_from_list(data["grasps"], opening)
