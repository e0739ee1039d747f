"""The parallel-plate gripper's geometry, read from `assets/grippers/` (shared with the simulator)."""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, fields
from pathlib import Path

from opgrasp.errors import OpgraspError



def _asset_dir() -> Path:
    import opgrasp.assets
    return Path(opgrasp.assets.__file__).resolve().parent / "grippers"


@dataclass(frozen=True)
class Gripper:
    """Plate gripper in its own frame (+z approach, +x closing, origin between pads); metres."""

    name: str = "plate"
    max_opening: float = 0.10       # m, pad face to pad face
    finger_width: float = 0.025     # m, pad extent along y
    finger_length: float = 0.05     # m, pad extent along z
    finger_thickness: float = 0.008  # m, plate thickness along x
    palm_depth: float = 0.03        # m, palm extent along -z
    palm_clearance: float = 0.005   # m, gap between plate back edge and palm
    max_grip_force: float = 20.0    # N per plate
    finger_mass: float = 0.05       # kg
    palm_mass: float = 0.3          # kg

    def __post_init__(self):
        for f in fields(self):
            if f.name != "name" and not getattr(self, f.name) > 0:
                raise OpgraspError(f"gripper {self.name}: {f.name} must be > 0")

    @property
    def pad_area(self) -> float:
        """m^2, area of one plate's contact face."""
        return self.finger_width * self.finger_length

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def load_gripper(name_or_path: str = "plate") -> Gripper:
    """Read a gripper JSON by builtin name (`plate`) or path."""
    path = Path(name_or_path)
    if not path.suffix:
        path = _asset_dir() / f"{name_or_path}.json"
    if not path.is_file():
        known = sorted(p.stem for p in _asset_dir().glob("*.json"))
        raise OpgraspError(f"gripper '{name_or_path}' not found; use one of {known} or a JSON path")
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise OpgraspError(f"gripper file {path} is not readable JSON ({exc}); see assets/grippers/plate.json")
    if not isinstance(data, dict):
        raise OpgraspError(f"gripper file {path} must hold an object of dimensions; see assets/grippers/plate.json")
    return gripper_from_dict(data, origin=str(path))


def gripper_from_dict(data: dict, origin: str = "grasp file") -> Gripper:
    """A Gripper from a dict of its fields (unknown keys ignored, missing ones default)."""
    if not isinstance(data, dict):
        raise OpgraspError(f"{origin}: the gripper must be an object of dimensions; re-plan")
    known = {f.name: f for f in fields(Gripper)}
    kwargs = {k: v for k, v in data.items() if k in known}
    for k, v in kwargs.items():
        if k != "name" and (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)):
            raise OpgraspError(f"{origin}: gripper {k} must be a finite number of SI units, got {v!r}")
    return Gripper(**kwargs)
