"""Watch one trial in MuJoCo's interactive viewer (needs a display)."""
from __future__ import annotations

import os
import sys
import time

import numpy as np

from opgrasp.errors import OpgraspError

from .config import PhysicsConfig
from .scene import build_scene


def has_display() -> bool:
    """True where a window can open (Linux: $DISPLAY or $WAYLAND_DISPLAY set)."""
    if sys.platform.startswith("linux"):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


def view_trial(obj, gripper, pose, *, physics: PhysicsConfig | None = None, protocol: str = "table",
               realtime: float = 1.0) -> dict:
    """Run one trial of `pose` (4x4, gripper -> object) in the passive viewer, then return its result.

    The trial runs exactly as in a batch; the viewer is synced after every recorded sample.
    """
    if not has_display():
        raise OpgraspError("no display found ($DISPLAY is unset): 'opgrasp view' needs a desktop "
                           "session; on a headless machine use 'opgrasp simulate' or 'opgrasp demo'")
    import mujoco.viewer

    from .outcome import classify
    from .trial import run_trial

    scene = build_scene(obj, gripper, physics, protocol)
    with mujoco.viewer.launch_passive(scene.model, scene.data) as viewer:
        start = time.perf_counter()

        def sync(sc):
            viewer.sync()
            lag = sc.data.time / realtime - (time.perf_counter() - start)
            if lag > 0:
                time.sleep(lag)

        rec = run_trial(scene, np.asarray(pose, dtype=float), on_sample=sync)
        while viewer.is_running():
            viewer.sync()
            time.sleep(0.05)
    return classify(rec, scene.physics)
