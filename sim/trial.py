"""Step one grasp trial under a protocol and record its state (no judging: see outcome.py).

`table`: the object rests on the table (settled once per scene); the hand starts
`approach_distance` back along -approach with the pads at the grasp's pre-grasp opening (fully
open when it has none), moves in, closes the pads, lifts by `lift_height`
along world +z and holds. `float`: no table, gravity off while the hand approaches and closes,
then gravity on, hold, and pulls of `pull_factor` x weight along each of `pull_directions`
(DexGraspBench / GraspDataGen style).

Each phase has a constant command, so it runs as `mj_step(nstep=record_every)` chunks with one
vectorised state sample per chunk. Divergence is detected, never hidden: autoreset is disabled in
the model, and every chunk checks finite qpos; every phase checks the warning counters and time.
"""
from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass

import mujoco
import numpy as np

from opgrasp.errors import OpgraspError

from .scene import (GRAVITY, ROLE_OBJECT, ROLE_PAD_NEG, ROLE_PAD_POS, ROLE_PALM, ROLE_TABLE, Scene,
                    set_hand_orientation, set_pregrasp)

# Phase ids recorded with every sample.
START, APPROACH, CLOSE, SQUEEZE, LIFT, HOLD, PULL = range(7)
PHASE_NAMES = ("start", "approach", "close", "squeeze", "lift", "hold", "pull")
# Contact pair kinds counted per sample.
_OTHER, _PAD_NEG_OBJ, _PAD_POS_OBJ, _PALM_OBJ, _HAND_TABLE = range(5)
_NKIND = 5


def _pair_kinds(role: np.ndarray) -> np.ndarray:
    """(ngeom, ngeom) int table: the pair kind of a contact between two geoms (symmetric)."""
    table = np.zeros((6, 6), dtype=np.intp)
    for a, b, k in ((ROLE_PAD_NEG, ROLE_OBJECT, _PAD_NEG_OBJ), (ROLE_PAD_POS, ROLE_OBJECT, _PAD_POS_OBJ),
                    (ROLE_PALM, ROLE_OBJECT, _PALM_OBJ), (ROLE_PAD_NEG, ROLE_TABLE, _HAND_TABLE),
                    (ROLE_PAD_POS, ROLE_TABLE, _HAND_TABLE), (ROLE_PALM, ROLE_TABLE, _HAND_TABLE)):
        table[a, b] = table[b, a] = k
    return table[role[:, None], role[None, :]]


@dataclass
class TrialRecord:
    """Recorded state of one trial; arrays have one row per sample (every `record_every` steps).

    time : (n,) s; phase : (n,) int (PHASE_NAMES)
    hand_pos : (n, 3) m, hand origin (between the pads), world
    object_pos : (n, 3) m, object frame origin, world; object_quat : (n, 4) [w x y z], world
    pad_q : (n, 2) m, closing travel of each pad from fully open
    pad_contacts : (n, 2) int, pad-object contacts (pad at -x, pad at +x)
    palm_object, hand_table, blocking : (n,) int, palm-object contacts; hand-table contacts;
        hand-object contacts whose normal is off the closing axis (a pad tip or palm pushing)
    hand_rot : (3, 3) hand orientation, gripper -> world (fixed for the trial)
    object_com : (3,) m, centre of mass in the object frame
    """

    protocol: str
    time: np.ndarray
    phase: np.ndarray
    hand_pos: np.ndarray
    object_pos: np.ndarray
    object_quat: np.ndarray
    pad_q: np.ndarray
    pad_contacts: np.ndarray
    palm_object: np.ndarray
    hand_table: np.ndarray
    blocking: np.ndarray
    hand_rot: np.ndarray
    object_com: np.ndarray
    max_opening: float
    lift_height: float
    diverged: bool
    diverge_reason: str
    sim_seconds: float


class _Recorder:
    """Preallocated sample buffers and the per-chunk sampler."""

    def __init__(self, scene: Scene, capacity: int, hand_rot: np.ndarray, on_sample=None):
        self.s, self.d, self.n, self.on_sample = scene, scene.data, 0, on_sample
        self.hand_body, self.object_body, self.pad_qpos = scene.hand_body, scene.object_body, scene.pad_qpos
        self.kind = _pair_kinds(scene.geom_role)
        self.hand_x = hand_rot[:, 0].copy()
        self.axis_cos = scene.physics.blocking_axis_cos
        self.time = np.zeros(capacity)
        self.phase = np.zeros(capacity, dtype=np.int8)
        self.hand_pos = np.zeros((capacity, 3))
        self.obj_pos = np.zeros((capacity, 3))
        self.obj_quat = np.zeros((capacity, 4))
        self.pad_q = np.zeros((capacity, 2))
        self.counts = np.zeros((capacity, _NKIND), dtype=np.int32)  # contacts per pair kind
        self.blocking = np.zeros(capacity, dtype=np.int32)
        self.diverged, self.reason = False, ""

    def sample(self, phase: int) -> bool:
        """Record the current state; False once the simulation has diverged."""
        d, i = self.d, self.n
        qpos = d.qpos
        if not np.isfinite(qpos).all():
            self.diverged, self.reason = True, "non-finite state"
            return False
        self.time[i] = d.time
        self.phase[i] = phase
        xpos = d.xpos
        self.hand_pos[i] = xpos[self.hand_body]
        self.obj_pos[i] = xpos[self.object_body]
        self.obj_quat[i] = d.xquat[self.object_body]
        self.pad_q[i] = qpos[self.pad_qpos]
        ncon = d.ncon
        if ncon:
            geom = d.contact.geom
            kinds = self.kind[geom[:, 0], geom[:, 1]]
            self.counts[i] = np.bincount(kinds, minlength=_NKIND)[:_NKIND]
            if phase <= APPROACH:
                hand_obj = (kinds >= _PAD_NEG_OBJ) & (kinds <= _PALM_OBJ)
                if hand_obj.any():
                    normals = d.contact.frame[hand_obj, :3]
                    self.blocking[i] = np.count_nonzero(np.abs(normals @ self.hand_x) < self.axis_cos)
        self.n = i + 1
        if self.on_sample is not None:
            self.on_sample(self.s)
        return True

    def check_health(self) -> bool:
        d = self.s.data
        warnings = d.warning.number
        if warnings.any():
            names = [mujoco.mjtWarning(k).name for k in np.flatnonzero(warnings)]
            self.diverged, self.reason = True, "MuJoCo warning " + ",".join(names)
        elif self.n >= 2 and not self.time[self.n - 1] > self.time[self.n - 2]:
            self.diverged, self.reason = True, "time did not advance (reset?)"
        return not self.diverged


def _run_phase(rec: _Recorder, phase: int, steps: int) -> bool:
    s = rec.s
    p = s.physics
    m, d = s.model, s.data
    k = p.record_every if phase <= SQUEEZE else p.record_every_held
    done = 0
    while done < steps:
        n = min(k, steps - done)
        mujoco.mj_step(m, d, nstep=n)
        done += n
        if not rec.sample(phase):
            return False
    return rec.check_health()


def settle(scene: Scene) -> np.ndarray | None:
    """Let the object come to rest on the table (hand parked far above).

    Caches and returns the object's qpos (7,), or None when the object diverged while settling
    (every trial of that scene is then `unstable`).
    """
    if "settled" in scene.extra:
        return scene.extra["settled"]
    m, d = scene.model, scene.data
    m.opt.gravity[:] = GRAVITY
    set_hand_orientation(scene, np.eye(3))
    mujoco.mj_resetData(m, d)
    park = np.array([0.0, 0.0, 2.0])
    d.qpos[scene.hand_qpos] = park
    d.act[m.actuator_actadr[scene.hand_act]] = park
    d.qpos[scene.object_qpos:scene.object_qpos + 7] = [0, 0, 0, 1, 0, 0, 0]
    mujoco.mj_step(m, d, nstep=max(scene.physics.steps(scene.physics.settle_time), 1))
    q = d.qpos[scene.object_qpos:scene.object_qpos + 7].copy()
    healthy = np.isfinite(d.qpos).all() and not d.warning.number.any()
    scene.extra["settled"] = q if healthy else None
    scene.settled_qpos = scene.extra["settled"]
    return scene.extra["settled"]


def perturb_model(scene: Scene, model: mujoco.MjModel, friction: float | None, mass_scale: float = 1.0) -> None:
    """Set the sliding friction of the pads and the object (the pads win their contacts by
    priority) and scale the object's mass and inertia, in `model`: the scene's own or a copy of it.
    `friction` None and `mass_scale` 1 restore the nominal values."""
    base = scene.extra.get("nominal")
    if base is None:
        base = scene.extra["nominal"] = {
            "friction": scene.model.geom_friction.copy(), "mass": scene.model.body_mass.copy(),
            "inertia": scene.model.body_inertia.copy(), "object_mass": scene.object_mass,
            "touch": np.isin(scene.geom_role, (ROLE_PAD_NEG, ROLE_PAD_POS, ROLE_OBJECT))}
    model.geom_friction[:] = base["friction"]
    if friction is not None:
        model.geom_friction[base["touch"], 0] = friction
    b = scene.object_body
    model.body_mass[:] = base["mass"]
    model.body_inertia[:] = base["inertia"]
    model.body_mass[b] *= mass_scale
    model.body_inertia[b] *= mass_scale


@contextmanager
def perturbed(scene: Scene, friction: float | None, mass_scale: float = 1.0):
    """Run `run_trial` on `scene` with perturbed friction and mass (restored afterwards); the
    float protocol's pulls scale with the perturbed weight."""
    perturb_model(scene, scene.model, friction, mass_scale)
    nominal = scene.extra["nominal"]["object_mass"]
    scene.object_mass = nominal * mass_scale
    try:
        yield scene
    finally:
        perturb_model(scene, scene.model, None, 1.0)
        scene.object_mass = nominal


def _failed(scene: Scene, reason: str) -> TrialRecord:
    """A record with no samples: the trial could not start (it is `unstable`)."""
    z = np.zeros((0, 3))
    return TrialRecord(protocol=scene.protocol, time=np.zeros(0), phase=np.zeros(0, dtype=np.int8),
                       hand_pos=z, object_pos=z, object_quat=np.zeros((0, 4)), pad_q=np.zeros((0, 2)),
                       pad_contacts=np.zeros((0, 2), dtype=np.int32), palm_object=np.zeros(0, dtype=np.int32),
                       hand_table=np.zeros(0, dtype=np.int32), blocking=np.zeros(0, dtype=np.int32),
                       hand_rot=np.eye(3), object_com=scene.object_com.copy(),
                       max_opening=float(scene.gripper.max_opening),
                       lift_height=float(scene.physics.lift_height), diverged=True,
                       diverge_reason=reason, sim_seconds=0.0)


def _quat_to_mat(q: np.ndarray) -> np.ndarray:
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, np.asarray(q, dtype=float))
    return mat.reshape(3, 3)


def run_trial(scene: Scene, pose, *, opening=None, on_sample=None) -> TrialRecord:
    """Execute one grasp `pose` ((4, 4), gripper -> object frame, m) in `scene`; returns the record.

    opening : m, the pads' separation as the hand comes in (the grasp's pre-grasp opening, issue
    9); None or inf: fully open.

    `on_sample(scene)`, if given, is called after every recorded sample (the viewer syncs there).
    """
    pose = np.asarray(pose, dtype=float)
    if pose.shape != (4, 4) or not np.isfinite(pose).all():
        raise OpgraspError("grasp pose must be a finite 4x4 matrix (gripper -> object frame, m)")
    rot = pose[:3, :3]
    if not np.allclose(rot.T @ rot, np.eye(3), atol=1e-5) or np.linalg.det(rot) < 0:
        raise OpgraspError("grasp pose rotation is not orthonormal with det +1; re-plan or fix the file")
    s, p = scene, scene.physics
    m, d = s.model, s.data
    table = s.protocol == "table"
    obj_q = settle(s) if table else np.array([0, 0, 0, 1, 0, 0, 0], dtype=float)
    if obj_q is None:
        return _failed(s, "object diverged while settling on the table")

    obj_rot, obj_pos = _quat_to_mat(obj_q[3:]), obj_q[:3]
    hand_rot = obj_rot @ rot
    grasp_world = obj_pos + obj_rot @ pose[:3, 3]
    set_hand_orientation(s, hand_rot)
    mujoco.mj_resetData(m, d)
    m.opt.gravity[:] = GRAVITY if table else (0.0, 0.0, 0.0)

    # Hand slides are along the hand's own axes: world position = hand_rot @ q.
    n_app = p.steps(p.approach_distance / p.approach_speed)
    q_grasp = hand_rot.T @ grasp_world
    q_start = q_grasp - np.array([0.0, 0.0, p.approach_distance if n_app else 0.0])
    hand_act = m.actuator_actadr[s.hand_act]
    d.qpos[s.hand_qpos] = q_start
    d.act[hand_act] = q_start
    d.qpos[s.object_qpos:s.object_qpos + 7] = obj_q
    set_pregrasp(s, m, d, opening)
    mujoco.mj_forward(m, d)

    n_close, n_squeeze = p.steps(p.close_time), p.steps(p.squeeze_time)
    if table:
        n_lift, n_hold = p.steps(p.lift_height / p.lift_speed), p.steps(p.hold_time)
        plan_steps = n_app + n_close + n_squeeze + n_lift + n_hold
    else:
        n_hold, n_pull = p.steps(p.float_hold_time), p.steps(p.pull_time)
        plan_steps = n_app + n_close + n_squeeze + n_hold + n_pull * len(p.pull_directions)
    rec = _Recorder(s, plan_steps // min(p.record_every, p.record_every_held) + 16, hand_rot, on_sample)
    ok = rec.sample(START)

    def phase(pid, steps):
        nonlocal ok
        ok = ok and _run_phase(rec, pid, steps)

    if n_app:
        d.ctrl[s.hand_act] = (0.0, 0.0, p.approach_distance / (n_app * p.timestep))
        phase(APPROACH, n_app)
    d.ctrl[s.hand_act] = 0.0
    d.act[hand_act] = q_grasp          # remove the last rounding of the integrated command
    d.ctrl[s.pad_act] = s.pad_close_target / p.close_time
    phase(CLOSE, n_close)
    phase(SQUEEZE, n_squeeze)
    if table:
        d.ctrl[s.hand_act] = hand_rot.T @ np.array([0.0, 0.0, p.lift_height / (n_lift * p.timestep)])
        phase(LIFT, n_lift)
        d.ctrl[s.hand_act] = 0.0
        phase(HOLD, n_hold)
    else:
        m.opt.gravity[:] = GRAVITY
        phase(HOLD, n_hold)
        weight = s.object_mass * abs(GRAVITY[2])
        for direction in p.pull_directions:
            dvec = np.asarray(direction, dtype=float)
            d.xfrc_applied[s.object_body, :3] = p.pull_factor * weight * dvec / np.linalg.norm(dvec)
            phase(PULL, n_pull)
        d.xfrc_applied[s.object_body, :3] = 0.0
    m.opt.gravity[:] = GRAVITY
    n = rec.n
    return TrialRecord(protocol=s.protocol, time=rec.time[:n].copy(), phase=rec.phase[:n].copy(),
                       hand_pos=rec.hand_pos[:n].copy(), object_pos=rec.obj_pos[:n].copy(),
                       object_quat=rec.obj_quat[:n].copy(), pad_q=rec.pad_q[:n].copy(),
                       pad_contacts=rec.counts[:n, _PAD_NEG_OBJ:_PAD_POS_OBJ + 1].copy(),
                       palm_object=rec.counts[:n, _PALM_OBJ].copy(),
                       hand_table=rec.counts[:n, _HAND_TABLE].copy(), blocking=rec.blocking[:n].copy(),
                       hand_rot=hand_rot, object_com=s.object_com.copy(), max_opening=float(s.gripper.max_opening),
                       lift_height=float(p.lift_height), diverged=rec.diverged or not ok,
                       diverge_reason=rec.reason, sim_seconds=float(d.time))
