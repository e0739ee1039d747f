"""Many trials of one object as threaded C++ batches (`mujoco.batch`), no Python loop per step.

The same protocols as `trial.run_trial` (the per-step reference), written as open-loop control
sequences: every phase has a constant command, so a trial is a (nstep, ncontrol) array fixed in
advance. Trials of one object share one compiled scene; each trial gets a cheap copy of its model
(0.2 ms) because the hand orientation (`body_quat`), and under validation the friction and the
object's mass, are model parameters.

What `run_trial` reads from MjData after each chunk, rollout records per step: the state (qpos,
time) and contact sensors added to the scene here (pad/object, palm/object, hand/table counts;
the normals of hand/object contacts for the blocking test). Sensors are computed in the step's
forward pass, as `d.xpos` and `d.contact` are when `run_trial` samples them, so the recorded
samples are those of the reference at the same steps and `outcome.classify` judges them
unchanged. The hand and object poses that pass saw are the state one step earlier (the object's
free-joint qpos; the hand's slides turned by its fixed orientation), which rollout records too,
so they are read from there rather than from frame sensors (issue 12: the three frame sensors
cost 3 % of a mesh trial's CPU): validation builds its rollout scene without them
(`frame_sensors=False`); the Warp engine, which samples only after each chunk, reads them.

`float`: gravity is switched off while closing in the reference (`model.opt.gravity`), which no
rollout input can change per step; here gravity stays on and an applied force of +m g at the
object's centre of mass cancels it until the hold (the hand and pads are gravity-compensated, so
the object is the only body that feels it). Pulls are applied forces too (`xfrc_applied`).

Divergence: non-finite state or time that stops advancing marks a trial `unstable`, as in the
reference (a batch simulation whose MuJoCo warning counters rise stops stepping and repeats its
last state, so its time stops advancing).

Engine (issue 12, round 5): `mujoco.batch.Batch` instead of `mujoco.rollout`: the same steps (the
same states and sensors, bit for bit: bench_validate's `same_outcomes`), but a simulation's state
row keeps its warm start between calls, so a trial can be stepped in segments and the trials
whose outcome the first segment already fixes left out of the rest (`run_trials(early_stop=True)`,
what validation runs).
"""
from __future__ import annotations

import contextlib
import copy
import ctypes
import glob
import os
from dataclasses import dataclass

import mujoco
import numpy as np
from mujoco import batch as mj_batch

from .config import PhysicsConfig
from .outcome import classify
from .scene import GRAVITY, Scene, build_scene, set_pregrasp
from .trial import (APPROACH, CLOSE, HOLD, LIFT, PULL, SQUEEZE, START, TrialRecord, _quat_to_mat, perturb_model,
                    set_hand_orientation, settle)

_BLOCK_SLOTS = 8        # hand/object contact normals recorded per step (nearest first) for blocking
_FOUND = int(mujoco.mjtConDataField.mjCONDATA_FOUND)
_NORMAL = int(mujoco.mjtConDataField.mjCONDATA_NORMAL)
_MINDIST = 1            # contact sensor reduce="mindist"
_STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS
_ROW = mujoco.mjtState.mjSTATE_INTEGRATION   # a batch simulation's state row (warm start included)
# What a batch records per step: time and qpos (the state's first components, so its rows index as
# _STATE's do), and the sensors; the velocities and activations are never sampled.
_TIME_QPOS = int(mujoco.mjtState.mjSTATE_TIME) | int(mujoco.mjtState.mjSTATE_QPOS)
_RECORD = (_TIME_QPOS, "sensordata")
# Sensor layout (added in this order; each a slice of sensordata).
_SENSORS = (("pad_neg", 1), ("pad_pos", 1), ("palm", 1), ("hand_table", 1),
            ("block", _BLOCK_SLOTS * 4), ("hand_pos", 3), ("obj_pos", 3), ("obj_quat", 4))
_FRAMES = ("hand_pos", "obj_pos", "obj_quat")


def _add_sensors(spec: mujoco.MjSpec, frames: bool = True) -> None:
    obj, geom, body, sub = (mujoco.mjtObj.mjOBJ_BODY, mujoco.mjtObj.mjOBJ_GEOM, mujoco.mjtObj.mjOBJ_BODY,
                            mujoco.mjtObj.mjOBJ_XBODY)

    def contact(name, t1, n1, t2, n2, data, num=1, reduce=0):
        spec.add_sensor(name=f"rollout_{name}", type=mujoco.mjtSensor.mjSENS_CONTACT, objtype=t1, objname=n1,
                        reftype=t2, refname=n2, intprm=[data, reduce, num])
    # a pad is its body: the box and the contact points standing proud of its face (sim/scene.py)
    contact("pad_neg", body, "pad_neg", obj, "object", 1 << _FOUND)
    contact("pad_pos", body, "pad_pos", obj, "object", 1 << _FOUND)
    contact("palm", geom, "palm", obj, "object", 1 << _FOUND)
    contact("hand_table", sub, "hand", geom, "table", 1 << _FOUND)
    contact("block", sub, "hand", body, "object", (1 << _FOUND) | (1 << _NORMAL), _BLOCK_SLOTS, _MINDIST)
    if not frames:
        return
    xbody = mujoco.mjtObj.mjOBJ_XBODY   # the body frame (xpos, xquat), not its inertial frame
    for name, kind, target in (("hand_pos", mujoco.mjtSensor.mjSENS_FRAMEPOS, "hand"),
                               ("obj_pos", mujoco.mjtSensor.mjSENS_FRAMEPOS, "object"),
                               ("obj_quat", mujoco.mjtSensor.mjSENS_FRAMEQUAT, "object")):
        spec.add_sensor(name=f"rollout_{name}", type=kind, objtype=xbody, objname=target)


def _periodic(scene: Scene) -> None:
    """Sensors computed every P steps, P the largest step count dividing every sample's (5 with the
    defaults: samples every 5 steps up to the squeeze's end, every 25 after), at the steps whose
    forward pass a sample reads, instead of every step (issue 12: the contact sensors were 3 % of
    a validation's CPU samples, perf). MuJoCo's sensor `interval` (period, phase): phase -1.5 steps
    puts the computations at steps P, 2P, ... (time (kP - 1) dt) with half a step of margin for
    the accumulated time's rounding (phase -1 step missed the last samples of a trial by one step).
    The START sample, due at no step, is computed with the period lifted (`_initial`)."""
    p = scene.physics
    ends = [e for e, _ in _schedule(scene, np.eye(3), scene.protocol == "table", scene.object_mass)[3]]
    period = int(np.gcd.reduce(ends))
    if period >= 2:
        scene.model.sensor_interval[:] = [period * p.timestep, -1.5 * p.timestep]


def _strip_table_sensor(spec: mujoco.MjSpec) -> None:
    """Without a table (float) the hand/table sensor has nothing to match: drop it."""
    for s in list(spec.sensors):
        if s.name == "rollout_hand_table":
            spec.delete(s)


def build_rollout_scene(obj, gripper, physics: PhysicsConfig | None = None, protocol: str = "table",
                        frame_sensors: bool = True, sample_sensors: bool = False) -> Scene:
    """`build_scene` plus the sensors a rollout records (the dynamics are the same model's);
    `frame_sensors`: also the hand and object poses as sensors, which the Warp engine reads and
    `run_trials` does not need (validation builds its rollout scene without them);
    `sample_sensors`: the sensors computed only at the steps `run_trials` samples (`_periodic`;
    validation's rollout scenes, not the Warp engine's)."""
    def extend(spec):
        _add_sensors(spec, frame_sensors)
        if protocol != "table":
            _strip_table_sensor(spec)
        if sample_sensors:
            for sensor in spec.sensors:
                sensor.nsample = 1       # a periodic sensor needs a history slot (MuJoCo's `interval`)
    scene = build_scene(obj, gripper, physics, protocol, extend=extend)
    if sample_sensors:
        _periodic(scene)
    m = scene.model
    slices, adr = {}, 0
    for name, dim in _SENSORS:
        if (protocol != "table" and name == "hand_table") or (not frame_sensors and name in _FRAMES):
            continue
        sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, f"rollout_{name}")
        adr = int(m.sensor_adr[sid])
        slices[name] = slice(adr, adr + int(m.sensor_dim[sid]))
    scene.extra["rollout_sensors"] = slices
    return scene


def _schedule(scene: Scene, hand_rot: np.ndarray, table: bool, mass: float):
    """Phase ids per step (nstep,), controls (nstep, nu), object applied force (nstep, 3) or None,
    and the per-phase chunk size, mirroring `run_trial`'s phases and commands."""
    p, m = scene.physics, scene.model
    n_app, n_close, n_squeeze = p.steps(p.approach_distance / p.approach_speed), p.steps(p.close_time), \
        p.steps(p.squeeze_time)
    grip = scene.pad_close_target / p.close_time
    hand, pad = scene.hand_act, scene.pad_act
    phases = []     # (phase, steps, hand ctrl (3,), grip ctrl, object force (3,))
    zero = np.zeros(3)
    up = np.array([0.0, 0.0, -mass * GRAVITY[2]]) if not table else zero   # cancels gravity (float)
    if n_app:
        phases.append((APPROACH, n_app, np.array([0.0, 0.0, p.approach_distance / (n_app * p.timestep)]), 0.0, up))
    phases += [(CLOSE, n_close, zero, grip, up), (SQUEEZE, n_squeeze, zero, grip, up)]
    if table:
        n_lift = p.steps(p.lift_height / p.lift_speed)
        phases += [(LIFT, n_lift, hand_rot.T @ np.array([0.0, 0.0, p.lift_height / (n_lift * p.timestep)]), grip, zero),
                   (HOLD, p.steps(p.hold_time), zero, grip, zero)]
    else:
        weight = mass * abs(GRAVITY[2])
        phases.append((HOLD, p.steps(p.float_hold_time), zero, grip, zero))
        for direction in p.pull_directions:
            dvec = np.asarray(direction, dtype=float)
            phases.append((PULL, p.steps(p.pull_time), zero, grip, p.pull_factor * weight * dvec / np.linalg.norm(dvec)))
    nstep = sum(ph[1] for ph in phases)
    phase = np.empty(nstep, dtype=np.int8)
    ctrl = np.zeros((nstep, m.nu))
    force = np.zeros((nstep, 3))
    sample_ends, k = [], 0
    for pid, steps, hctrl, gctrl, f in phases:
        phase[k:k + steps] = pid
        ctrl[k:k + steps, hand] = hctrl
        ctrl[k:k + steps, pad] = gctrl
        force[k:k + steps] = f
        chunk = p.record_every if pid <= SQUEEZE else p.record_every_held
        ends = np.arange(k + chunk, k + steps, chunk).tolist() + [k + steps]
        sample_ends += [(e, pid) for e in ends]
        k += steps
    return phase, ctrl, (None if table else force), sample_ends


def _initial(scene: Scene, model, data, pose, obj_q, opening=None):
    """Initial full-physics state and the START sample (after mj_forward), as `run_trial` sets them."""
    p = scene.physics
    rot = pose[:3, :3]
    obj_rot = _quat_to_mat(obj_q[3:])
    hand_rot = obj_rot @ rot
    grasp_world = obj_q[:3] + obj_rot @ pose[:3, 3]
    n_app = p.steps(p.approach_distance / p.approach_speed)
    q_grasp = hand_rot.T @ grasp_world
    q_start = q_grasp - np.array([0.0, 0.0, p.approach_distance if n_app else 0.0])
    mujoco.mj_resetData(model, data)
    data.qpos[scene.hand_qpos] = q_start
    data.act[model.actuator_actadr[scene.hand_act]] = q_start
    data.qpos[scene.object_qpos:scene.object_qpos + 7] = obj_q
    set_pregrasp(scene, model, data, opening)
    period = model.sensor_interval[:, 0].copy()
    model.sensor_interval[:, 0] = 0.0     # the START sample reads every sensor (`_periodic`)
    mujoco.mj_forward(model, data)
    model.sensor_interval[:, 0] = period
    state = np.empty(mujoco.mj_stateSize(model, _STATE))
    mujoco.mj_getState(model, data, state, _STATE)
    data.qacc_warmstart[:] = 0.0              # as mujoco.rollout's zero initial_warmstart
    row = np.empty(mujoco.mj_stateSize(model, _ROW))
    mujoco.mj_getState(model, data, row, _ROW)
    return hand_rot, state, data.sensordata.copy(), row


def _record(scene: Scene, parts, start_sens, start_state, sample_ends, hand_rot, mass_com,
            table: bool) -> TrialRecord:
    """A `TrialRecord` from one trial's per-step state and sensor rows (`parts`, see `_gather`),
    sampled at the steps where `run_trial` samples."""
    idx = np.array([e - 1 for e, _ in sample_ends])
    phase = np.concatenate([[START], [ph for _, ph in sample_ends]]).astype(np.int8)
    nq = scene.model.nq
    states, sens = _gather(parts, idx)
    st = np.vstack([start_state[None, :states.shape[1]], states])   # time and qpos lead both
    se = np.vstack([start_sens[None], sens])
    # the poses the sample's forward pass saw: the state one step before it (the START sample's own)
    seen = np.vstack([start_state[None, 1:1 + nq], _gather(parts, np.maximum(idx - 1, 0), sens=False)[0][:, 1:1 + nq]])
    seen[1:][idx < 1] = start_state[1:1 + nq]
    frames = poses_from_qpos(scene, seen, hand_rot)
    return record_from_samples(scene, st[:, 0], st[:, 1:1 + nq], se, phase, hand_rot, mass_com, table, frames)


def poses_from_qpos(scene: Scene, qpos: np.ndarray, hand_rot: np.ndarray):
    """Hand position (n, 3), object position (n, 3) and unit quaternion (n, 4), world, from qpos
    (n, nq), as MuJoCo's kinematics gives them (xpos, xquat): the hand body sits at the origin
    turned by `hand_rot` and moves along its own axes; the object's free joint is its pose."""
    o = scene.object_qpos
    quat = qpos[:, o + 3:o + 7]
    return (qpos[:, scene.hand_qpos] @ hand_rot.T, np.array(qpos[:, o:o + 3]),
            quat / np.linalg.norm(quat, axis=1, keepdims=True))


def record_from_samples(scene: Scene, time, qpos, se, phase, hand_rot, mass_com, table: bool,
                        frames=None) -> TrialRecord:
    """A `TrialRecord` from sampled time (n,), qpos (n, nq), sensordata (n, nsensordata) and
    phase (n,) arrays (first row: the START sample), and the hand position, object position and
    quaternion `frames` ((n, 3), (n, 3), (n, 4)) the samples saw, or None: from the frame
    sensors (`build_rollout_scene(..., frame_sensors=True)`). Shared by the rollout and the Warp
    engines."""
    p, sl = scene.physics, scene.extra["rollout_sensors"]
    if frames is None:
        frames = (se[:, sl["hand_pos"]], se[:, sl["obj_pos"]], se[:, sl["obj_quat"]])
    bad = ~np.isfinite(qpos).all(axis=1) | ~np.isfinite(se).all(axis=1) | ~np.isfinite(time)
    stalled = np.flatnonzero(np.diff(time) <= 0)
    diverged, reason, n = False, "", len(time)
    if bad.any():
        n, diverged, reason = int(np.argmax(bad)), True, "non-finite state"
    if len(stalled) and stalled[0] + 1 < n:
        n, diverged, reason = int(stalled[0]) + 2, True, "time did not advance (reset?)"
    block = se[:n, sl["block"]].reshape(n, _BLOCK_SLOTS, 4)
    found = block[:, 0, 0].astype(np.int64)
    normals = block[:, :, 1:]
    slots = np.arange(_BLOCK_SLOTS)[None, :] < np.minimum(found, _BLOCK_SLOTS)[:, None]
    off_axis = np.abs(normals @ hand_rot[:, 0]) < p.blocking_axis_cos
    blocking = np.where(phase[:n] <= APPROACH, np.count_nonzero(slots & off_axis, axis=1), 0)
    count = (lambda name: np.rint(se[:n, sl[name]][:, 0]).astype(np.int32))
    return TrialRecord(
        protocol=scene.protocol, time=np.array(time[:n], dtype=float), phase=np.asarray(phase[:n], dtype=np.int8),
        hand_pos=np.array(frames[0][:n], dtype=float), object_pos=np.array(frames[1][:n], dtype=float),
        object_quat=np.array(frames[2][:n], dtype=float),
        pad_q=np.array(qpos[:n, scene.pad_qpos], dtype=float),
        pad_contacts=np.column_stack([count("pad_neg"), count("pad_pos")]),
        palm_object=count("palm"), hand_table=count("hand_table") if table else np.zeros(n, dtype=np.int32),
        blocking=blocking.astype(np.int32), hand_rot=hand_rot, object_com=mass_com,
        max_opening=float(scene.gripper.max_opening), lift_height=float(p.lift_height), diverged=diverged,
        diverge_reason=reason, sim_seconds=float(time[n - 1]) if n else 0.0)


@dataclass
class PreparedTrial:
    """One trial as open-loop inputs: its own model copy, initial state and START sensors, the
    hand orientation, per-step controls (nstep, nu) and object force (nstep, 3) or None (table),
    and the (step count, phase) of every sample `run_trial` would take."""

    model: mujoco.MjModel
    state0: np.ndarray
    sens0: np.ndarray
    hand_rot: np.ndarray
    ctrl: np.ndarray
    force: np.ndarray | None
    sample_ends: list
    row0: np.ndarray            # the initial state as a batch row (mjSTATE_INTEGRATION, zero warm start)


def prepare_trial(scene: Scene, pose, friction, mass_scale: float, data, obj_q, opening=None,
                  model=None) -> PreparedTrial:
    """opening : m, the pads' pre-grasp separation (None: fully open). model : a copy of the scene's
    model to reuse (a finished trial's: what a trial changes in it, the hand orientation, friction
    and mass, is set afresh here, and mj_setConst recomputes what follows from them); None: a new
    copy (0.5 ms, half of preparing a trial)."""
    model = copy.copy(scene.model) if model is None else model
    perturb_model(scene, model, friction, mass_scale)
    hand_rot, state0, sens0, row0 = _initial_with(scene, model, data, pose, obj_q, opening)
    _, ctrl, force, ends = _schedule(scene, hand_rot, scene.protocol == "table", scene.object_mass * mass_scale)
    return PreparedTrial(model, state0, sens0, hand_rot, ctrl, force, ends, row0)


def start_pose(scene: Scene):
    """The object's starting qpos (7,): settled on the table, or at the origin (float); None when
    it diverged while settling."""
    return settle(scene) if scene.protocol == "table" else np.array([0, 0, 0, 1, 0, 0, 0], dtype=float)


def run_trials(scene: Scene, poses, *, friction=None, mass_scale=None, openings=None, threads: int = 1,
               batch: int = 32, progress=None, early_stop: bool = False) -> list[dict]:
    """Execute and classify trials of `poses` ((n, 4, 4), gripper -> object) in a rollout scene
    (`build_rollout_scene`); `friction` (n,) sliding coefficients or None (the physics default),
    `mass_scale` (n,) factors on the object's mass or None, `openings` (n,) m pre-grasp pad
    separations or None (fully open). Returns `classify` dicts in order.

    `early_stop`: a trial whose outcome is already fixed at the end of the squeeze (`collision`,
    `missed`, or `unstable` by then: `classify` checks them on samples up to there, before any
    later outcome) is not stepped further (`_stops`); its dict is classified on the samples it
    has, so the outcome is the full run's, and its measurements (lift, slip, sim_seconds) are
    those at the stop. The one exception: a trial fixed as a collision or miss that would have
    diverged later reads as that, not `unstable`. The other trials run on unchanged, step for
    step (the batch's state rows carry the warm start: tests/test_rollout.py)."""
    poses = np.asarray(poses, dtype=float).reshape(-1, 4, 4)
    n = len(poses)
    openings = [None] * n if openings is None else np.asarray(openings, dtype=float).reshape(n)
    friction = [None] * n if friction is None else np.asarray(friction, dtype=float)
    mass_scale = np.ones(n) if mass_scale is None else np.asarray(mass_scale, dtype=float)
    table = scene.protocol == "table"
    obj_q = start_pose(scene)
    if obj_q is None:
        from .batch import unstable_result
        return [unstable_result("object diverged while settling on the table") for _ in range(n)]
    threads = max(1, int(threads))
    scratch = mujoco.MjData(scene.model)       # for preparing trials while a batch runs
    spec = int(mujoco.mjtState.mjSTATE_CTRL) | (0 if table else int(mujoco.mjtState.mjSTATE_XFRC_APPLIED))
    phase = _schedule(scene, np.eye(3), table, scene.object_mass)[0]
    cuts = [0, len(phase)]
    if early_stop:
        cuts.insert(1, int(np.flatnonzero(phase <= SQUEEZE)[-1]) + 1)
    bounds = _batches(n, batch)
    # Issue 12: one batch in flight while the next is prepared, so two slots of model copies and
    # output arrays serve every batch (fresh 20 MB outputs per batch were paid in page faults).
    slots = [_Slot(scene, max(hi - lo for lo, hi in bounds), threads, cuts)
             for _ in range(1 if threads == 1 else 2)]

    def prepare(lo, hi, slot):
        trials = [prepare_trial(scene, poses[i], friction[i], float(mass_scale[i]), scratch, obj_q, openings[i],
                                slot.models[j]) for j, i in enumerate(range(lo, hi))]
        control = np.array([tr.ctrl if tr.force is None else _with_force(scene, tr.ctrl, tr.force) for tr in trials])
        slot.load(trials)
        return trials, control

    def execute(slot, trials, control):
        stop = (lambda alive, seg: _stops(scene, trials, alive, seg, cuts[1], table)) if early_stop else None
        return slot.run(len(trials), control, spec, stop)

    def judge(trials, result):
        segments, early = result
        for j, tr in enumerate(trials):
            if j in early:
                out.append(early[j])
                continue
            parts = [(a, seg[0][_position(alive, j)], seg[1][_position(alive, j)]) for a, alive, seg in segments]
            rec = _record(scene, parts, tr.sens0, tr.state0, tr.sample_ends, tr.hand_rot,
                          scene.object_com.copy(), table)
            out.append(classify(rec, scene.physics))
        if progress:
            progress(len(trials))

    out: list[dict] = []
    with profiler_off():
        if threads == 1:     # one core: everything in this thread
            for lo, hi in bounds:
                trials, control = prepare(lo, hi, slots[0])
                judge(trials, execute(slots[0], trials, control))
        else:
            _pipelined(bounds, slots, prepare, execute, judge)
    return out


def _pipelined(bounds, slots, prepare, execute, judge) -> None:
    """Several threads: the batch steps one batch on its threads, the runner's among them (GIL
    released), while this thread prepares the next and judges the previous."""
    from concurrent.futures import ThreadPoolExecutor
    with ThreadPoolExecutor(1) as runner:
        prev = None
        for b, (lo, hi) in enumerate(bounds):
            slot = slots[b % 2]               # the slot the batch before the previous one has left
            trials, control = prepare(lo, hi, slot)
            if prev is not None:
                result = prev[1].result()
            running = (trials, runner.submit(execute, slot, trials, control))
            if prev is not None:
                judge(prev[0], result)
            prev = running
        judge(prev[0], prev[1].result())


@contextlib.contextmanager
def profiler_off():
    """MuJoCo's built-in profiler (mjData.timer) off while trials step, then as it was. `import
    mujoco` installs a native `mjcb_time`, which `mujoco.set_mjcb_time(None)` leaves in place
    (mujoco 4.1.0), so every step reads the clock for each of its stage timers; nothing here
    reads them (issue 12: clock_gettime was 4.6 % of a 2-thread cylinder validation's CPU
    samples, perf). Physics never reads the timers. A process-wide pointer: two threads running
    trials at once may leave the profiler off (timings only)."""
    ptr = None
    for name in ("libmujoco.so*", "libmujoco*.dylib", "mujoco.dll"):
        found = sorted(glob.glob(os.path.join(os.path.dirname(mujoco.__file__), name)))
        if found:
            try:
                ptr = ctypes.c_void_p.in_dll(ctypes.CDLL(found[0]), "mjcb_time")
            except (OSError, ValueError):
                ptr = None
            break
    old = ptr.value if ptr is not None else None
    if ptr is not None:
        ptr.value = None
    try:
        yield
    finally:
        if ptr is not None:
            ptr.value = old


def _position(alive: np.ndarray, j: int) -> int | None:
    """Where trial j sits among a segment's simulations `alive` (sorted), or None."""
    p = int(np.searchsorted(alive, j))
    return p if p < len(alive) and alive[p] == j else None


def _gather(parts, idx: np.ndarray, sens: bool = True):
    """One trial's state rows (and sensor rows, or None) at global steps `idx` (non-decreasing),
    from the segments it ran: `parts` = [(first step, state rows, sensor rows)]."""
    st = np.empty((len(idx), parts[0][1].shape[1]))
    se = np.empty((len(idx), parts[0][2].shape[1])) if sens else None
    for a, states, sensors in parts:
        lo, hi = np.searchsorted(idx, (a, a + len(states)))
        st[lo:hi] = states[idx[lo:hi] - a]
        if sens:
            se[lo:hi] = sensors[idx[lo:hi] - a]
    return st, se


def _stops(scene: Scene, trials, alive: np.ndarray, seg, cut: int, table: bool) -> dict:
    """{batch position: classify dict} of the trials among `alive` whose outcome is fixed after
    segment one (steps [0, cut): approach, close, squeeze): unstable, collision or missed, which
    `classify` decides on those samples alone. A quick look at the contact counts and the
    object's motion picks the trials worth classifying (the rest run on either way)."""
    p, sl = scene.physics, scene.extra["rollout_sensors"]
    states, sens = seg
    ends = [(e, ph) for e, ph in trials[0].sample_ends if e <= cut]
    idx = np.array([e - 1 for e, _ in ends])
    approach = np.array([ph for _, ph in ends]) <= APPROACH
    se, st = sens[:len(alive)][:, idx], states[:len(alive)][:, idx]
    touched = (se[:, :, sl["palm"]] > 0).any(axis=(1, 2)) | (se[:, approach, sl["block"].start] > 0).any(axis=1)
    if table:
        touched |= (se[:, :, sl["hand_table"]] > 0).any(axis=(1, 2))
    pads = np.minimum(se[:, -1, sl["pad_neg"]], se[:, -1, sl["pad_pos"]])[:, 0] < 0.5
    o = 1 + scene.object_qpos
    start = np.array([trials[j].state0[o:o + 3] for j in alive])
    # `classify` measures the push at the approach's end (the pads may move the object after it)
    moved = np.linalg.norm(st[:, approach, o:o + 3] - start[:, None], axis=2).max(axis=1, initial=0.0) > 0.5 * p.push_bound
    odd = ~np.isfinite(st).all(axis=(1, 2)) | ~np.isfinite(se).all(axis=(1, 2)) | (np.diff(st[:, :, 0], axis=1) <= 0).any(axis=1)
    out = {}
    for k in np.flatnonzero(touched | pads | moved | odd):
        j, tr = int(alive[k]), trials[int(alive[k])]
        rec = _record(scene, [(0, states[k], sens[k])], tr.sens0, tr.state0, ends, tr.hand_rot, scene.object_com.copy(), table)
        res = classify(rec, p)
        if res["outcome"] in ("unstable", "collision", "missed"):
            out[j] = res
    return out


def _batches(n: int, batch: int) -> list[tuple[int, int]]:
    """(lo, hi) of the batches of n trials: a first one of a quarter batch, so the pool starts
    stepping soon, then full ones, and a last one no larger than the first, since preparing the
    first and judging the last run alone (issue 12)."""
    head = max(1, batch // 4)
    sizes = [min(n, head)]
    while sum(sizes) < n:
        sizes.append(min(batch, n - sum(sizes)))
    if len(sizes) > 2 and sizes[-1] > head:
        sizes[-1:] = [sizes[-1] - head, head]
    edges = np.cumsum([0] + sizes)
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])]


class _Slot:
    """A `mujoco.batch.Batch` of `size` simulations on their own model copies, and its record
    arrays per segment (steps cuts[s] to cuts[s + 1]), reused batch after batch."""

    def __init__(self, scene: Scene, size: int, threads: int, cuts: list):
        m = scene.model
        self.models = [copy.copy(m) for _ in range(size)]
        self.batch = mj_batch.Batch(m, nsim=size, nthread=threads)
        self.cuts = cuts
        nstate = mujoco.mj_stateSize(m, _TIME_QPOS)
        self.out = [(np.empty((size, b - a, nstate)), np.empty((size, b - a, m.nsensordata)))
                    for a, b in zip(cuts[:-1], cuts[1:])]

    def load(self, trials) -> None:
        """The trials' models (edited in place by `prepare_trial`) and initial state rows."""
        self.batch.set_models(self.models)
        self.batch.state[:len(trials)] = [tr.row0 for tr in trials]

    def run(self, n: int, control: np.ndarray, spec: int, stop=None):
        """Step the first n simulations segment by segment; `stop(alive, (states, sens))` after a
        segment gives {position: result} of trials not to step further. Returns the segments as
        (first step, positions stepped, (states, sens)) and the stopped trials' results."""
        alive, segments, early = np.arange(n), [], {}
        for s, (a, b) in enumerate(zip(self.cuts[:-1], self.cuts[1:])):
            if not len(alive):
                break
            st, se = (x[:len(alive)] for x in self.out[s])
            self.batch.rollout(b - a, control[alive, a:b], control_spec=spec, record=_RECORD, ids=alive,
                               out={_TIME_QPOS: st, "sensordata": se})
            segments.append((a, alive, (st, se)))
            if stop is not None and s + 2 < len(self.cuts):
                early.update(stop(alive, (st, se)))
                alive = np.array([j for j in alive if j not in early], dtype=int)
        return [(a, al, (st, se)) for a, al, (st, se) in segments], early


def _initial_with(scene, model, data, pose, obj_q, opening=None):
    """Fix the hand orientation in `model` (its own copy), then the initial state (see _initial)."""
    rot = pose[:3, :3]
    obj_rot = _quat_to_mat(obj_q[3:])
    orig = scene.model
    scene.model = model
    try:
        set_hand_orientation(scene, obj_rot @ rot)  # writes body_quat + mj_setConst on `model`
    finally:
        scene.model = orig
    return _initial(scene, model, data, pose, obj_q, opening)


def _with_force(scene: Scene, ctrl: np.ndarray, force: np.ndarray) -> np.ndarray:
    """Append xfrc_applied (nbody x 6 per step) with `force` on the object to the controls."""
    nb = scene.model.nbody
    xfrc = np.zeros((len(ctrl), nb, 6))
    xfrc[:, scene.object_body, :3] = force
    return np.concatenate([ctrl, xfrc.reshape(len(ctrl), nb * 6)], axis=1)
