"""Run many grasp trials of one object: one compiled scene per worker process, reused per trial.

Workers are `spawn`-started processes (safe with MuJoCo and on every OS); each compiles the scene
once in its initializer and resets MjData between trials. Every trial starts from the same reset
state, so results do not depend on the number of workers or on scheduling; they are returned in
grasp order.

Workers never outlive their run (`worker_pool`): each watches its parent and exits when the
parent is gone (even after SIGKILL), ignores SIGINT (the parent decides), and the parent
terminates the pool on any exception, KeyboardInterrupt or SIGTERM (the CLI turns SIGTERM into
KeyboardInterrupt).
"""
from __future__ import annotations

import multiprocessing
import os
import signal
import threading
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import contextmanager

import numpy as np

from opgrasp.errors import OpgraspError
from opgrasp.planner.grasps import not_rigid

from .config import PROTOCOLS, PhysicsConfig, resolve
from .outcome import classify
from .scene import Scene, build_scene
from .trial import run_trial

_WORKER: dict = {}   # the worker process's own compiled scene (set by _init_worker, per process)
PARENT_POLL_S = 0.5  # how often a worker checks that its parent still lives


def _worker_start(parent: int, initializer, initargs) -> None:
    """Every pool worker's initializer: exit with the parent, leave Ctrl-C to it, then `initializer`."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)

    def watch():
        while os.getppid() == parent:
            time.sleep(PARENT_POLL_S)
        os._exit(1)
    threading.Thread(target=watch, daemon=True).start()
    if initializer is not None:
        initializer(*initargs)


def terminate_pool(pool: ProcessPoolExecutor) -> None:
    """Stop a pool now: cancel queued work and terminate its processes (running trials included)."""
    if hasattr(pool, "terminate_workers"):     # Python >= 3.14 says it publicly
        pool.terminate_workers()
        return
    procs = list((getattr(pool, "_processes", None) or {}).values())   # before 3.14: the private map
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        if proc.is_alive():
            proc.terminate()
    for proc in procs:
        proc.join(timeout=5)


@contextmanager
def worker_pool(workers: int, initializer=None, initargs=()):
    """A `spawn` ProcessPoolExecutor whose workers die with this process (see the module docstring)."""
    ctx = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_start,
                               initargs=(os.getpid(), initializer, tuple(initargs)))
    try:
        yield pool
    except BaseException:
        terminate_pool(pool)
        raise
    pool.shutdown(wait=True)


def unstable_result(detail: str) -> dict:
    """The results entry of a trial that could not run to the end."""
    return {"outcome": "unstable", "success": False, "lift_m": 0.0, "slip_m": 0.0,
            "slip_max_m": 0.0, "tilt_deg": 0.0, "sim_seconds": 0.0, "contacts": [0, 0],
            "contacts_end": [0, 0], "grip_width": None, "grip_width_end": None, "detail": detail}


def trial_result(scene: Scene, pose, opening=None) -> dict:
    """Run and classify one trial (pads `opening` m apart on the way in, None fully open); a MuJoCo
    failure inside the trial becomes `unstable`."""
    try:
        return classify(run_trial(scene, pose, opening=opening), scene.physics)
    except OpgraspError:
        raise
    except Exception as exc:  # mujoco raises plain errors (e.g. FatalError) on a broken state
        return unstable_result(f"MuJoCo error: {type(exc).__name__}: {exc}")


def _init_worker(obj, gripper, physics, protocol):
    _WORKER["scene"] = build_scene(obj, gripper, physics, protocol)


def _run_chunk(items):
    scene = _WORKER["scene"]
    return [(i, trial_result(scene, pose, opening)) for i, pose, opening in items]


def check_poses(poses: np.ndarray) -> None:
    """Refuse a batch with any non-rigid or non-finite pose before a trial runs."""
    bad = not_rigid(poses)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        raise OpgraspError(f"{int(bad.sum())} grasp poses are not rigid 4x4 transforms (first: index {first}); "
                           "re-plan or fix the grasp file")


def simulate(grasps, obj, gripper, physics: PhysicsConfig | None = None, protocol: str = "table",
             top: int | None = None, workers: int = 1, progress=None) -> list[dict]:
    """Simulate the first `top` grasps of `grasps` (a GraspSet, file order) on `obj`.

    Returns one dict per grasp in order, each with `index` (position in the GraspSet) and the
    fields of `outcome.classify`. `progress(n)` is called with the number of trials just finished
    (tqdm's `update`). A diverging trial is `unstable`; the batch goes on.
    """
    if protocol not in PROTOCOLS:
        raise OpgraspError(f"protocol '{protocol}' unknown; use one of {', '.join(PROTOCOLS)}")
    if top is not None and top < 1:
        raise OpgraspError(f"--top must be >= 1, got {top}")
    if int(workers) < 1:
        raise OpgraspError(f"--workers must be >= 1, got {workers}")
    physics = resolve(physics, gripper)
    poses = np.asarray(grasps.poses, dtype=float)[: top if top is not None else len(grasps)]
    n = len(poses)
    if n == 0:
        return []
    check_poses(poses)
    workers = min(int(workers), n)
    openings = getattr(grasps, "openings", None)      # the pre-grasp opening of each grasp (issue 9)
    openings = np.full(n, np.inf) if openings is None else np.asarray(openings, dtype=float)[:n]
    items = [(i, poses[i], float(openings[i])) for i in range(n)]
    results: list = [None] * n
    if workers == 1:
        scene = build_scene(obj, gripper, physics, protocol)
        for i, pose, opening in items:
            results[i] = trial_result(scene, pose, opening)
            if progress:
                progress(1)
    else:
        size = max(1, min(16, n // (workers * 4)))
        chunks = [items[k:k + size] for k in range(0, n, size)]
        with worker_pool(workers, _init_worker, (obj, gripper, physics, protocol)) as pool:
            futures = [pool.submit(_run_chunk, c) for c in chunks]
            for fut in as_completed(futures):
                done = fut.result()
                for i, res in done:
                    results[i] = res
                if progress:
                    progress(len(done))
    return [{"index": i, **res} for i, res in enumerate(results)]


# --------------------------------------------------------------- held-out evaluation (issue 9)
EVAL_NOISES = ("full", "pose")


def heldout_config(m: int, seed: int, base=None, noise: str = "full", friction: float = 1.0):
    """The ValidationConfig of M held-out perturbations: `base`'s distributions (None: the
    defaults), all M perturbed (nominal off), drawn from `seed`, which must differ from `base`'s
    seed (the validation's), so no held-out trial repeats a validation trial.
    noise "full": pose error, friction and mass as the validation draws them (a robustness score);
    "pose": the hand-pose error alone, at `friction` (the simulator's) and the object's own mass --
    executing the grasp file on the real object with the paper's hand-pose error. The pose draws are
    the same under both (one generator, drawn in the same order), so the two scores are paired."""
    import dataclasses

    from .validate import ValidationConfig
    if int(m) != m or m < 1:
        raise OpgraspError(f"--eval-perturbations must be an integer >= 1, got {m}")
    if noise not in EVAL_NOISES:
        raise OpgraspError(f"--eval-noise '{noise}' unknown; use one of {', '.join(EVAL_NOISES)}")
    if base is not None and int(seed) == int(base.seed):
        raise OpgraspError(f"--eval-seed {seed} is the validation's seed: the held-out draws would repeat "
                           "the validation's; pass another seed")
    config = dataclasses.replace(base or ValidationConfig(), trials=int(m), seed=int(seed), nominal="off")
    if noise == "pose":
        config = dataclasses.replace(config, friction_range=(float(friction),) * 2, mass_scale_range=(1.0, 1.0))
    return config


def perturbed_outcomes(scene, grasps, config) -> np.ndarray:
    """(len(grasps), N) outcome names: each grasp, at its pre-grasp opening, under the N
    perturbations of `config` (the same N draws for every grasp), as one `mujoco.rollout` batch on
    `scene` (`rollout.build_rollout_scene`)."""
    from .rollout import run_trials
    from .validate import draw_perturbations, perturbed_poses
    k, m = len(grasps), int(config.trials)
    if k == 0:
        return np.zeros((0, m), dtype="<U10")
    pert = draw_perturbations(config)
    flat = perturbed_poses(np.asarray(grasps.poses, float), pert).reshape(k * m, 4, 4)
    res = run_trials(scene, flat, friction=np.tile(pert.friction, k), mass_scale=np.tile(pert.mass_scale, k),
                     openings=np.repeat(np.asarray(grasps.openings, float), m), threads=config.threads,
                     early_stop=True)     # outcomes only: trials failed by the squeeze's end stop there
    return np.array([r["outcome"] for r in res]).reshape(k, m)


def heldout_lifted(scene, grasps, config) -> np.ndarray:
    """(len(grasps), M) bool: which of `perturbed_outcomes` lifted."""
    return perturbed_outcomes(scene, grasps, config) == "lifted"
