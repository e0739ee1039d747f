"""Watch one trial in MuJoCo's interactive viewer (needs a display).

The scene is the batch's own with the renderer's visual decoration (sky, checkered table);
`viewer_scene` builds it without opening a window, so it is tested on headless machines.
"""
from __future__ import annotations

import os
import sys
import time

import numpy as np

from opgrasp.errors import OpgraspError

from .config import PhysicsConfig
from .scene import Scene, build_scene


def has_display() -> bool:
    """True where a window can open (Linux: $DISPLAY or $WAYLAND_DISPLAY set)."""
    if sys.platform.startswith("linux"):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


def viewer_scene(obj, gripper, *, physics: PhysicsConfig | None = None, protocol: str = "table") -> Scene:
    """The compiled scene `view_trial` shows (no window is opened)."""
    from .render import decorate
    return build_scene(obj, gripper, physics, protocol, extend=decorate())


def view_trial(obj, gripper, pose, *, physics: PhysicsConfig | None = None, protocol: str = "table",
               realtime: float = 1.0, opening=None) -> dict:
    """Run one trial of `pose` (4x4, gripper -> object) in the passive viewer, then return its result.

    The trial runs exactly as in a batch; the viewer is synced after every recorded sample.
    """
    if not has_display():
        raise OpgraspError("no display found ($DISPLAY is unset): 'opgrasp view' needs a desktop "
                           "session; on a headless machine use 'opgrasp render FILE.grasps.json --index I "
                           "-o trial.gif'")
    if not realtime > 0:
        raise OpgraspError(f"realtime must be > 0 (1 = real time), got {realtime}")
    import mujoco.viewer

    from .outcome import classify
    from .trial import run_trial

    scene = viewer_scene(obj, gripper, physics=physics, protocol=protocol)
    with mujoco.viewer.launch_passive(scene.model, scene.data) as viewer:
        start = time.perf_counter()

        def sync(sc):
            viewer.sync()
            lag = sc.data.time / realtime - (time.perf_counter() - start)
            if lag > 0:
                time.sleep(lag)

        rec = run_trial(scene, np.asarray(pose, dtype=float), opening=opening, on_sample=sync)   # pre-grasp, m
        while viewer.is_running():
            viewer.sync()
            time.sleep(0.05)
    return classify(rec, scene.physics)
