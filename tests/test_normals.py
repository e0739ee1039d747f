"""Normal estimation for raw clouds: known geometry gives known normals, pointing outward."""
import numpy as np
import pytest
import trimesh

from opgrasp.errors import OpgraspError
from opgrasp.planner.cloud import sample_cloud
from opgrasp.planner.config import SamplingConfig
from opgrasp.planner.normals import NormalConfig, estimate_normals, load_raw_cloud
from opgrasp.planner.objects import load_builtin

NOISE_FREE = SamplingConfig(points_count=8400, normal_noise_sigma=0.0, position_noise_sigma=0.0)


def _angles_deg(a, b):
    return np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", a, b), -1.0, 1.0)))


def _box_edge_distance(points, centre, extents):
    """m, each surface point's distance to the nearest edge of an axis-aligned box."""
    q = np.abs(points - centre)
    gap = np.asarray(extents) / 2 - q            # per axis: 0 on the point's own face
    on_face = np.argmin(gap, axis=1)
    gap[np.arange(len(q)), on_face] = np.inf
    return gap.min(axis=1)


@pytest.fixture(scope="module")
def box_cloud():
    return sample_cloud(load_builtin("box").mesh, NOISE_FREE, seed=3)


def test_noise_free_box_recovers_face_normals_within_two_degrees_away_from_edges(box_cloud):
    est = estimate_normals(box_cloud.points, k=16)
    interior = _box_edge_distance(box_cloud.points, [0, 0, 0.08], [0.08, 0.12, 0.16]) > 0.01
    assert interior.mean() > 0.6
    err = _angles_deg(est.normals, box_cloud.normals)[interior]
    assert np.percentile(err, 99) < 2.0, np.percentile(err, 99)


def test_noise_free_box_normals_all_point_outward(box_cloud):
    est = estimate_normals(box_cloud.points, k=16)
    # Even the edge points, tilted towards the neighbouring face, keep the outward side.
    assert (np.einsum("ij,ij->i", est.normals, box_cloud.normals) > 0).all()


def test_estimated_points_are_the_input_points_in_order(box_cloud):
    est = estimate_normals(box_cloud.points)
    np.testing.assert_array_equal(est.points, box_cloud.points)
    np.testing.assert_allclose(np.linalg.norm(est.normals, axis=1), 1.0)


def test_sphere_normals_are_radial_and_outward():
    sphere = load_builtin("sphere").mesh
    cloud = sample_cloud(sphere, NOISE_FREE, seed=1)
    est = estimate_normals(cloud.points, k=16)
    radial = cloud.points - sphere.center_mass
    radial /= np.linalg.norm(radial, axis=1, keepdims=True)
    assert np.percentile(_angles_deg(est.normals, radial), 99) < 3.0


def test_viewpoint_orients_a_partial_view_towards_the_camera(box_cloud):
    camera = np.array([0.5, 0.3, 0.4])
    seen = np.einsum("ij,ij->i", box_cloud.normals, camera - box_cloud.points) > 0
    points = box_cloud.points[seen]
    est = estimate_normals(points, k=16, viewpoint=camera)
    assert (np.einsum("ij,ij->i", est.normals, camera - points) > 0).all()
    assert (np.einsum("ij,ij->i", est.normals, box_cloud.normals[seen]) > 0).all()


def test_per_point_viewpoints_orient_a_merged_two_view_cloud(box_cloud):
    cams = np.array([[0.5, 0.3, 0.4], [-0.5, -0.3, 0.4]])
    facing = np.einsum("ij,kij->ki", box_cloud.normals, cams[:, None, :] - box_cloud.points[None])
    view = np.argmax(facing, axis=0)                      # the camera each point faces most
    seen = facing.max(axis=0) > 0                         # the bottom face is seen by neither
    points = box_cloud.points[seen]
    est = estimate_normals(points, viewpoint=cams[view][seen])
    # Away from edges: at an edge between faces seen from different cameras the averaged
    # normal can face away from the point's camera (a limit stated in the module).
    interior = _box_edge_distance(points, [0, 0, 0.08], [0.08, 0.12, 0.16]) > 0.01
    assert (np.einsum("ij,ij->i", est.normals, box_cloud.normals[seen])[interior] > 0).all()


def test_consistency_fixes_grazing_normals_on_a_flat_plate():
    """A 10 x 10 x 1 cm plate seen from its centroid: the face normals are nearly perpendicular to
    the ray near the rim, where 0.3 mm noise alone decides the prior; neighbours' votes repair them."""
    plate = trimesh.creation.box(extents=[0.10, 0.10, 0.01])
    cloud = sample_cloud(plate, SamplingConfig(points_count=6000, normal_noise_sigma=0.0,
                                               position_noise_sigma=0.0003), seed=2)
    faces = np.abs(cloud.normals[:, 2]) > 0.99
    no_vote = estimate_normals(cloud.points, k=16, config=NormalConfig(propagation_rounds=0))
    voted = estimate_normals(cloud.points, k=16)
    wrong = lambda est: int((np.einsum("ij,ij->i", est.normals, cloud.normals)[faces] < 0).sum())
    assert wrong(no_vote) > 10
    assert wrong(voted) == 0


def test_too_few_points_for_k_is_refused():
    with pytest.raises(OpgraspError, match="fewer than k=16"):
        estimate_normals(np.random.default_rng(0).random((10, 3)), k=16)


def test_nan_points_are_refused():
    points = np.random.default_rng(0).random((100, 3))
    points[5, 1] = np.nan
    with pytest.raises(OpgraspError, match="NaN"):
        estimate_normals(points)


def test_wrong_shape_is_refused():
    with pytest.raises(OpgraspError, match="N x 3"):
        estimate_normals(np.zeros((100, 2)))


def test_bad_viewpoint_is_refused(box_cloud):
    with pytest.raises(OpgraspError, match="viewpoint"):
        estimate_normals(box_cloud.points, viewpoint=[1.0, 2.0])


def test_k_below_three_is_refused():
    with pytest.raises(OpgraspError, match="k >= 3"):
        NormalConfig(k=2)


# -- reading raw clouds


@pytest.fixture()
def points():
    return np.random.default_rng(4).uniform(-0.05, 0.05, size=(50, 3))


def test_reads_npy(tmp_path, points):
    np.save(tmp_path / "c.npy", points)
    np.testing.assert_allclose(load_raw_cloud(tmp_path / "c.npy"), points)


def test_reads_ply_vertices(tmp_path, points):
    trimesh.PointCloud(points).export(tmp_path / "c.ply")
    np.testing.assert_allclose(load_raw_cloud(tmp_path / "c.ply"), points, atol=1e-6)


def test_reads_ascii_pcd_with_fields_in_any_order(tmp_path, points):
    header = ["# .PCD v0.7", "VERSION 0.7", "FIELDS rgb z y x", "SIZE 4 4 4 4", "TYPE F F F F",
              "COUNT 1 1 1 1", f"WIDTH {len(points)}", "HEIGHT 1", "VIEWPOINT 0 0 0 1 0 0 0",
              f"POINTS {len(points)}", "DATA ascii"]
    body = [f"0 {z!r} {y!r} {x!r}" for x, y, z in points.tolist()]
    (tmp_path / "c.pcd").write_text("\n".join(header + body) + "\n")
    np.testing.assert_allclose(load_raw_cloud(tmp_path / "c.pcd"), points)


def test_reads_xyz_with_a_header_line_and_csv(tmp_path, points):
    (tmp_path / "c.xyz").write_text("x y z\n" + "\n".join(" ".join(map(repr, p)) for p in points.tolist()))
    (tmp_path / "c.csv").write_text("\n".join(",".join(map(repr, p)) for p in points.tolist()))
    np.testing.assert_allclose(load_raw_cloud(tmp_path / "c.xyz"), points)
    np.testing.assert_allclose(load_raw_cloud(tmp_path / "c.csv"), points)


def test_missing_file_is_refused(tmp_path):
    with pytest.raises(OpgraspError, match="not found"):
        load_raw_cloud(tmp_path / "nope.ply")


def test_npy_of_wrong_shape_is_refused_with_a_hint_for_oriented_points(tmp_path):
    np.save(tmp_path / "c.npy", np.zeros((20, 6)))
    with pytest.raises(OpgraspError, match="--points"):
        load_raw_cloud(tmp_path / "c.npy")


def test_nan_in_file_is_refused_unless_dropped(tmp_path, points):
    points[3] = np.nan
    np.save(tmp_path / "c.npy", points)
    with pytest.raises(OpgraspError, match="NaN"):
        load_raw_cloud(tmp_path / "c.npy")
    assert len(load_raw_cloud(tmp_path / "c.npy", drop_nonfinite=True)) == len(points) - 1


def test_binary_pcd_is_refused(tmp_path):
    (tmp_path / "c.pcd").write_text("VERSION 0.7\nFIELDS x y z\nPOINTS 1\nDATA binary\n")
    with pytest.raises(OpgraspError, match="DATA ascii"):
        load_raw_cloud(tmp_path / "c.pcd")


def test_millimetre_cloud_is_refused_unless_scaled(tmp_path, points):
    np.save(tmp_path / "c.npy", points * 1000)
    with pytest.raises(OpgraspError, match="millimetres"):
        load_raw_cloud(tmp_path / "c.npy")
    np.testing.assert_allclose(load_raw_cloud(tmp_path / "c.npy", scale=0.001), points)


def test_unknown_suffix_is_refused(tmp_path):
    (tmp_path / "c.obj").write_text("v 0 0 0\n")
    with pytest.raises(OpgraspError, match="unsupported cloud file"):
        load_raw_cloud(tmp_path / "c.obj")
