"""The parallel-plate gripper's geometry, read from `assets/grippers/` (shared with the simulator)."""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, fields, replace
from functools import lru_cache
from pathlib import Path

from opgrasp.errors import OpgraspError

OPTIONAL = ("pad_centre_z",)     # fields that may be None (absent from the asset)
# What a gripper file must give: without these a stray JSON would silently become the plate.
REQUIRED = ("max_opening", "finger_width", "finger_length", "finger_thickness")
# Plausible upper bounds (SI) for a hand a robot arm carries: the largest parallel grippers on
# the market open ~0.3 m and squeeze a few kN. A value past them is almost always millimetres
# or grams given as metres or kilograms, so it is refused rather than simulated.
LIMITS = {"length": 0.5, "max_grip_force": 5000.0, "mass": 20.0}


@lru_cache(maxsize=1)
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
    # m, pad centre along +z from the real hand's own base frame (Franka: panda_hand -> TCP);
    # None where the gripper has no published frame. Maps other tools' poses (ACRONYM) to ours.
    pad_centre_z: float | None = None

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in OPTIONAL:
                if value is not None and not value > 0:
                    raise OpgraspError(f"gripper {self.name}: {f.name} must be > 0 or absent")
            elif f.name != "name" and not value > 0:
                raise OpgraspError(f"gripper {self.name}: {f.name} must be > 0")
            if f.name != "name" and value is not None:
                kind = "mass" if f.name.endswith("mass") else f.name if f.name in LIMITS else "length"
                unit = {"mass": "kg", "max_grip_force": "N"}.get(kind, "m")
                if value > LIMITS[kind]:
                    raise OpgraspError(f"gripper {self.name}: {f.name} = {value:g} {unit} is above the plausible "
                                       f"{LIMITS[kind]:g} {unit}; give SI units (m, kg, N), not mm or g")

    @property
    def pad_area(self) -> float:
        """m^2, area of one plate's contact face."""
        return self.finger_width * self.finger_length

    def to_dict(self) -> dict:
        """Every field; an absent optional one (None) is left out, as in the asset."""
        return {f.name: getattr(self, f.name) for f in fields(self)
                if not (f.name in OPTIONAL and getattr(self, f.name) is None)}


def with_grip_force(gripper: Gripper, grip_force: float | None) -> Gripper:
    """`gripper` with `grip_force` (N per plate) as its max_grip_force; None: unchanged."""
    if grip_force is None:
        return gripper
    if not (math.isfinite(grip_force) and grip_force > 0):
        raise OpgraspError(f"--grip-force must be a finite number > 0 N, got {grip_force}")
    return replace(gripper, max_grip_force=float(grip_force))


def gripper_names() -> list[str]:
    """The builtin gripper assets (`plate`, `franka`, `robotiq-2f85`, ...)."""
    return sorted(p.stem for p in _asset_dir().glob("*.json"))


def load_gripper(name_or_path: str = "plate") -> Gripper:
    """Read a gripper JSON by builtin name (`plate`, `franka`, `robotiq-2f85`) or path."""
    path = Path(name_or_path)
    if not path.suffix:
        return _builtin_gripper(str(name_or_path))
    return _read_gripper(path)


@lru_cache(maxsize=None)
def _builtin_gripper(name: str) -> Gripper:
    """A builtin asset, read once per process (a Gripper is immutable)."""
    return _read_gripper(_asset_dir() / f"{name}.json", name)


def _read_gripper(path: Path, name_or_path=None) -> Gripper:
    name_or_path = path if name_or_path is None else name_or_path
    if not path.is_file():
        known = gripper_names()
        raise OpgraspError(f"gripper '{name_or_path}' not found; use one of {known} or a JSON path")
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise OpgraspError(f"gripper file {path} is not readable JSON ({exc}); see assets/grippers/plate.json")
    if not isinstance(data, dict):
        raise OpgraspError(f"gripper file {path} must hold an object of dimensions; see assets/grippers/plate.json")
    missing = [k for k in REQUIRED if k not in data]
    if missing:
        raise OpgraspError(f"gripper file {path} lacks {', '.join(missing)} (m); is it a gripper? "
                           f"see assets/grippers/plate.json")
    return gripper_from_dict({"name": path.stem, **data}, origin=str(path))


def gripper_from_dict(data: dict, origin: str = "grasp file") -> Gripper:
    """A Gripper from a dict of its fields (unknown keys ignored, missing ones default)."""
    if not isinstance(data, dict):
        raise OpgraspError(f"{origin}: the gripper must be an object of dimensions; re-plan")
    known = {f.name: f for f in fields(Gripper)}
    kwargs = {k: v for k, v in data.items() if k in known}
    for k, v in kwargs.items():
        if k in OPTIONAL and v is None:
            continue
        if k != "name" and (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)):
            raise OpgraspError(f"{origin}: gripper {k} must be a finite number of SI units, got {v!r}")
    return Gripper(**kwargs)
