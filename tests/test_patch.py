"""Issue 9: the curvature-aware torque radius (planner/patch.py) on shapes of known curvature."""
import dataclasses

import numpy as np
import pytest
import trimesh

from opgrasp.planner.cloud import sample_cloud
from opgrasp.planner.config import PlannerConfig, SamplingConfig
from opgrasp.planner.gripper import Gripper
from opgrasp.planner.patch import ellipse_torque_radius, pad_shapes, torque_radius

GRIPPER = Gripper()
CONFIG = PlannerConfig()
R = 0.03                                   # m, radius of the sphere and the cylinder
FULL = np.full((1, 2), 0.9 * GRIPPER.pad_area)   # a band reading 0.9 of each pad


def _cloud(mesh, noise=True, seed=0):
    """The paper's density (~10 points per cm^2) and, by default, its noise."""
    sampling = SamplingConfig(points_count=int(mesh.area * 1e5))
    if not noise:
        sampling = dataclasses.replace(sampling, normal_noise_sigma=0.0, position_noise_sigma=0.0)
    return sample_cloud(mesh, sampling, seed=seed)


def _shapes(mesh, pose=np.eye(4), width=2 * R, noise=True):
    cloud = _cloud(mesh, noise)
    return pad_shapes(pose[None], np.array([width]), cloud.points, cloud.normals, GRIPPER, CONFIG)


def test_ellipse_torque_radius_is_the_disc_radius_for_a_disc_and_2a_over_pi_for_a_line():
    assert ellipse_torque_radius(0.01, 0.01) == pytest.approx(0.01, rel=1e-12)
    # mean distance over a uniform ellipse squashed to a line: 4a / (3 pi); R = 3/2 of it
    assert ellipse_torque_radius(0.01, 0.0) == pytest.approx(2 * 0.01 / np.pi, rel=0.01)


@pytest.mark.parametrize("noise, tol", [(False, 0.05), (True, 0.25)])
def test_a_sphere_reads_its_curvature_twice_on_both_pads(noise, tol):
    s = _shapes(trimesh.creation.icosphere(5, R), noise=noise)
    assert np.allclose(s["curvature"], 1 / R, rtol=tol), s["curvature"]


def test_a_spheres_torque_radius_is_where_it_stays_within_the_conforming_depth():
    s = _shapes(trimesh.creation.icosphere(5, R))
    r = torque_radius(s["curvature"], s["extent"], FULL, CONFIG)[0]
    conform = np.sqrt(2 * CONFIG.patch_depth * R)           # 2.4 mm at delta 0.1 mm
    assert r == pytest.approx(conform, rel=0.25)
    assert r < 0.3 * np.sqrt(FULL[0, 0] / np.pi)            # far below the band's disc


def test_a_cylinder_is_curved_across_its_axis_and_straight_along_it():
    # axis along z = the approach: the pads lie along a straight line of the surface
    s = _shapes(trimesh.creation.cylinder(R, 0.12, sections=256))
    kappa = s["curvature"][0]                                # (2 pads, ascending)
    assert np.all(np.abs(kappa[:, 0]) < 0.15 / R) and np.allclose(kappa[:, 1], 1 / R, rtol=0.25)


def test_a_cylinder_held_along_its_axis_keeps_a_line_and_across_loses_it():
    cyl = trimesh.creation.cylinder(R, 0.12, sections=256)
    along = _shapes(cyl)
    pose = np.eye(4)                                         # approach z along world y, y = z x x along -z:
    pose[:3, 1], pose[:3, 2] = (0, 0, -1), (0, 1, 0)         # the pad's 25 mm width along the axis
    across = _shapes(cyl, pose=pose)
    r_along = torque_radius(along["curvature"], along["extent"], FULL, CONFIG)[0]
    r_across = torque_radius(across["curvature"], across["extent"], FULL, CONFIG)[0]
    sphere = _shapes(trimesh.creation.icosphere(5, R))
    r_sphere = torque_radius(sphere["curvature"], sphere["extent"], FULL, CONFIG)[0]
    # a line contact of ~50 mm (along) or ~25 mm (across) resists like ~0.64 of its half-length
    assert r_along > r_across > 2 * r_sphere
    assert r_along == pytest.approx(ellipse_torque_radius(GRIPPER.finger_length / 2, 0.0), rel=0.3)


def test_a_flat_face_keeps_the_bands_disc():
    s = _shapes(trimesh.creation.box((2 * R, 0.06, 0.08)))
    assert np.all(np.abs(s["curvature"]) < 3.0)              # 1 / m: noise, R > 0.3 m
    old = np.sqrt(FULL.min() / np.pi)
    assert torque_radius(s["curvature"], s["extent"], FULL, CONFIG)[0] == pytest.approx(old, rel=0.02)


def test_a_pad_without_enough_points_keeps_the_area_model_and_the_floor_holds():
    curv = np.array([[[np.nan, np.nan], [1e4, 1e4]]])        # no fit; a needle point
    ext = np.array([[[np.nan, np.nan], [0.01, 0.01]]])
    areas = np.array([[4e-4, 4e-4]])
    assert torque_radius(curv[:, :1].repeat(2, 1), ext[:, :1].repeat(2, 1), areas, CONFIG)[0] == pytest.approx(
        np.sqrt(4e-4 / np.pi))
    assert torque_radius(curv, ext, areas, CONFIG)[0] == pytest.approx(CONFIG.patch_min_radius)


def test_the_paper_preset_keeps_the_area_models_margin():
    from opgrasp.planner.objects import load_builtin
    from opgrasp.planner.pipeline import plan_cloud
    from opgrasp.planner.rank import hold_margin
    assert PlannerConfig.paper().hold_curvature is False
    box = load_builtin("box")
    cloud = sample_cloud(box.mesh, SamplingConfig(points_count=box.points_count), seed=0)
    config = PlannerConfig.paper(support_plane=(0.0, 0.0, 1.0, 0.0))
    res = plan_cloud(cloud, config=config, center_of_mass=box.center_of_mass, mass=box.mass)
    c, i = res.candidates, res.index
    area_model = hold_margin(c.poses[i], c.areas[i], box.center_of_mass, box.mass, GRIPPER, config, c.backoff[i])
    assert len(i) and np.array_equal(res.hold, area_model)


def test_the_switch_lowers_a_spheres_margin_only():
    from opgrasp.planner.pipeline import plan_cloud
    sphere = trimesh.creation.icosphere(4, R)
    cloud = _cloud(sphere)
    table = (0.0, 0.0, 1.0, -R)
    run = lambda on: plan_cloud(cloud, config=PlannerConfig(support_plane=table, hold_curvature=on, min_hold_margin=None),
                                center_of_mass=np.array([0.0, 0.015, 0.0]), mass=1.0)   # a weighted ball
    on, off = run(True), run(False)
    a, b = np.argsort(on.index), np.argsort(off.index)       # the ranking uses the margin: align by candidate
    assert np.array_equal(on.index[a], off.index[b]) and len(a)
    h_on, h_off = on.hold[a], off.hold[b]
    torque = h_off < h_off.max() - 1e-9                      # where the pull margin does not bind
    assert np.all(h_on <= h_off + 1e-12) and torque.sum() > 10 and np.median(h_on[torque] / h_off[torque]) < 0.5


def test_curv_study_scores_known_rows():
    from opgrasp.experiments.curv_study import auc, margins, score
    assert auc(np.array([0.1, 0.4, 0.35, 0.8]), np.array([False, True, False, True])) == 1.0
    assert auc(np.array([1.0, 1.0]), np.array([True, False])) == 0.5
    # one grasp on a flat pad pair and one on a 30 mm ball: 1 kg, 1 N of friction, a 10 mm lever
    flat = {"curvature": [[0.0, 0.0]] * 2, "extent": [[0.01, 0.01]] * 2, "error": [[0.1, 0.1]] * 2}
    ball = {"curvature": [[1 / R, 1 / R]] * 2, "extent": [[0.01, 0.01]] * 2, "error": [[0.1, 0.1]] * 2}
    rows = [{"object": "a", "mass": 1.0, "friction": 1.0, "lever": 0.01, "pad_areas": [np.pi * 1e-4] * 2,
             "success": ok, **shape} for ok, shape in ((True, flat), (False, ball))]
    area = 2 * (2 / 3) * 1.0 * 0.01 / (9.81 * 0.01)          # R = 10 mm from the area
    assert margins(rows, None) == pytest.approx([area, area])
    h = margins(rows, 1e-4)
    assert h[0] == pytest.approx(area) and h[1] == pytest.approx(area * np.sqrt(2e-4 * R) / 0.01, rel=0.02)
    assert score(rows, h, threshold=area / 2, keep=1)["mean"] == 1.0   # only the flat grasp passes
