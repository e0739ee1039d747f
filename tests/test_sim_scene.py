"""Scene building: every scene compiles and steps without MuJoCo warnings; pads, mass, contacts."""
import dataclasses

import mujoco
import numpy as np
import pytest
import trimesh

from opgrasp.errors import OpgraspError
from opgrasp.planner.gripper import load_gripper
from opgrasp.planner.objects import ObjectModel, builtin_names, load_builtin
from opgrasp.sim import PhysicsConfig, build_scene, run_trial
from opgrasp.sim.scene import ROLE_OBJECT, ROLE_PAD_NEG, ROLE_PAD_POS, convex_parts, set_hand_orientation

GRIPPER = load_gripper()
FROM_ABOVE = np.array([[1.0, 0, 0], [0, -1, 0], [0, 0, -1]])  # gripper +z = object -z, closing along x


def pose(rot, pos):
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = rot, pos
    return out


@pytest.mark.parametrize("protocol", ["table", "float"])
@pytest.mark.parametrize("name", builtin_names())
def test_every_builtin_scene_compiles_and_steps_without_warning(name, protocol):
    scene = build_scene(load_builtin(name), GRIPPER, protocol=protocol)
    m, d = scene.model, scene.data
    top = float(load_builtin(name).mesh.bounds[1, 2])
    rec = run_trial(scene, pose(FROM_ABOVE, [0.0, 0.0, top + 0.2]))   # closes on air far above
    assert not rec.diverged, rec.diverge_reason
    assert not d.warning.number.any()
    assert np.isfinite(d.qpos).all() and d.time > 1.0
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_AUTORESET
    assert m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC and m.opt.impratio == 10.0
    assert (mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "table") >= 0) == (protocol == "table")


def test_constraint_islands_are_off_unless_asked_for():
    """One hand and one object touch in every step that matters: island discovery is skipped
    (mjDSBL_ISLAND, PhysicsConfig.islands) unless the config asks for MuJoCo's default."""
    bit = int(mujoco.mjtDisableBit.mjDSBL_ISLAND)
    assert build_scene(load_builtin("box"), GRIPPER).model.opt.disableflags & bit
    assert not build_scene(load_builtin("box"), GRIPPER, PhysicsConfig(islands=True)).model.opt.disableflags & bit


def test_midphase_is_off_for_a_one_part_object_and_changes_nothing():
    """The bounding-volume tree pays only over many geoms: off for a one-part object (the same
    contacts in the same order, so the same trial to the last digit), on for a decomposed one."""
    from opgrasp import plan
    from opgrasp.sim.batch import trial_result
    bit = int(mujoco.mjtDisableBit.mjDSBL_MIDPHASE)
    box, stacked = load_builtin("box"), load_builtin("stacked-cylinders")
    assert build_scene(box, GRIPPER).model.opt.disableflags & bit
    assert not build_scene(stacked, GRIPPER).model.opt.disableflags & bit          # two parts
    assert build_scene(stacked, GRIPPER, PhysicsConfig(midphase=False)).model.opt.disableflags & bit
    pose = plan("box", seed=0).grasps.poses[0]
    off = trial_result(build_scene(box, GRIPPER), pose)
    on = trial_result(build_scene(box, GRIPPER, PhysicsConfig(midphase=True)), pose)
    assert off["outcome"] == "lifted" and off == on


def test_object_mass_and_inertia_come_from_the_mesh_and_density():
    box = load_builtin("box")                                   # 8 x 12 x 16 cm, 0.29 kg
    scene = build_scene(box, GRIPPER, PhysicsConfig(density=500.0))
    body = scene.object_body
    mass = 0.08 * 0.12 * 0.16 * 500.0
    assert scene.model.body_mass[body] == pytest.approx(mass, rel=1e-6)
    expected = sorted(mass / 12 * np.array([0.12**2 + 0.16**2, 0.08**2 + 0.16**2, 0.08**2 + 0.12**2]))
    assert sorted(scene.model.body_inertia[body]) == pytest.approx(expected, rel=1e-4)
    assert scene.model.body_ipos[body] == pytest.approx([0.0, 0.0, 0.08], abs=1e-9)


def test_pads_match_the_gripper_asset_and_open_to_max_opening():
    scene = build_scene(load_builtin("box"), GRIPPER)
    m, d = scene.model, scene.data
    set_hand_orientation(scene, np.eye(3))
    mujoco.mj_resetData(m, d)
    d.qpos[scene.hand_qpos] = [0.0, 0.0, 1.0]
    mujoco.mj_forward(m, d)
    pads = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n) for n in ("pad_neg", "pad_pos")]
    faces = d.geom_xpos[pads, 0] + np.array([1, -1]) * m.geom_size[pads, 0]
    assert faces == pytest.approx([-GRIPPER.max_opening / 2, GRIPPER.max_opening / 2], abs=1e-9)
    assert 2 * m.geom_size[pads[0], 1] == pytest.approx(GRIPPER.finger_width)
    assert 2 * m.geom_size[pads[0], 2] == pytest.approx(GRIPPER.finger_length)
    assert m.actuator_forcerange[scene.pad_act[0]] == pytest.approx([-20.0, 20.0])   # N per pad


def test_hand_orientation_is_applied_exactly():
    scene = build_scene(load_builtin("box"), GRIPPER, protocol="float")
    rot = trimesh.transformations.rotation_matrix(0.7, [0.3, -0.5, 0.8])[:3, :3]
    set_hand_orientation(scene, rot)
    mujoco.mj_resetData(scene.model, scene.data)
    mujoco.mj_forward(scene.model, scene.data)
    assert scene.data.xmat[scene.hand_body].reshape(3, 3) == pytest.approx(rot, abs=1e-9)


def test_pads_touch_through_four_points_proud_of_the_face():
    scene = build_scene(load_builtin("box"), GRIPPER)
    m = scene.model
    pad = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "pad_pos")
    points = np.flatnonzero((m.geom_bodyid == m.geom_bodyid[pad]) & (m.geom_type == mujoco.mjtGeom.mjGEOM_SPHERE))
    assert len(points) == 4 and (scene.geom_role[points] == ROLE_PAD_POS).all()
    face = m.geom_pos[pad, 0] - m.geom_size[pad, 0]                  # the +x pad faces -x
    tips = m.geom_pos[points, 0] - m.geom_size[points, 0]
    assert tips == pytest.approx(face - PhysicsConfig().pad_point_protrusion)
    quarter = [0.25 * GRIPPER.finger_width, 0.25 * GRIPPER.finger_length]
    assert np.abs(m.geom_pos[points, 1:]) == pytest.approx(np.tile(quarter, (4, 1)))


def test_flat_pad_on_flat_box_face_gives_several_contacts():
    scene = build_scene(load_builtin("box"), GRIPPER)
    run_trial(scene, pose(FROM_ABOVE, [0.0, 0.0, 0.135]))
    d = scene.data
    roles = np.sort(scene.geom_role[d.contact.geom[:d.ncon]], axis=1)
    per_pad = [np.count_nonzero((roles[:, 0] == r) & (roles[:, 1] == ROLE_OBJECT))
               for r in (ROLE_PAD_NEG, ROLE_PAD_POS)]
    assert min(per_pad) >= 4, per_pad   # box-box: 4 corners of the overlap


def test_mesh_object_is_decomposed_with_coacd_and_cached(tmp_path, monkeypatch):
    monkeypatch.setenv("OPGRASP_CACHE", str(tmp_path))
    l_shape = trimesh.boolean.union([trimesh.creation.box([0.06, 0.02, 0.02]),
                                     trimesh.creation.box([0.02, 0.02, 0.06])], engine="manifold")
    parts = convex_parts(l_shape)
    assert len(parts) >= 2 and len(list((tmp_path / "coacd").glob("*.npz"))) == 1
    again = convex_parts(l_shape)
    assert all(np.array_equal(a[0], b[0]) for a, b in zip(parts, again))
    obj = ObjectModel(name="l", source="test", mesh=l_shape, density=150.0)
    scene = build_scene(obj, GRIPPER, protocol="float")
    assert np.count_nonzero(scene.geom_role == ROLE_OBJECT) == len(parts)
    assert scene.object_mass == pytest.approx(l_shape.volume * 150.0)


def test_non_watertight_mesh_is_refused_with_a_fix():
    open_mesh = trimesh.creation.box([0.05, 0.05, 0.05])
    open_mesh.update_faces(np.arange(len(open_mesh.faces) - 2))
    obj = ObjectModel(name="open", source="test", mesh=open_mesh)
    with pytest.raises(OpgraspError, match="watertight"):
        build_scene(obj, GRIPPER)


def test_bad_physics_values_are_refused():
    with pytest.raises(OpgraspError, match="timestep"):
        PhysicsConfig(timestep=0.0)
    with pytest.raises(OpgraspError, match="cone"):
        PhysicsConfig(cone="round")
    with pytest.raises(OpgraspError, match="protocol"):
        build_scene(load_builtin("box"), GRIPPER, protocol="space")
    with pytest.raises(OpgraspError, match="pad_points"):
        PhysicsConfig(pad_points=(2, 0))
    with pytest.raises(OpgraspError, match="coacd_max_hull_vertices"):
        PhysicsConfig(coacd_max_hull_vertices=3)
    with pytest.raises(OpgraspError, match="single_hull_gap_percentile"):
        PhysicsConfig(single_hull_gap_percentile=0.0)
    assert dataclasses.asdict(PhysicsConfig())["friction"] == (1.0, 0.002, 1e-4)


def test_a_part_that_is_a_box_becomes_a_mujoco_box():
    from opgrasp.sim.scene import box_of_part
    rot = trimesh.transformations.rotation_matrix(0.4, [1.0, 2.0, 0.5])
    rot[:3, 3] = (0.01, -0.02, 0.03)
    part = trimesh.creation.box([0.01, 0.03, 0.07]).apply_transform(rot)
    centre, frame, half = box_of_part(part.vertices, 0.0002)
    assert np.allclose(centre, rot[:3, 3]) and np.isclose(np.linalg.det(frame), 1.0)
    assert np.allclose(np.sort(half), [0.005, 0.015, 0.035])
    assert box_of_part(part.vertices, None) is None
    # the box's corners are the part's: the frame and the centre, not only the extents
    signs = np.array(np.meshgrid(*[(-1.0, 1.0)] * 3)).reshape(3, -1).T
    corners = centre + (signs * half) @ frame.T
    assert np.linalg.norm(corners[:, None] - part.vertices[None], axis=2).min(axis=1).max() < 1e-9
    # and MuJoCo places it there: a scene of the rotated box has its geom's corners on the part
    scene = build_scene(ObjectModel(name="rbox", source="test", mesh=part, density=500.0), GRIPPER, protocol="float")
    g = int(np.flatnonzero(scene.geom_role == ROLE_OBJECT)[0])
    assert scene.model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, scene.model.geom_quat[g])
    placed = scene.model.geom_pos[g] + (signs * scene.model.geom_size[g]) @ mat.reshape(3, 3).T
    assert np.linalg.norm(placed[:, None] - part.vertices[None], axis=2).min(axis=1).max() < 1e-6
    # a flat part (a 0.1 mm sheet) stays a mesh
    assert box_of_part(trimesh.creation.box([0.03, 0.02, 0.0001]).vertices, 0.0002) is None
    # a box with one corner cut off 1.5 mm along its edges, a cylinder and a capsule are not boxes
    corners = trimesh.creation.box([0.03, 0.03, 0.03]).vertices
    tip = np.argmax(corners.sum(axis=1))
    cut = np.vstack([np.delete(corners, tip, axis=0), corners[tip] - 0.0015 * np.eye(3)])
    assert box_of_part(cut, 0.0002) is None and box_of_part(cut, 0.002) is not None
    assert box_of_part(trimesh.creation.cylinder(0.02, 0.05).vertices, 0.0002) is None
    rounded = trimesh.creation.capsule(0.03, 0.01)
    assert box_of_part(rounded.vertices, 0.0002) is None


def test_the_l_bracket_is_two_boxes_and_a_scanned_box_stays_a_mesh():
    from opgrasp.planner.objects import resolve_object
    for name, boxes, meshes in (("l_bracket", 2, 0), ("tea_box", 0, 1)):
        scene = build_scene(resolve_object(f"everyday:{name}"), GRIPPER, protocol="float")
        m = scene.model
        types = m.geom_type[scene.geom_role == ROLE_OBJECT]
        assert (np.count_nonzero(types == mujoco.mjtGeom.mjGEOM_BOX),
                np.count_nonzero(types == mujoco.mjtGeom.mjGEOM_MESH)) == (boxes, meshes), name
    # the boxes fill the bracket: 2 x (10 x 30 x 70 mm and 10 x 30 x 120 mm), the L's volume
    obj = resolve_object("everyday:l_bracket")
    scene = build_scene(obj, GRIPPER, protocol="float")
    m = scene.model
    sizes = m.geom_size[scene.geom_role == ROLE_OBJECT]
    assert np.sum(8 * np.prod(sizes, axis=1)) == pytest.approx(obj.mesh.volume, rel=0.005)
    # and they stand where the parts are: every box corner on a vertex of its part (body frame = mesh frame)
    signs = np.array(np.meshgrid(*[(-1.0, 1.0)] * 3)).reshape(3, -1).T
    for g, (part, _) in zip(np.flatnonzero(scene.geom_role == ROLE_OBJECT), convex_parts(obj.mesh)):
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, m.geom_quat[g])
        corners = m.geom_pos[g] + (signs * m.geom_size[g]) @ rot.reshape(3, 3).T
        gap = np.linalg.norm(corners[:, None] - part[None], axis=2).min(axis=1).max()
        assert gap < 0.0002, gap
        assert np.all(obj.mesh.bounds[0] - 1e-6 <= corners) and np.all(corners <= obj.mesh.bounds[1] + 1e-6)
    # as meshes when asked
    plain = build_scene(obj, GRIPPER, dataclasses.replace(PhysicsConfig(), box_part_max_gap=None), protocol="float")
    assert np.all(plain.model.geom_type[plain.geom_role == ROLE_OBJECT] == mujoco.mjtGeom.mjGEOM_MESH)
