"""The baseline's pre-grasp opening (issue 9): width + margin where the narrower plates clear the
cloud, else fully open; the batch gives it the paper planner's preset margin."""
import numpy as np
import pytest

from opgrasp.batch import planner_config
from opgrasp.planner.antipodal import AntipodalConfig, pregrasp_openings, sample_antipodal
from opgrasp.planner.cloud import OrientedCloud, sample_cloud
from opgrasp.planner.config import SamplingConfig
from opgrasp.planner.gripper import Gripper
from opgrasp.planner.objects import object_from_parts

GRIPPER = Gripper()       # plate: 100 mm opening, 8 mm thick plates, 25 x 50 mm pads


def _cloud(*points):
    p = np.array(points, dtype=float)
    return OrientedCloud(p, np.tile([1.0, 0.0, 0.0], (len(p), 1)))


def test_opening_is_width_plus_margin_where_the_narrower_plates_clear():
    pose = np.eye(4)[None]                     # closing axis x, pads at x = -/+ 20 mm
    faces = [(-0.02, 0, 0), (0.02, 0, 0)]
    # plates at 60 mm: their boxes span |x| in [30, 38] mm; a point at 45 mm lies beyond them
    assert pregrasp_openings(_cloud(*faces, (0.045, 0, 0)), pose, np.array([0.04]), GRIPPER, 0.02)[0] \
        == pytest.approx(0.06)
    # a point inside the +x plate's box at the narrower opening (x = 34 mm): fully open
    assert np.isinf(pregrasp_openings(_cloud(*faces, (0.034, 0.0, 0.01)), pose, np.array([0.04]), GRIPPER, 0.02)[0])
    # the same point beside the pad (y = 20 mm > 12.5 mm): clear
    assert pregrasp_openings(_cloud(*faces, (0.034, 0.02, 0.01)), pose, np.array([0.04]), GRIPPER, 0.02)[0] \
        == pytest.approx(0.06)
    # an 85 mm width + 20 mm is past the 100 mm opening: fully open; margin None: always open
    assert np.isinf(pregrasp_openings(_cloud(*faces), pose, np.array([0.085]), GRIPPER, 0.02)[0])
    assert np.isinf(pregrasp_openings(_cloud(*faces), pose, np.array([0.04]), GRIPPER, None)[0])


def test_baseline_grasps_on_a_cube_carry_width_plus_margin():
    cube = object_from_parts("cube", [{"type": "box", "size": [0.04, 0.04, 0.04], "pos": [0, 0, 0.02]}])
    cloud = sample_cloud(cube.mesh, SamplingConfig(normal_noise_sigma=0.0, position_noise_sigma=0.0), seed=0)
    config = AntipodalConfig(num_samples=100, num_approaches=4)
    open_ = sample_antipodal(cloud, GRIPPER, config=config, seed=1).grasps
    narrow = sample_antipodal(cloud, GRIPPER, config=AntipodalConfig(num_samples=100, num_approaches=4,
                                                                      pregrasp_margin=0.02), seed=1).grasps
    assert np.isinf(open_.openings).all()
    np.testing.assert_array_equal(open_.poses, narrow.poses)       # the same grasps, only the opening differs
    finite = np.isfinite(narrow.openings)
    assert finite.mean() > 0.9         # a noise-free lone cube: nothing but its faces near the plates (0.96)
    np.testing.assert_allclose(narrow.openings[finite], narrow.widths[finite] + 0.02)


def test_batch_gives_the_baseline_the_presets_margin():
    assert planner_config("antipodal", seed=0, support=True, preset="everyday").pregrasp_margin == pytest.approx(0.02)
    assert planner_config("antipodal", seed=0, support=True, preset="paper").pregrasp_margin is None
