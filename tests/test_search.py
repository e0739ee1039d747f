"""Candidate search (5.2), contact area and ranking on the builtin objects: known geometry, known answers."""
from dataclasses import replace

import numpy as np
import pytest

from opgrasp.errors import OpgraspError

from opgrasp.planner.cloud import OrientedCloud, sample_cloud
from opgrasp.planner.config import PlannerConfig, SamplingConfig
from opgrasp.planner.gripper import Gripper
from opgrasp.planner.objects import load_builtin, object_from_parts
from opgrasp.planner.pipeline import plan_cloud

GRIPPER = Gripper()
VOXEL = PlannerConfig().voxel_size


def _pads(grasps):
    x, t, w = grasps.poses[:, :3, 0], grasps.poses[:, :3, 3], grasps.widths
    return t - x * (w / 2)[:, None], t + x * (w / 2)[:, None]


def test_box_candidates_close_along_a_face_normal_with_pads_on_opposite_faces(paper_plans):
    obj, res = paper_plans("box")
    g = res.grasps
    assert len(g) > 50
    x = g.poses[:, :3, 0]
    # closing axis within 10 deg of a box face normal: the graspable pair is the 8 cm x faces
    assert (np.abs(x[:, 0]) >= np.cos(np.radians(10))).all()
    pad0, pad1 = _pads(g)
    assert (np.abs(np.abs(pad0[:, 0]) - 0.04) <= VOXEL).all()
    assert (np.abs(np.abs(pad1[:, 0]) - 0.04) <= VOXEL).all()
    assert (np.sign(pad0[:, 0]) == -np.sign(pad1[:, 0])).all()
    np.testing.assert_allclose(g.widths, 0.08, atol=VOXEL)


def test_poses_are_rigid_and_follow_the_frame_convention(paper_plans):
    _, res = paper_plans("box")
    r = res.grasps.poses[:, :3, :3]
    np.testing.assert_allclose(np.einsum("kji,kjl->kil", r, r), np.broadcast_to(np.eye(3), r.shape), atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-9)
    np.testing.assert_allclose(res.grasps.poses[:, 3], np.broadcast_to([0, 0, 0, 1.0], (len(r), 4)))


def test_accepted_poses_pass_the_area_threshold_and_are_ranked(paper_plans):
    _, res = paper_plans("box")
    g = res.grasps
    assert (g.contact_area >= PlannerConfig().min_contact_area_frac * GRIPPER.pad_area).all()
    assert (np.diff(g.scores) <= 1e-12).all()
    # default ranking prefers approaching from above (-z of the object frame)
    assert g.poses[0][2, 2] < -0.9


def test_cylinder_wider_than_the_opening_gets_no_candidate_across_its_diameter():
    obj = object_from_parts("wide", [{"type": "cylinder", "radius": 0.06, "height": 0.08, "pos": [0, 0, 0.04]}])
    cloud = sample_cloud(obj.mesh, SamplingConfig(points_count=10800), seed=0)
    res = plan_cloud(cloud, center_of_mass=obj.center_of_mass)
    g = res.grasps
    # only cap-to-cap grasps (8 cm apart) remain: closing axis along the cylinder's axis
    assert len(g) > 0
    assert (np.abs(g.poses[:, 2, 0]) >= np.cos(np.radians(10))).all()


def test_tall_wide_cylinder_gets_no_candidate_at_all():
    obj = object_from_parts("wide", [{"type": "cylinder", "radius": 0.06, "height": 0.14, "pos": [0, 0, 0.07]}])
    cloud = sample_cloud(obj.mesh, SamplingConfig(points_count=10800), seed=0)
    assert len(plan_cloud(cloud, center_of_mass=obj.center_of_mass).grasps) == 0


def test_stacked_cylinders_no_candidate_on_the_lower_one(paper_plans):
    _, res = paper_plans("stacked-cylinders")
    pad0, pad1 = _pads(res.grasps)
    assert len(res.grasps) > 10
    for pad in (pad0, pad1):
        assert (pad[:, 2] > 0.11).all()
        assert (np.hypot(pad[:, 0], pad[:, 1]) < 0.025 + VOXEL).all()


def test_box_quadric_no_candidate_on_the_quadric_part(paper_plans):
    _, res = paper_plans("box-quadric")
    pad0, pad1 = _pads(res.grasps)
    assert len(res.grasps) > 10
    assert (pad0[:, 2] <= 0.08 + VOXEL / 2).all() and (pad1[:, 2] <= 0.08 + VOXEL / 2).all()


def test_sphere_reads_clearly_less_contact_than_a_box_face(paper_plans):
    _, sphere = paper_plans("sphere", noise=False)
    _, box = paper_plans("box", noise=False)
    on_sphere = np.median(sphere.candidates.areas.min(axis=1))
    on_face = np.percentile(box.candidates.areas.min(axis=1), 90)
    assert on_sphere < 0.7 * GRIPPER.pad_area
    assert on_face - on_sphere > 0.25 * GRIPPER.pad_area


def test_paper_search_gives_the_sphere_no_candidate_because_the_palm_would_hit_it():
    # every sphere grasp closes through the centre, so the 8 cm ball reaches past the 5 cm pads
    obj = load_builtin("sphere")
    cloud = sample_cloud(obj.mesh, SamplingConfig(points_count=8400), seed=0)
    res = plan_cloud(cloud, config=PlannerConfig.paper(backoff=(0.0,)))
    assert len(res.grasps) == 0 and res.stats["rejected"]["palm"] > 0


def test_backing_off_grasps_the_sphere_with_the_plate_tips(paper_plans):
    _, res = paper_plans("sphere")
    g = res.grasps
    assert len(g) > 0 and res.stats["candidates_backed_off"] == len(g)
    # the centre of the ball lies ahead of the pad centre along the approach: contact near the tips
    ahead = np.einsum("ij,ij->i", np.array([0, 0, 0.04]) - g.poses[:, :3, 3], g.poses[:, :3, 2])
    assert (ahead >= 0.25 * GRIPPER.finger_length - 0.003).all()     # 3 mm: the voxel's noise


def test_backing_off_adds_grasps_on_a_low_box_on_a_table_and_plates_stay_above_it():
    from opgrasp.planner.search import hand_corners
    obj = object_from_parts("tray", [{"type": "box", "size": [0.07, 0.12, 0.03], "pos": [0, 0, 0.015]}])
    cloud = sample_cloud(obj.mesh, SamplingConfig(points_count=6000), seed=0)
    table = PlannerConfig.paper(support_plane=(0.0, 0.0, 1.0, 0.0))
    paper = plan_cloud(cloud, config=replace(table, backoff=(0.0,)), center_of_mass=obj.center_of_mass)
    ours = plan_cloud(cloud, config=table, center_of_mass=obj.center_of_mass)
    # the paper's poses centre the 5 cm plates on contacts 0-3 cm high: only side approaches with
    # the plate's 2.5 cm side upright fit; backing off adds approaches from above
    assert len(ours.grasps) >= len(paper.grasps) + 10
    assert ours.stats["candidates_backed_off"] >= 10
    assert (ours.grasps.poses[:, 2, 2] < -0.9).sum() > 0 == (paper.grasps.poses[:, 2, 2] < -0.9).sum()
    corners = hand_corners(ours.grasps.poses, GRIPPER)
    assert (corners[:, :, 2] >= table.support_margin - 1e-9).all()


def test_contact_area_of_a_flat_face_is_nearly_the_whole_pad(paper_plans):
    _, res = paper_plans("box", noise=False)
    full = res.candidates.areas.max()
    assert 0.9 * GRIPPER.pad_area <= full <= GRIPPER.pad_area


def test_same_seed_same_grasps_other_seed_other_grasps(paper_plans):
    _, a = paper_plans("box", seed=0)
    obj, _ = paper_plans("box")
    b = plan_cloud(sample_cloud(obj.mesh, SamplingConfig(points_count=8400), seed=0),
                   config=PlannerConfig.paper(), center_of_mass=obj.center_of_mass)
    np.testing.assert_array_equal(a.grasps.poses, b.grasps.poses)
    np.testing.assert_array_equal(a.grasps.contact_areas, b.grasps.contact_areas)
    _, c = paper_plans("box", seed=1)
    assert len(c.grasps) != len(a.grasps) or not np.array_equal(c.grasps.poses, a.grasps.poses)


@pytest.mark.parametrize("angle", [90.0, 180.0])
def test_moving_the_input_moves_the_candidates(paper_plans, angle):
    obj, res = paper_plans("box")
    c, s = np.cos(np.radians(angle)), np.sin(np.radians(angle))
    t = np.eye(4)
    t[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    t[:3, 3] = [0.3, -0.2, 0.1]
    moved = plan_cloud(res.cloud.transformed(t), config=PlannerConfig.paper(),
                       center_of_mass=t[:3, :3] @ obj.center_of_mass + t[:3, 3])
    expected = np.einsum("ij,kjl->kil", t, res.grasps.poses)
    got = moved.grasps.poses
    assert abs(len(got) - len(expected)) <= 0.05 * len(expected)
    # every moved candidate matches a transformed original (centre within 1 mm, same axes)
    d = np.linalg.norm(got[:, None, :3, 3] - expected[None, :, :3, 3], axis=2)
    axes = np.einsum("kij,lij->kl", got[:, :3, :3], expected[:, :3, :3])   # trace of R_a^T R_b
    match = (d < 1e-3) & (axes > 3 - 1e-6)
    assert match.any(axis=1).mean() >= 0.95


def test_cloud_validation_rejects_bad_points():
    from opgrasp.errors import OpgraspError
    with pytest.raises(OpgraspError, match="empty"):
        OrientedCloud(np.zeros((0, 3)), np.zeros((0, 3)))
    with pytest.raises(OpgraspError, match="NaN"):
        OrientedCloud(np.full((5, 3), np.nan), np.ones((5, 3)))
    with pytest.raises(OpgraspError, match="zero length"):
        OrientedCloud(np.ones((5, 3)), np.zeros((5, 3)))
    with pytest.raises(OpgraspError, match="N x 6"):
        OrientedCloud(np.ones((5, 2)), np.ones((5, 2)))


def test_no_plate_closes_through_a_knob_between_the_open_plate_and_the_face():
    knob = np.array([0.035, 0.0, 0.04])
    obj = object_from_parts("knobbed", [{"type": "box", "size": [0.05, 0.08, 0.08], "pos": [0, 0, 0.04]},
                                        {"type": "box", "size": [0.02, 0.02, 0.02], "pos": knob.tolist()}])
    cloud = sample_cloud(obj.mesh, SamplingConfig(points_count=8400), seed=0)
    res = plan_cloud(cloud, center_of_mass=obj.center_of_mass, keep_rejected=True)
    g = res.grasps
    local = np.einsum("kji,kj->ki", g.poses[:, :3, :3], knob - g.poses[:, :3, 3])
    in_sweep = ((np.abs(local[:, 0]) > g.widths / 2 + 0.01) & (np.abs(local[:, 0]) < GRIPPER.max_opening / 2)
                & (np.abs(local[:, 1]) <= GRIPPER.finger_width / 2) & (np.abs(local[:, 2]) <= GRIPPER.finger_length / 2))
    assert in_sweep.any()                                     # such poses are searched ...
    assert not (in_sweep & g.accepted).any()                  # ... and none is accepted


def test_closing_sweep_hits_an_obstacle_between_face_and_open_plate():
    from opgrasp.planner.search import hand_clearance
    pose = np.eye(4)[None]
    inside = np.array([[0.043, 0.0, 0.0]])      # 1.3 cm past a 6 cm grasp's face, inside the 10 cm opening
    assert hand_clearance(pose, inside, GRIPPER, 0.005) == 0                      # approach alone: clear
    assert hand_clearance(pose, inside, GRIPPER, 0.005, np.array([0.06])) == 4    # closing: plate hit
    near_face = np.array([[0.034, 0.0, 0.0]])   # within 2 x margin of the face: the object's own surface
    assert hand_clearance(pose, near_face, GRIPPER, 0.005, np.array([0.06])) == 0


def test_not_rigid_flags_nan_shear_mirror_and_bottom_row_and_nothing_else():
    from opgrasp.planner.grasps import not_rigid
    from opgrasp.sim.batch import check_poses
    good = np.eye(4)
    good[:3, 3] = (0.1, -0.2, 0.3)
    c, s = np.cos(0.7), np.sin(0.7)
    good[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    nan, shear, mirror, bottom = good.copy(), good.copy(), good.copy(), good.copy()
    nan[0, 3] = np.nan
    shear[0, 1] += 0.1
    mirror[:3, 0] *= -1
    bottom[3, 0] = 0.1
    assert not_rigid(np.stack([good, nan, shear, mirror, bottom])).tolist() == [False, True, True, True, True]
    check_poses(good[None])                                   # the simulator's guard shares the rule
    with pytest.raises(OpgraspError, match="1 grasp poses are not rigid 4x4 transforms \\(first: index 0\\)"):
        check_poses(mirror[None])
