"""The results file `*.results.json` (format `opgrasp.results/1`): simulate a grasp file, write it."""
from __future__ import annotations

import time
import warnings
from collections import Counter
from pathlib import Path

from opgrasp.errors import OpgraspError, OpgraspWarning
from opgrasp.paths import check_outputs
from opgrasp.planner.grasps import read_grasp_file, write_json_atomic
from opgrasp.planner.gripper import gripper_from_dict, with_grip_force
from opgrasp.planner.objects import resolve_object

from opgrasp.sim.batch import simulate
from opgrasp.sim.config import PhysicsConfig, physics_dict, resolve, with_sliding
from opgrasp.sim.outcome import OUTCOMES

RESULTS_FORMAT = "opgrasp.results/1"


def summarize(trials: list[dict]) -> dict:
    """success_rate and outcome counts of a list of trials."""
    counts = Counter(t["outcome"] for t in trials)
    rate = (counts["lifted"] / len(trials)) if trials else 0.0
    return {"success_rate": round(rate, 6), "outcomes": {k: counts.get(k, 0) for k in OUTCOMES}}


def results_dict(grasps_file: str, protocol: str, top, obj, gripper, physics: PhysicsConfig, trials: list[dict],
                 wall_seconds: float, workers: int) -> dict:
    """The results file's content (docs/design-notes.md); wall-clock numbers only under `timing`."""
    density = physics.density if physics.density is not None else obj.density
    return {"format": RESULTS_FORMAT, "grasps_file": grasps_file, "protocol": protocol, "top": top,
            "object": {**obj.to_dict(), "density": density, "mass": float(obj.mesh.volume * density)},
            "gripper": gripper.to_dict(), "physics": physics_dict(physics), "trials": trials,
            **summarize(trials),
            "timing": {"wall_seconds": round(wall_seconds, 3), "workers": int(workers),
                       "trials_per_second": round(len(trials) / wall_seconds, 2) if wall_seconds > 0 else None}}


def file_physics(grasp_file: dict) -> PhysicsConfig | None:
    """The default physics at the sliding friction the file's grasps were planned for (its
    planner's `friction`: `opgrasp plan --friction`, or a batch's `--friction` for either planner),
    or None where that is the default's."""
    mu = (grasp_file.get("planner") or {}).get("friction")
    base = PhysicsConfig()
    if mu is None or float(mu) == base.friction[0]:
        return None
    return with_sliding(base, mu)


def default_protocol(grasp_file: dict) -> str:
    """The rule for the table: `table` when the grasps were planned for a support, else `float`."""
    return "table" if grasp_file.get("support") else "float"


def simulate_file(grasps_path, *, protocol: str | None = None, top: int | None = None, workers: int = 1,
                  out_path=None, physics: PhysicsConfig | None = None, progress=None, obj=None,
                  grip_force: float | None = None) -> dict:
    """Simulate a grasp file's grasps and write the results file atomically (if `out_path`).

    protocol : None follows the file (`default_protocol`); `table` for grasps planned without a
        support warns (OpgraspWarning): such grasps may approach through the table.
    obj : the object to execute on (default: the file's `object.source`, by `resolve_object`).
    physics : None: the default physics at the friction the file was planned for (`file_physics`).
    grip_force : N per pad in place of the file's gripper's `max_grip_force` (the results file
        records the gripper it ran); None: the file's.
    Same inputs give an identical file except the wall-clock `timing` block.
    """
    if out_path is not None:
        check_outputs([grasps_path], [out_path])
    data, grasps = read_grasp_file(grasps_path)
    if len(grasps) == 0:
        raise OpgraspError(f"{grasps_path} holds no grasps to simulate; re-plan (e.g. a smaller --min-contact-area)")
    if protocol is None:
        protocol = default_protocol(data)
    elif protocol == "table" and not data.get("support"):
        warnings.warn(f"{grasps_path} was planned without a support plane; under the table protocol some "
                      "grasps may approach through the table (re-plan without --no-support)", OpgraspWarning)
    obj = resolve_object(data["object"] if obj is None else obj, base=Path(grasps_path).parent)
    if out_path is not None and Path(obj.source).is_file():     # the object's mesh is an input too
        check_outputs([obj.source], [out_path])
    gripper = with_grip_force(gripper_from_dict(data["gripper"]), grip_force)
    physics = resolve(physics or file_physics(data), gripper)
    if out_path is not None and not Path(out_path).parent.exists():
        raise OpgraspError(f"output folder {Path(out_path).parent} does not exist; create it or choose another -o")
    t0 = time.perf_counter()
    trials = simulate(grasps, obj, gripper, physics, protocol=protocol, top=top, workers=workers,
                      progress=progress)
    wall = time.perf_counter() - t0
    result = results_dict(str(grasps_path), protocol, top, obj, gripper, physics, trials, wall, workers)
    if out_path is not None:
        write_json_atomic(out_path, result)
    return result
