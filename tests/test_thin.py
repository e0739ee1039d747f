"""Issue 9: thin walls, slabs, narrow handles; the torque-aware ranking; the paper preset.

Planner steps on hand-made geometry with known answers, then physics: a slab on the table, a
thin-walled cup and a head-heavy hammer are planned and lifted in MuJoCo.
"""
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from opgrasp.planner.config import PlannerConfig
from opgrasp.planner.gripper import Gripper
from opgrasp.planner.objects import object_from_parts
from opgrasp.planner.offer import area_accepted, offered_areas
from opgrasp.planner.opposing import find_opposing
from opgrasp.planner.rank import com_distance, hold_margin, score_grasps
from opgrasp.planner.voxels import face_groups, voxelize

GRIPPER = Gripper()
TABLE = (0.0, 0.0, 1.0, 0.0)


def _wall(gap, size=0.06, step=0.002):
    """Both faces of a wall `gap` thick (normals +-x), centred in one 10 mm voxel column."""
    g = np.arange(-size / 2, size / 2 + 1e-9, step)
    yy, zz = np.meshgrid(g, g)
    face = np.column_stack([np.zeros(yy.size), yy.ravel(), zz.ravel()])
    pts = np.vstack([face + [gap / 2, 0, 0], face - [gap / 2, 0, 0]])
    nrm = np.repeat([[1.0, 0, 0], [-1.0, 0, 0]], len(face), axis=0)
    return pts, nrm


def _voxelize(pts, nrm, config):
    n = len(pts)
    return voxelize(pts, nrm, np.zeros(n, int), np.zeros(n, int), np.array([[0, 0, 1.0]]),
                    np.zeros(3), config)


# ----------------------------------------------------------------------------- voxels
def test_both_faces_of_a_2mm_wall_survive_as_opposing_voxels():
    pts, nrm = _wall(0.002)
    vox = _voxelize(pts, nrm, PlannerConfig())
    assert np.isclose(np.abs(vox.normals[:, 0]), 1.0).all()
    plus, minus = (vox.normals[:, 0] > 0).sum(), (vox.normals[:, 0] < 0).sum()
    assert plus == minus >= 36                        # a 60 mm square: >= 6 x 6 voxels per face
    opp = find_opposing(vox, GRIPPER, PlannerConfig())
    assert opp.keep.all()
    np.testing.assert_allclose(opp.depth, 0.002, atol=1e-9)
    assert (vox.normals[opp.partner, 0] == -vox.normals[:, 0]).all()


def test_paper_preset_cancels_the_2mm_wall_as_main_did():
    pts, nrm = _wall(0.002)
    assert len(_voxelize(pts, nrm, PlannerConfig.paper())) == 0     # |n1 + n2| = 0: incoherent


def test_face_groups_separate_opposed_and_perpendicular_faces():
    nrm = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 0, 1.0], [0, 0, -1.0], [0.99, 0.1, 0]] * 10)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    g = face_groups(nrm)
    assert len(set(g[:4])) == 4 and g[4] == g[0]


# ----------------------------------------------------------------------------- offer
def _bar_points(height=0.0146, thick=0.010, step=0.0005):
    """A bar along y (60 mm), `height` along z from 0.2 mm, `thick` along x: its two x faces."""
    y = np.arange(-0.03, 0.03 + 1e-9, step)
    z = np.arange(0.0002, 0.0002 + height + 1e-9, step)
    yy, zz = np.meshgrid(y, z)
    face = np.column_stack([np.zeros(yy.size), yy.ravel(), zz.ravel()])
    pts = np.vstack([face + [thick / 2, 0, 0], face - [thick / 2, 0, 0]])
    nrm = np.repeat([[1.0, 0, 0], [-1.0, 0, 0]], len(face), axis=0)
    return pts, nrm, thick


def test_offered_area_of_a_15mm_bar_is_15_by_25_mm2():
    from scipy.spatial import cKDTree

    from opgrasp.planner.contact import pad_contact_areas
    pts, nrm, thick = _bar_points()
    pose = np.eye(4)[None]                            # closing along x, approach z, pad width along y
    tree = cKDTree(pts)
    offered = offered_areas(pose, np.array([thick]), pts, tree, GRIPPER)
    assert offered[0] == pytest.approx(0.015 * 0.025, rel=1e-9)     # 3 x 5 cells of 5 mm
    z, x = pose[:, :3, 2], pose[:, :3, 0]
    areas = pad_contact_areas(pose[:, :3, 3], x, np.array([thick]), z, np.cross(x, z), np.zeros(1),
                              pts, nrm, tree, GRIPPER, PlannerConfig())[:, 0]
    np.testing.assert_allclose(areas, [[0.015 * 0.025] * 2])         # the pads touch all it offers
    assert area_accepted(areas, pose, np.array([thick]), pts, tree, GRIPPER, PlannerConfig())[0]
    assert not area_accepted(areas, pose, np.array([thick]), pts, tree, GRIPPER, PlannerConfig.paper())[0]


# ----------------------------------------------------------------------------- ranking
def test_hold_margin_is_friction_torque_over_weight_torque():
    pose = np.eye(4)[None].repeat(2, axis=0)
    com = np.array([0.0, 0.1, 0.0])                  # 0.1 m from the first pose's closing axis (x)
    pose[1, :3, 3] = com                             # the second closes through it
    areas = np.full((2, 2), np.pi * 0.01 ** 2)        # discs of radius 10 mm
    np.testing.assert_allclose(com_distance(pose, com), [0.1, 0.0])
    hold = hold_margin(pose, areas, com, 1.0, GRIPPER, PlannerConfig())
    torque = 2 * (2 / 3) * 1.0 * 20.0 * 0.01 / (1.0 * 9.81 * 0.1)    # 0.272
    np.testing.assert_allclose(hold, [torque, 2 * 20.0 / 9.81])       # the second: the pull limits
    scores = score_grasps(pose, areas, com, GRIPPER, PlannerConfig(), mass=1.0)
    assert scores[1] > scores[0]


def test_paper_preset_keeps_the_linear_com_term():
    pose = np.eye(4)[None]
    com = np.array([0.0, 0.05, 0.0])
    c = PlannerConfig.paper()
    s = score_grasps(pose, np.full((1, 2), GRIPPER.pad_area), com, GRIPPER, c)
    reach = (1 + pose[0, :3, 2] @ np.array(c.preferred_approach)) / 2
    assert s[0] == pytest.approx(0.4 * 1.0 + 0.3 * 0.5 + 0.3 * reach)


# ----------------------------------------------------------------------------- paper preset
def test_paper_preset_gives_mains_builtin_stats_and_grasps():
    """Recorded on main at seed 0 (tests/data/make_paper_mode_builtins.py) before issue 9."""
    import importlib.util
    path = Path(__file__).parent / "data" / "make_paper_mode_builtins.py"
    recorded = json.loads((path.parent / "paper_mode_builtins.json").read_text())
    spec = importlib.util.spec_from_file_location("fp", path)
    fp = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(fp)
    assert fp.fingerprint() == recorded


# ----------------------------------------------------------------------------- physics
def _box(name, size, density):
    return object_from_parts(name, [{"type": "box", "size": list(size), "pos": [0, 0, size[2] / 2]}],
                             density=density)


def _plan_and_lift(obj, top=1, config=PlannerConfig()):
    from opgrasp.planner.cloud import sample_cloud
    from opgrasp.planner.config import SamplingConfig
    from opgrasp.planner.pipeline import plan_cloud
    from opgrasp.sim import simulate
    cloud = sample_cloud(obj.mesh, SamplingConfig(), seed=0)
    result = plan_cloud(cloud, GRIPPER, dataclasses.replace(config, support_plane=TABLE),
                        center_of_mass=obj.center_of_mass, mass=obj.mass)
    grasps = result.grasps
    trials = simulate(grasps, obj, GRIPPER, protocol="table", top=top) if len(grasps) else []
    return result, trials


def test_phone_like_8mm_slab_lifts_from_the_table():
    phone = _box("phone8", (0.07, 0.14, 0.008), 1900.0)
    result, trials = _plan_and_lift(phone)
    assert result.stats["candidates"] >= 1
    assert trials[0]["outcome"] == "lifted", trials[0]
    paper, _ = _plan_and_lift(phone, top=1, config=PlannerConfig.paper())
    assert paper.stats["candidates"] == 0            # main's planner found none


def test_flat_7mm_bar_lifts_from_the_table():
    bar = _box("bar7", (0.025, 0.18, 0.007), 2700.0)
    result, trials = _plan_and_lift(bar, top=3)
    assert sum(t["outcome"] == "lifted" for t in trials) >= 2, trials


@pytest.mark.slow
def test_2mm_walled_cup_is_grasped_across_its_wall_or_body_and_lifts():
    from opgrasp.planner.everyday import load_everyday
    cup = load_everyday("paper_cup")                  # tapered, 2 mm wall (assets/objects/everyday)
    result, trials = _plan_and_lift(cup, top=3)
    assert result.stats["candidates"] >= 1
    assert trials[0]["outcome"] == "lifted", trials[0]
    width = result.grasps.widths[0]
    assert width < 0.01 or width > 0.05               # across the wall, or across the body


def _hammer(density=3000.0):
    """An 18 mm square handle along y (200 mm) with a 110 x 35 x 30 mm head at +y: the head holds
    64 % of the mass, so the centre of mass sits on the handle 25 mm from the head."""
    return object_from_parts("hammer", [
        {"type": "box", "size": [0.018, 0.20, 0.018], "pos": [0.0, 0.0, 0.009]},
        {"type": "box", "size": [0.11, 0.035, 0.03], "pos": [0.0, 0.1175, 0.015]}], density=density)


def test_head_heavy_hammer_is_grasped_near_its_centre_of_mass_not_at_the_handle_end():
    from opgrasp.sim import simulate
    hammer = _hammer()
    # The ranking alone: the hold test (tests/test_accept.py) would reject the handle-end grasps.
    result, trials = _plan_and_lift(hammer, top=1, config=PlannerConfig(min_hold_margin=None))
    grasps = result.grasps
    dist = com_distance(grasps.poses, hammer.center_of_mass)
    assert dist[0] < 0.04, dist[0]                   # on the head or the handle beside it
    assert trials[0]["outcome"] == "lifted", trials[0]
    end = int(np.argmax(dist))                        # the accepted grasp farthest out on the handle
    assert dist[end] > 0.1 and grasps.scores[end] < grasps.scores[0]
    far = simulate(grasps.subset(np.array([end])), hammer, GRIPPER, protocol="table")[0]
    assert far["outcome"] != "lifted", far


def test_default_planner_moves_with_the_input():
    """Per-face voxels use the normals' principal axes: a rotated cloud gives rotated candidates."""
    from opgrasp.planner.cloud import sample_cloud
    from opgrasp.planner.config import SamplingConfig
    from opgrasp.planner.objects import load_builtin
    from opgrasp.planner.pipeline import plan_cloud
    box = load_builtin("box")
    cloud = sample_cloud(box.mesh, SamplingConfig(points_count=8400), seed=0)
    t = np.eye(4)
    t[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    t[:3, 3] = [0.3, -0.2, 0.1]
    a = plan_cloud(cloud, center_of_mass=box.center_of_mass, mass=box.mass)
    b = plan_cloud(cloud.transformed(t), center_of_mass=t[:3, :3] @ box.center_of_mass + t[:3, 3], mass=box.mass)
    assert abs(len(a.grasps) - len(b.grasps)) <= 0.05 * len(a.grasps) and len(a.grasps) > 100
    expected = np.einsum("ij,kjl->kil", t, a.grasps.poses)
    d = np.linalg.norm(b.grasps.poses[:, None, :3, 3] - expected[None, :, :3, 3], axis=2)
    axes = np.einsum("kij,lij->kl", b.grasps.poses[:, :3, :3], expected[:, :3, :3])
    assert ((d < 1e-3) & (axes > 3 - 1e-6)).any(axis=1).mean() >= 0.95


def test_a_wall_thinner_than_the_noise_gives_no_negative_width_and_the_file_reads_back(tmp_path):
    # seed 0: two faces of the espresso cup's wall pair with swapped centroids (read -1.5 mm before)
    from opgrasp.planner.everyday import load_everyday
    from opgrasp.planner.grasps import read_grasp_file
    from opgrasp.planner.pipeline import plan
    job = plan(load_everyday("espresso_cup"), seed=0, support_below=True)
    assert len(job.grasps) > 0 and job.grasps.widths.min() >= 0.0
    path = tmp_path / "cup.grasps.json"
    job.write(path)
    assert len(read_grasp_file(path)[1].widths) == len(job.grasps)
