"""Voxel integration (5.1.2) and opposing-voxel pruning (5.1.3) on hand-made geometry."""
import numpy as np

from opgrasp.planner.config import PlannerConfig
from opgrasp.planner.gripper import Gripper
from opgrasp.planner.hough import CYLINDER, PLANE
from opgrasp.planner.opposing import find_opposing
from opgrasp.planner.voxels import voxelize


def _plates(gap, size=0.06, step=0.002):
    """Two parallel square plates at x = +-gap/2 with outward normals."""
    g = np.arange(-size / 2, size / 2 + 1e-9, step)
    yy, zz = np.meshgrid(g, g)
    face = np.column_stack([np.zeros(yy.size), yy.ravel(), zz.ravel()])
    pts = np.vstack([face + [gap / 2, 0, 0], face - [gap / 2, 0, 0]])
    nrm = np.vstack([np.tile([1.0, 0, 0], (len(face), 1)), np.tile([-1.0, 0, 0], (len(face), 1))])
    return pts, nrm


def _voxels(points, normals, labels=None):
    labels = np.zeros(len(points), int) if labels is None else labels
    return voxelize(points, normals, labels, np.zeros(len(points), int), np.array([[0, 0, 1.0]]),
                    points.mean(axis=0), PlannerConfig())


def test_voxels_of_a_flat_square_have_its_normal_and_count():
    pts, nrm = _plates(0.08, size=0.058)
    vox = _voxels(pts, nrm)
    assert 2 * 36 <= len(vox.occupied_centers) <= 2 * 49    # a 58 mm square covers 6-7 voxels a side
    np.testing.assert_allclose(np.abs(vox.normals[:, 0]), 1.0)
    np.testing.assert_allclose(vox.coherence, 1.0)
    # slivers at the square's border (a quarter of a full voxel's points or fewer) are dropped
    typical = 25
    assert vox.counts.min() >= 0.25 * typical and vox.counts.sum() >= 0.95 * len(pts)
    assert len(vox) >= 2 * 36


def test_edge_voxel_mixing_two_faces_is_dropped():
    a = np.column_stack([np.full(50, 0.004), np.linspace(0.001, 0.009, 50), np.full(50, 0.004)])
    b = np.column_stack([np.linspace(0.001, 0.009, 50), np.full(50, 0.004), np.full(50, 0.004)])
    pts = np.vstack([a, b])
    nrm = np.vstack([np.tile([1.0, 0, 0], (50, 1)), np.tile([0, 1.0, 0], (50, 1))])
    vox = voxelize(pts, nrm, np.zeros(100, int), np.zeros(100, int), np.array([[0, 0, 1.0]]),
                   np.full(3, 0.005), PlannerConfig.paper())
    assert len(vox) == 0 and len(vox.occupied_centers) == 1
    # per face group (issue 9, the default) the edge's two faces become two coherent voxels
    split = voxelize(pts, nrm, np.zeros(100, int), np.zeros(100, int), np.array([[0, 0, 1.0]]),
                     np.full(3, 0.005), PlannerConfig())
    assert len(split) == 2 and (split.counts == 50).all() and (split.keys == split.keys[0]).all()
    np.testing.assert_allclose(np.sort(np.abs(split.normals), axis=0), [[0, 0, 0], [1, 1, 0]], atol=1e-12)


def test_majority_label_wins():
    pts, nrm = _plates(0.08)
    labels = np.where(np.arange(len(pts)) % 3 == 0, CYLINDER, PLANE)
    vox = _voxels(pts, nrm, labels)
    assert (vox.labels == PLANE).all()


def test_plates_within_the_opening_are_kept_with_their_width():
    pts, nrm = _plates(0.08)
    vox = _voxels(pts, nrm)
    opp = find_opposing(vox, Gripper(), PlannerConfig())
    assert opp.keep.all()
    np.testing.assert_allclose(opp.depth, 0.08, atol=1e-6)
    partner = vox.centers[opp.partner]
    np.testing.assert_allclose(partner[:, 1:], vox.centers[:, 1:], atol=0.0126)


def test_plates_wider_than_the_opening_are_pruned():
    pts, nrm = _plates(0.12)
    opp = find_opposing(_voxels(pts, nrm), Gripper(), PlannerConfig())
    assert not opp.keep.any()


def test_same_facing_plates_are_pruned():
    pts, nrm = _plates(0.08)
    nrm = np.abs(nrm)                                # both faces point +x: nothing opposes
    opp = find_opposing(_voxels(pts, nrm), Gripper(), PlannerConfig())
    assert not opp.keep[_voxels(pts, nrm).centers[:, 0] > 0].any()


def test_first_pairs_is_the_lexsort_order_without_sorting():
    """The pruning's partner choice: per voxel the first of its pairs by (wide, thin, depth, b), as
    np.lexsort((b, d, thin, wide, a)) then np.unique(a) picks it, ties in depth included."""
    from opgrasp.planner.opposing import _first_pairs
    rng = np.random.default_rng(5)
    for trial in range(50):
        n, v = int(rng.integers(0, 200)), 15
        a = rng.integers(0, v, n)
        b = rng.permutation(500)[:n]
        d = rng.choice([0.01, 0.02, 0.03], n) if trial % 2 else rng.random(n)
        thin, wide = rng.random(n) < 0.3, rng.random(n) < 0.3
        order = np.lexsort((b, d, thin, wide, a))
        first = np.unique(a[order], return_index=True)[1]
        want = np.full(v, -1)
        want[a[order][first]] = order[first]
        np.testing.assert_array_equal(_first_pairs(a, b, d, thin, wide, v), want)
