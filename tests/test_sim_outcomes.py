"""Trial outcomes on hand-built grasps whose physics is known: good grasps lift, bad ones do not."""
import numpy as np
import pytest

from opgrasp.errors import OpgraspError
from opgrasp.planner.grasps import GraspSet
from opgrasp.planner.gripper import load_gripper
from opgrasp.planner.objects import load_builtin, object_from_parts
from opgrasp.sim import PhysicsConfig, build_scene, run_trial, simulate, trial_result

GRIPPER = load_gripper()
FROM_ABOVE = np.array([[1.0, 0, 0], [0, -1, 0], [0, 0, -1]])  # gripper +z = object -z, closing along x
HALF_PAD = GRIPPER.finger_length / 2
# Box: 8 x 12 x 16 cm, top at z = 0.16. Grasp origin half a pad below the top (z = 0.135): pads span
# z 0.11-0.16 on the 8 cm x faces, palm front face 5 mm (palm_clearance) above the top.
BOX_TOP = float(load_builtin("box").mesh.bounds[1, 2])
BOX_CENTRED = BOX_TOP - HALF_PAD
CYL_TOP = float(load_builtin("cylinder").mesh.bounds[1, 2])
# Long heavy bar: 6 x 30 x 8 cm at 1000 kg/m^3 = 1.44 kg; grasped across its 6 cm, from above.
BAR = object_from_parts("bar", [{"type": "box", "size": [0.06, 0.30, 0.08], "pos": [0, 0, 0.04]}],
                        density=1000.0)


def pose(x=0.0, y=0.0, z=0.0, rot=FROM_ABOVE):
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = rot, [x, y, z]
    return out


@pytest.fixture(scope="module")
def scenes():
    cache = {}

    def get(obj, protocol, physics=None):
        key = (obj.name, protocol, physics)
        if key not in cache:
            cache[key] = build_scene(obj, GRIPPER, physics, protocol)
        return cache[key]
    return get


@pytest.mark.parametrize("protocol", ["table", "float"])
def test_centred_face_to_face_box_grasp_is_lifted(scenes, protocol):
    res = trial_result(scenes(load_builtin("box"), protocol), pose(z=BOX_CENTRED))
    assert res["outcome"] == "lifted", res
    assert res["contacts"][0] >= 4 and res["contacts"][1] >= 4
    assert res["grip_width"] == pytest.approx(0.08, abs=0.001)      # the 8 cm faces
    assert res["slip_m"] < 0.002 and res["tilt_deg"] < 1.0
    if protocol == "table":
        assert res["lift_m"] == pytest.approx(0.10, abs=0.005)      # rose with the hand


@pytest.mark.parametrize("protocol", ["table", "float"])
def test_pads_closing_on_air_beside_the_box_miss(scenes, protocol):
    res = trial_result(scenes(load_builtin("box"), protocol), pose(x=0.12, z=BOX_CENTRED))
    assert res["outcome"] == "missed", res
    assert res["contacts"] == [0, 0]


def test_hand_pose_through_the_table_is_a_collision(scenes):
    res = trial_result(scenes(load_builtin("box"), "table"), pose(z=-0.01))   # pad tips 3.5 cm below z=0
    assert res["outcome"] == "collision" and "table" in res["detail"], res


@pytest.mark.parametrize("protocol", ["table", "float"])
def test_palm_driven_into_the_box_top_is_a_collision(scenes, protocol):
    res = trial_result(scenes(load_builtin("box"), protocol), pose(z=BOX_CENTRED - 0.035))   # palm 3 cm into the box
    assert res["outcome"] == "collision", res


def test_heavy_bar_grasped_far_off_its_centre_of_mass_is_not_lifted(scenes):
    scene = scenes(BAR, "table")
    centred = trial_result(scene, pose(z=0.055))
    assert centred["outcome"] == "lifted", centred              # the same grasp at the COM holds
    off = trial_result(scene, pose(y=0.09, z=0.055))            # 9 cm off: 1.3 N m of gravity torque
    assert off["outcome"] in ("slipped", "dropped"), off
    assert off["tilt_deg"] > 15.0


def test_tiny_contact_on_the_cylinder_rim_does_not_survive_the_pulls(scenes):
    cyl = load_builtin("cylinder")                              # top at z = 0.12
    scene = scenes(cyl, "float")
    full = trial_result(scene, pose(z=CYL_TOP - 0.02))          # pads cover the top 4.5 cm
    assert full["outcome"] == "lifted", full
    rim = trial_result(scene, pose(z=CYL_TOP + HALF_PAD - 0.001))   # pads overlap the top 1 mm only
    assert rim["contacts"][0] >= 1 and rim["contacts"][1] >= 1  # it was grasped ...
    assert rim["outcome"] in ("dropped", "slipped"), rim       # ... but not held


@pytest.mark.parametrize("protocol", ["table", "float"])
def test_pad_edge_on_the_cylinder_beyond_the_friction_cone_is_not_lifted(scenes, protocol):
    # Pads offset 3.9 cm along y: their inner edge meets the 3.5 cm radius at 45 deg from the closing
    # axis, past the friction cone of mu = 1, so the squeeze pushes the can out.
    res = trial_result(scenes(load_builtin("cylinder"), protocol), pose(y=0.039, z=CYL_TOP - 0.02))
    assert res["outcome"] != "lifted", res


def test_absurd_grip_force_is_unstable_and_the_batch_goes_on():
    absurd = PhysicsConfig(grip_force=1e12, pad_kp=1e14)
    poses = np.stack([pose(z=BOX_CENTRED), pose(x=0.005, z=BOX_CENTRED), pose(z=BOX_CENTRED)])
    grasps = GraspSet(poses, [0.08] * 3, np.full((3, 2), 1e-3), [1.0] * 3, ["plane"] * 3, [True] * 3)
    results = simulate(grasps, load_builtin("box"), GRIPPER, absurd, protocol="float")
    assert [r["index"] for r in results] == [0, 1, 2]
    assert all(r["outcome"] == "unstable" for r in results), results
    assert "MuJoCo warning" in results[0]["detail"] or "non-finite" in results[0]["detail"]


def test_scene_is_reusable_after_a_diverged_trial():
    scene = build_scene(load_builtin("box"), GRIPPER, PhysicsConfig(grip_force=1e12, pad_kp=1e14), "table")
    assert run_trial(scene, pose(z=BOX_CENTRED)).diverged
    scene.model.actuator_forcerange[scene.pad_act] = [-20.0, 20.0]
    scene.model.actuator_gainprm[scene.pad_act, 0] = 2000.0
    scene.model.actuator_biasprm[scene.pad_act, 1] = -2000.0
    scene.model.actuator_biasprm[scene.pad_act, 2] = -20.0
    scene.model.actuator_actrange[scene.pad_act] = [0.0, 0.12]
    rec = run_trial(scene, pose(z=BOX_CENTRED))
    assert not rec.diverged and rec.time[0] == 0.0


def test_same_trial_twice_gives_identical_records(scenes):
    scene = scenes(load_builtin("box"), "table")
    a, b = run_trial(scene, pose(x=0.004, z=BOX_CENTRED)), run_trial(scene, pose(x=0.004, z=BOX_CENTRED))
    assert np.array_equal(a.object_pos, b.object_pos) and np.array_equal(a.object_quat, b.object_quat)


def test_malformed_pose_is_refused(scenes):
    scene = scenes(load_builtin("box"), "table")
    with pytest.raises(OpgraspError, match="4x4"):
        run_trial(scene, np.eye(3))
    bad = pose(z=BOX_CENTRED)
    bad[:3, :3] *= 2.0
    with pytest.raises(OpgraspError, match="orthonormal"):
        run_trial(scene, bad)


SIDE = np.column_stack([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])   # approach along object +y, closing x


def centred_grasp(name):
    """A centred grasp on the object's top part (box-quadric: its box, from the side)."""
    obj = load_builtin(name)
    if name == "box-quadric":
        box = obj.parts[0]
        return obj, pose(y=-box["size"][1] / 2 + HALF_PAD, z=box["pos"][2], rot=SIDE)
    return obj, pose(z=float(obj.mesh.bounds[1, 2]) - HALF_PAD)


@pytest.mark.parametrize("protocol", ["table", "float"])
@pytest.mark.parametrize("name", ["sphere", "stacked-cylinders", "box-quadric", "cylinder"])
def test_centred_grasp_on_every_builtin_is_lifted(scenes, name, protocol):
    obj, grasp = centred_grasp(name)
    res = trial_result(scenes(obj, protocol), grasp)
    assert res["outcome"] == "lifted", res


@pytest.mark.slow
@pytest.mark.parametrize("protocol", ["table", "float"])
@pytest.mark.parametrize("name", ["box", "cylinder"])
def test_centred_grasps_within_5_mm_are_lifted(scenes, name, protocol):
    obj, grasp = centred_grasp(name)
    scene = scenes(obj, protocol)
    outcomes = []
    for dx in (-0.005, 0.0, 0.005):
        for dy in (-0.005, 0.0, 0.005):
            for dz in (0.0, 0.01):              # higher: pads cover 4 cm of 5
                g = grasp.copy()
                g[:3, 3] += [dx, dy, dz]
                outcomes.append(trial_result(scene, g)["outcome"])
    assert outcomes.count("lifted") == len(outcomes), outcomes
