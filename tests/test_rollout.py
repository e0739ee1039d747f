"""The rollout engine (sim/rollout.py) gives the per-step reference's outcomes (trial.run_trial)."""
import numpy as np
import pytest

from opgrasp.planner.gripper import load_gripper
from opgrasp.planner.objects import load_builtin, object_from_parts
from opgrasp.sim import trial_result
from opgrasp.sim.rollout import build_rollout_scene, run_trials
from opgrasp.sim.trial import perturbed

GRIPPER = load_gripper()
FROM_ABOVE = np.array([[1.0, 0, 0], [0, -1, 0], [0, 0, -1]])
BOX_TOP = float(load_builtin("box").mesh.bounds[1, 2])
CENTRED = BOX_TOP - GRIPPER.finger_length / 2
BAR = object_from_parts("bar", [{"type": "box", "size": [0.06, 0.30, 0.08], "pos": [0, 0, 0.04]}], density=1000.0)


def pose(x=0.0, y=0.0, z=0.0, rot=FROM_ABOVE):
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = rot, [x, y, z]
    return out


def tilted(deg):
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]]) @ FROM_ABOVE


# Known outcomes on the box (tests/test_sim_outcomes.py): lifted, missed, table and palm collisions,
# and a tilted and an offset grasp.
BOX_POSES = [pose(z=CENTRED), pose(x=0.12, z=CENTRED), pose(z=-0.01), pose(z=CENTRED - 0.035),
             pose(y=0.03, z=CENTRED, rot=tilted(20)), pose(x=0.01, y=-0.04, z=CENTRED - 0.01)]


def same(a, b):
    """Same outcome and contacts; measurements equal up to float rounding (the tilt is an arccos
    near 1, where a 1e-16 difference in a quaternion reads as 0.001 deg)."""
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert {k: x[k] for k in ("outcome", "detail", "contacts", "contacts_end")} == \
            {k: y[k] for k in ("outcome", "detail", "contacts", "contacts_end")}
        for k in ("lift_m", "slip_m", "slip_max_m", "sim_seconds", "grip_width", "grip_width_end"):
            assert x[k] == pytest.approx(y[k], abs=1e-5), (k, x, y)
        assert x["tilt_deg"] == pytest.approx(y["tilt_deg"], abs=0.01)
    return True


def _reference(scene, poses, friction=None, mass=None):
    out = []
    for i, p in enumerate(poses):
        with perturbed(scene, None if friction is None else friction[i], 1.0 if mass is None else mass[i]):
            out.append(trial_result(scene, p))
    return out


@pytest.mark.parametrize("protocol", ["table", "float"])
def test_rollout_and_reference_give_identical_results_on_the_box(protocol):
    scene = build_rollout_scene(load_builtin("box"), GRIPPER, None, protocol)
    ref = _reference(scene, BOX_POSES)
    fast = run_trials(scene, BOX_POSES, batch=4)          # two rollout batches
    outcomes = [r["outcome"] for r in ref]
    assert outcomes[:2] == ["lifted", "missed"] and outcomes[3] == "collision", outcomes
    assert outcomes[2] == "collision"       # through the table (table), or the palm into the box (float)
    assert same(fast, ref)


def test_rollout_applies_friction_and_mass_like_the_reference():
    scene = build_rollout_scene(BAR, GRIPPER)
    poses = [pose(y=0.0, z=0.055), pose(y=0.05, z=0.055), pose(y=0.05, z=0.055), pose(y=0.0, z=0.055)]
    friction, mass = np.array([1.0, 1.0, 0.5, 0.5]), np.array([1.0, 0.5, 2.0, 2.0])
    ref = _reference(scene, poses, friction, mass)
    fast = run_trials(scene, poses, friction=friction, mass_scale=mass)
    assert same(fast, ref)
    assert ref[1]["outcome"] == "lifted" and ref[2]["outcome"] != "lifted"   # the perturbation decides
    # the scene's model is back at its nominal values
    again = run_trials(scene, poses[1:2])
    assert same(again, [trial_result(scene, poses[1])])


def test_rollout_threads_do_not_change_outcomes():
    scene = build_rollout_scene(load_builtin("box"), GRIPPER)
    one = run_trials(scene, BOX_POSES, threads=1)
    two = run_trials(scene, BOX_POSES, threads=2, batch=3)
    assert same(one, two)


def test_poses_from_the_recorded_state_are_the_frame_sensors():
    """The rollout reads the hand and object poses from qpos (sim/rollout.py poses_from_qpos):
    they are what the frame sensors (MuJoCo's kinematics) give, for a turned hand and object."""
    import mujoco
    from opgrasp.sim.rollout import poses_from_qpos
    from opgrasp.sim.scene import set_hand_orientation
    scene = build_rollout_scene(BAR, GRIPPER)
    m, d, sl = scene.model, scene.data, scene.extra["rollout_sensors"]
    rot = tilted(30) @ np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    set_hand_orientation(scene, rot)
    mujoco.mj_resetData(m, d)
    d.qpos[scene.hand_qpos] = [0.01, -0.02, 0.3]
    quat = np.array([0.9, 0.1, -0.3, 0.2])
    d.qpos[scene.object_qpos:scene.object_qpos + 7] = np.concatenate([[0.05, 0.02, 0.1], quat / np.linalg.norm(quat)])
    mujoco.mj_forward(m, d)
    hand, pos, q = poses_from_qpos(scene, d.qpos[None], rot)
    assert hand[0] == pytest.approx(d.sensordata[sl["hand_pos"]], abs=1e-12)
    assert hand[0] == pytest.approx(rot @ [0.01, -0.02, 0.3], abs=1e-12)
    assert pos[0] == pytest.approx(d.sensordata[sl["obj_pos"]], abs=1e-12)
    assert q[0] == pytest.approx(d.sensordata[sl["obj_quat"]], abs=1e-12)


def test_rollout_scene_without_frame_sensors_gives_the_same_results():
    with_frames = run_trials(build_rollout_scene(load_builtin("box"), GRIPPER), BOX_POSES)
    scene = build_rollout_scene(load_builtin("box"), GRIPPER, frame_sensors=False)
    assert "hand_pos" not in scene.extra["rollout_sensors"]
    assert same(run_trials(scene, BOX_POSES), with_frames)


@pytest.mark.slow
def test_warp_engine_gives_the_rollout_outcomes():
    """The [gpu] extra's engine (sim/warp_batch.py); on a CPU-only machine Warp's CPU device runs
    it (minutes: kernel compilation, then ~40 s for these four trials)."""
    pytest.importorskip("mujoco_warp")
    from opgrasp.sim.warp_batch import run_trials_warp
    scene = build_rollout_scene(load_builtin("box"), GRIPPER)
    fast = run_trials(scene, BOX_POSES[:4])
    warp = run_trials_warp(scene, BOX_POSES[:4])
    assert [r["outcome"] for r in warp] == [r["outcome"] for r in fast] == ["lifted", "missed", "collision",
                                                                          "collision"]
    assert warp[0]["lift_m"] == pytest.approx(fast[0]["lift_m"], abs=1e-3)     # float32 vs float64


@pytest.mark.slow
def test_warp_engine_applies_openings_friction_and_mass_like_the_rollout():
    """The planner's pre-grasp openings (width + 20 mm) and the validation perturbations reach the
    Warp worlds as they reach the rollout's: the same outcomes, grasp for grasp."""
    pytest.importorskip("mujoco_warp")
    from opgrasp import plan
    from opgrasp.sim.warp_batch import run_trials_warp
    grasps = plan("box").grasps
    assert np.all(np.isfinite(grasps.openings[:3]))
    # the last trial comes in 30 mm narrower than the box: its pads land on the top face
    poses = np.concatenate([grasps.poses[:3], [BOX_POSES[0], grasps.poses[0]]])
    openings = np.concatenate([grasps.openings[:3], [np.inf, grasps.widths[0] - 0.03]])
    friction, mass = np.array([1.0, 0.5, 0.8, 1.0, 1.0]), np.array([1.0, 2.0, 0.5, 1.0, 1.0])
    scene = build_rollout_scene(load_builtin("box"), GRIPPER)
    fast = run_trials(scene, poses, friction=friction, mass_scale=mass, openings=openings)
    warp = run_trials_warp(scene, poses, friction=friction, mass_scale=mass, openings=openings)
    assert [r["outcome"] for r in warp] == [r["outcome"] for r in fast]
    assert fast[0]["outcome"] == "lifted" and fast[4]["outcome"] != "lifted"
    for w, f in zip(warp, fast):       # the pads closed from the opening onto the same width
        assert w["grip_width"] == pytest.approx(f["grip_width"], abs=1e-3)


@pytest.mark.parametrize("n", [1, 7, 8, 9, 33, 40, 160, 161])
def test_rollout_batches_cover_every_trial_with_a_short_first_and_last(n):
    from opgrasp.sim.rollout import _batches
    bounds = _batches(n, 32)
    assert bounds[0][0] == 0 and bounds[-1][1] == n
    assert all(hi == lo for (_, hi), (lo, _) in zip(bounds, bounds[1:]))      # contiguous, in order
    sizes = [hi - lo for lo, hi in bounds]
    assert min(sizes) >= 1 and max(sizes) <= 32 and sizes[0] == min(n, 8)
    if len(sizes) > 2:
        assert sizes[-1] <= 8


@pytest.mark.parametrize("protocol", ["table", "float"])
def test_early_stop_keeps_every_outcome_and_stops_only_the_fixed_trials(protocol):
    """Trials already missed or collided at the end of the squeeze stop there (their sim time is
    the squeeze's end); every outcome is the full run's, and the trials that go on are stepped
    exactly as in one segment (identical results), on one thread and on two."""
    scene = build_rollout_scene(load_builtin("box"), GRIPPER, None, protocol, frame_sensors=False)
    p = scene.physics
    squeeze_end = p.steps(p.approach_distance / p.approach_speed) + p.steps(p.close_time) + p.steps(p.squeeze_time)
    full = run_trials(scene, BOX_POSES)
    for threads, batch in ((1, 32), (2, 3)):
        early = run_trials(scene, BOX_POSES, early_stop=True, threads=threads, batch=batch)
        assert [r["outcome"] for r in early] == [r["outcome"] for r in full]
        stopped = [i for i, r in enumerate(early) if r["sim_seconds"] < full[i]["sim_seconds"]]
        assert stopped == [i for i, r in enumerate(full) if r["outcome"] in ("missed", "collision")]
        assert len(stopped) >= 3                                   # the miss and two collisions
        for i, r in enumerate(early):
            if i in stopped:
                assert r["sim_seconds"] == pytest.approx(squeeze_end * p.timestep, abs=1e-9)
                assert r["detail"] == full[i]["detail"] and r["contacts"] == full[i]["contacts"]
            else:
                assert r == full[i]
    # as validation runs it: sensors computed at the samples only, two threads, batches of 3
    sampled = build_rollout_scene(load_builtin("box"), GRIPPER, None, protocol, frame_sensors=False,
                                  sample_sensors=True)
    assert run_trials(sampled, BOX_POSES, early_stop=True, threads=2, batch=3) == early


def test_batch_segments_continue_the_trials_step_for_step():
    """`mujoco.batch` rows carry the warm start, so a rollout cut in two segments (the second on a
    subset) records the very states and sensors of one segment, bit for bit."""
    import mujoco
    from opgrasp.sim.rollout import _Slot, prepare_trial, start_pose
    scene = build_rollout_scene(load_builtin("box"), GRIPPER, frame_sensors=False)
    q, data = start_pose(scene), mujoco.MjData(scene.model)
    spec = int(mujoco.mjtState.mjSTATE_CTRL)
    runs = []
    for cuts in ([0, 1075], [0, 325, 1075]):
        slot = _Slot(scene, 4, 1, cuts)
        trials = [prepare_trial(scene, BOX_POSES[i], None, 1.0, data, q, None, slot.models[i]) for i in range(4)]
        assert len(trials[0].ctrl) == 1075
        slot.load(trials)
        drop = (lambda alive, seg: {1: None}) if len(cuts) == 3 else None      # trial 1 stops after segment one
        segments, early = slot.run(4, np.array([t.ctrl for t in trials]), spec, drop)
        runs.append([(a, alive.copy(), st.copy(), se.copy()) for a, alive, (st, se) in segments])
    (_, _, st, se), = runs[0]
    (_, first, st1, se1), (a, alive, st2, se2) = runs[1]
    assert list(first) == [0, 1, 2, 3] and list(alive) == [0, 2, 3] and a == 325
    assert np.array_equal(st1, st[:, :325]) and np.array_equal(se1, se[:, :325])
    assert np.array_equal(st2, st[[0, 2, 3], 325:]) and np.array_equal(se2, se[[0, 2, 3], 325:])


def test_profiler_is_off_while_trials_step_and_back_after():
    """`import mujoco` installs a native timer callback that `set_mjcb_time(None)` leaves; the
    trials step without it (the clock reads cost CPU) and the profiler works again after."""
    import mujoco
    from opgrasp.sim.rollout import profiler_off
    scene = build_rollout_scene(load_builtin("box"), GRIPPER)
    m, d = scene.model, scene.data
    step = mujoco.mjtTimer.mjTIMER_STEP

    def timed():
        mujoco.mj_resetData(m, d)
        mujoco.mj_step(m, d, nstep=50)
        return d.timer[step].number, d.timer[step].duration
    assert timed()[1] > 0                     # the bindings' profiler is on
    with profiler_off():
        assert timed() == (50, 0.0)           # steps counted, no clock read
        assert run_trials(scene, BOX_POSES[:1])[0]["outcome"] == "lifted"
    assert timed()[1] > 0


@pytest.mark.parametrize("protocol", ["table", "float"])
def test_sensors_computed_only_at_the_samples_give_the_same_records(protocol):
    """`sample_sensors`: the contact sensors run every 5 steps (MuJoCo's interval), at the steps
    the samples read; every sampled sensor value (START included) and so every result is that of
    sensors computed every step."""
    import mujoco
    from opgrasp.sim.rollout import _Slot, _schedule, _with_force, prepare_trial, start_pose
    every = build_rollout_scene(load_builtin("box"), GRIPPER, None, protocol, frame_sensors=False)
    sampled = build_rollout_scene(load_builtin("box"), GRIPPER, None, protocol, frame_sensors=False,
                                  sample_sensors=True)
    assert np.allclose(sampled.model.sensor_interval[:, 0], 5 * sampled.physics.timestep)
    assert not every.model.sensor_interval.any()
    spec = int(mujoco.mjtState.mjSTATE_CTRL) | (0 if protocol == "table" else int(mujoco.mjtState.mjSTATE_XFRC_APPLIED))
    rows = []
    for scene in (every, sampled):
        q, data = start_pose(scene), mujoco.MjData(scene.model)
        nstep = len(_schedule(scene, np.eye(3), protocol == "table", scene.object_mass)[0])
        slot = _Slot(scene, len(BOX_POSES), 1, [0, nstep])
        trials = [prepare_trial(scene, p, None, 1.0, data, q, None, slot.models[i]) for i, p in enumerate(BOX_POSES)]
        control = np.array([t.ctrl if t.force is None else _with_force(scene, t.ctrl, t.force) for t in trials])
        slot.load(trials)
        (_, _, (st, se)), = slot.run(len(trials), control, spec)[0]
        idx = np.array([e - 1 for e, _ in trials[0].sample_ends])
        rows.append((np.array([t.sens0 for t in trials]), se[:, idx].copy(), st.copy(), se.copy()))
    assert np.array_equal(rows[0][0], rows[1][0])                    # START
    assert np.array_equal(rows[0][1], rows[1][1])                    # every sample
    assert np.array_equal(rows[0][2], rows[1][2])                    # the same motion
    assert not np.array_equal(rows[0][3], rows[1][3])                # held between the samples
    assert same(run_trials(sampled, BOX_POSES), run_trials(every, BOX_POSES))
