"""The compiled kernels against the vectorised numpy definitions they replace, and the one hand
geometry and rejection vocabulary that the planner, the baseline and the simulator share."""
import numpy as np
import pytest
import trimesh

from opgrasp.planner.cloud import sample_cloud, sample_surface
from opgrasp.planner.config import PlannerConfig, SamplingConfig
from opgrasp.planner.contact import (_covered_cells, _query_radius, _touching_points, pad_contact_areas,
                                     point_grid)
from opgrasp.planner.gripper import Gripper
from opgrasp.planner.hand import REASONS, Reason, hand_boxes
from opgrasp.planner.objects import load_builtin
from opgrasp.planner.search import hand_clearance

GRIPPER = Gripper()
ODD = Gripper(finger_width=0.023, finger_length=0.061)   # cells do not tile the pad: no 180 deg symmetry


def _random_frames(rng, m):
    x = rng.normal(size=(m, 3))
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    e1 = np.cross(x, rng.normal(size=(m, 3)))
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    return x, e1, np.cross(x, e1)


def _reference_areas(centers, x, widths, e1, e2, angles, cloud, gripper, config):
    """The numpy definition: ball pairs, tolerance and facing tests, cells per rotation."""
    from scipy.spatial import cKDTree
    m, cell = len(centers), config.contact_cell
    sign = np.repeat([-1.0, 1.0], m)
    pads = np.tile(centers, (2, 1)) + (sign * np.tile(widths / 2, 2))[:, None] * np.tile(x, (2, 1))
    pad, u, v = _touching_points(pads, np.tile(x, (2, 1)), sign, np.tile(e1, (2, 1)), np.tile(e2, (2, 1)),
                                 cloud.points, cloud.normals, cKDTree(cloud.points), gripper, config)
    count = _covered_cells(pad, u, v, np.asarray(angles), 2 * m, gripper, cell)
    return np.minimum(count * cell * cell, gripper.pad_area).reshape(2, m, len(angles)).transpose(1, 2, 0)


@pytest.mark.parametrize("gripper", [GRIPPER, ODD], ids=["plate", "odd"])
def test_contact_kernel_counts_the_cells_the_numpy_definition_counts(gripper):
    rng = np.random.default_rng(1)
    obj = load_builtin("box")
    cloud = sample_cloud(obj.mesh, SamplingConfig(points_count=8400), seed=0)
    config = PlannerConfig()
    # grasp centres on the box's x faces' midplane and anywhere near it, with random frames
    m = 120
    centers = cloud.points[rng.choice(len(cloud), m)] + rng.normal(scale=0.01, size=(m, 3))
    x, e1, e2 = _random_frames(rng, m)
    x[: m // 2] = [1.0, 0.0, 0.0]             # half of them close exactly across the box's x faces
    e1[: m // 2], e2[: m // 2] = [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]
    widths = rng.uniform(0.0, 0.1, m)
    widths[: m // 2] = 0.08
    angles = np.array([0.0, 0.3, 1.1, 2.0, 3.5, 5.9])
    got = pad_contact_areas(centers, x, widths, e1, e2, angles, cloud.points, cloud.normals, None, gripper, config)
    want = _reference_areas(centers, x, widths, e1, e2, angles, cloud, gripper, config)
    if gripper is GRIPPER:   # the symmetric grid reads each angle modulo pi
        want = _reference_areas(centers, x, widths, e1, e2, np.round(np.mod(angles, np.pi), 9), cloud, gripper, config)
    np.testing.assert_array_equal(got, want)
    assert (got[: m // 2].max(axis=2) > 0.5 * gripper.pad_area).any()    # the face poses do touch


def test_contact_kernel_with_a_reused_grid_and_points_outside_every_ball():
    rng = np.random.default_rng(2)
    pts = rng.uniform(-0.05, 0.05, size=(3000, 3))
    nrm = rng.normal(size=(3000, 3))
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    grid = point_grid(pts, nrm, _query_radius(GRIPPER, PlannerConfig()))
    far = np.array([[1.0, 1.0, 1.0], [-1.0, 0.0, 0.0]])         # balls that miss the points' box
    x, e1, e2 = _random_frames(rng, 2)
    areas = pad_contact_areas(far, x, np.full(2, 0.05), e1, e2, np.zeros(1), pts, nrm, grid, GRIPPER)
    assert areas.shape == (2, 1, 2) and (areas == 0).all()


@pytest.mark.parametrize("gripper", [GRIPPER, Gripper(finger_width=0.017, finger_length=0.017), ODD],
                         ids=["plate", "franka", "odd"])
def test_offer_kernel_counts_the_silhouette_the_numpy_definition_counts(gripper):
    from scipy.spatial import cKDTree
    from scipy.spatial.transform import Rotation

    from opgrasp.planner.contact import contact_grid
    from opgrasp.planner.offer import offered_areas
    rng = np.random.default_rng(6)
    cloud = sample_cloud(load_builtin("cylinder").mesh, SamplingConfig(points_count=10800), seed=0)
    k = 600                                         # over two of offer.py's chunks: their balls differ
    poses = np.zeros((k, 4, 4))
    poses[:, :3, :3] = Rotation.random(k, random_state=1).as_matrix()
    poses[:, :3, 3] = cloud.points[rng.choice(len(cloud), k)] + rng.normal(scale=0.02, size=(k, 3))
    poses[:, 3, 3] = 1.0
    widths = rng.uniform(0.0, 0.1, k)
    config = PlannerConfig()
    want = offered_areas(poses, widths, cloud.points, cKDTree(cloud.points), gripper, config)
    got = offered_areas(poses, widths, cloud.points, contact_grid(cloud.points, cloud.normals, gripper, config),
                        gripper, config)
    np.testing.assert_array_equal(got, want)
    assert (want > 0).mean() > 0.3 and (want == 0).any()    # both outcomes occur
    limit = rng.uniform(0, gripper.pad_area, k)            # counted only until the limit is passed
    capped = offered_areas(poses, widths, cloud.points, contact_grid(cloud.points, cloud.normals, gripper, config),
                           gripper, config, limit)
    below = want <= limit
    np.testing.assert_array_equal(capped[below], want[below])
    assert (capped[~below] > limit[~below]).all() and (capped[~below] <= want[~below]).all() and (~below).any()


def _reference_clearance(poses, obstacles, gripper, margin, widths=None, openings=None):
    """The numpy definition of `hand_clearance` (the code it replaced); openings (k,) m: the
    plates' slabs start there (the palm keeps its full width)."""
    local = np.einsum("kji,kuj->kui", poses[:, :3, :3], obstacles[None] - poses[:, None, :3, 3])
    lx, ly, lz = np.abs(local[..., 0]), np.abs(local[..., 1]), local[..., 2]
    half_open = gripper.max_opening / 2 if openings is None else openings[:, None] / 2
    slab = (lx <= gripper.max_opening / 2 + gripper.finger_thickness + margin) & (ly <= gripper.finger_width / 2 + margin)
    palm = (slab & (lz <= -(gripper.finger_length / 2 + gripper.palm_clearance) + margin)).any(axis=1)
    plate = (slab & (lx >= half_open) & (lx <= half_open + gripper.finger_thickness + margin)
             & (lz <= gripper.finger_length / 2 + margin)).any(axis=1)
    if widths is not None:
        plate |= (slab & (lx > widths[:, None] / 2 + 2 * margin) & (lx < half_open)
                  & (np.abs(lz) <= gripper.finger_length / 2)).any(axis=1)
    return np.where(palm, 3, np.where(plate, 4, 0))


@pytest.mark.parametrize("sweep", [False, True])
def test_clearance_kernel_gives_the_numpy_definition_reasons(sweep):
    rng = np.random.default_rng(3)
    obstacles = rng.uniform(-0.08, 0.08, size=(400, 3))
    k = 500
    x, e1, e2 = _random_frames(rng, k)
    poses = np.zeros((k, 4, 4))
    poses[:, :3, 0], poses[:, :3, 1], poses[:, :3, 2] = x, np.cross(e1, x), e1
    poses[:, :3, 3] = rng.uniform(-0.12, 0.12, size=(k, 3))
    poses[:, 3, 3] = 1.0
    widths = rng.uniform(0.0, 0.1, k) if sweep else None
    got = hand_clearance(poses, obstacles, GRIPPER, 0.005, widths)
    want = _reference_clearance(poses, obstacles, GRIPPER, 0.005, widths)
    np.testing.assert_array_equal(got, want)
    assert {0, 3, 4} <= set(got.tolist())        # every outcome occurs: the comparison means something
    # The kernel scans blocks of 64 from the block that stopped the pose before: the answer must
    # not depend on the obstacles' order or on the poses' (neighbouring poses, as the search
    # makes them, share their hits), nor fail without obstacles.
    shuffled = rng.permutation(len(obstacles))
    np.testing.assert_array_equal(hand_clearance(poses, obstacles[shuffled], GRIPPER, 0.005, widths), want)
    by_x = np.argsort(poses[:, 0, 3])
    np.testing.assert_array_equal(hand_clearance(poses[by_x], obstacles, GRIPPER, 0.005,
                                                 None if widths is None else widths[by_x]), want[by_x])
    assert not hand_clearance(poses, obstacles[:0], GRIPPER, 0.005, widths).any()
    # hints (an obstacle to try first per pose) change nothing but the time; on return they name
    # an obstacle in the palm's footprint behind its front where the palm hits, else -1
    hint = rng.integers(-1, len(obstacles), k)
    np.testing.assert_array_equal(hand_clearance(poses, obstacles, GRIPPER, 0.005, widths, hint=hint), want)
    palm = want == 3
    assert (hint[~palm] == -1).all() and (hint[palm] >= 0).all() and palm.any()
    local = np.einsum("kji,kj->ki", poses[palm, :3, :3], obstacles[hint[palm]] - poses[palm, :3, 3])
    front = -(GRIPPER.finger_length / 2 + GRIPPER.palm_clearance) + 0.005
    assert (local[:, 2] <= front).all() and (np.abs(local[:, 1]) <= GRIPPER.finger_width / 2 + 0.005).all()
    openings = rng.uniform(0.02, GRIPPER.max_opening, k)        # per-pose slabs (pre-grasp openings)
    for u in (1, 63, 64, 65, 129):                               # partial, whole and one-over blocks
        np.testing.assert_array_equal(hand_clearance(poses, obstacles[:u], GRIPPER, 0.005, widths, openings),
                                      _reference_clearance(poses, obstacles[:u], GRIPPER, 0.005, widths, openings))


def test_pca_kernel_matches_eigh_and_handles_degenerate_neighbourhoods():
    from opgrasp.planner.normals import neighbours, pca_normals, pca_normals_eigh
    rng = np.random.default_rng(4)
    pts = sample_cloud(load_builtin("cylinder").mesh, SamplingConfig(points_count=5000, position_noise_sigma=0.0005),
                       seed=0).points
    index = neighbours(pts, 16)
    got, var = pca_normals(pts, index)
    want, want_var = pca_normals_eigh(pts, index)
    np.testing.assert_allclose(np.abs(np.einsum("ij,ij->i", got, want)), 1.0, atol=1e-10)
    np.testing.assert_allclose(var, want_var, atol=1e-12)
    line = np.zeros((30, 3))
    line[:, 0] = np.arange(30) * 0.01
    same = np.tile(rng.normal(size=3), (30, 1))
    for cloud in (line, same):
        n, _ = pca_normals(cloud, neighbours(cloud, 5))
        np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0)
    assert np.abs(pca_normals(line, neighbours(line, 5))[0][:, 0]).max() < 1e-12   # perpendicular to the line


# the box's mesh holds face normals, the others not; the cylinder has fewer faces (512) than samples
@pytest.mark.parametrize("name", ["box", "box-quadric", "cylinder"])
def test_mesh_sampler_draws_trimesh_samples_and_normals_bit_for_bit(name):
    mesh, fresh = load_builtin(name).mesh, load_builtin(name).mesh
    want = trimesh.sample.sample_surface(mesh, 4000, seed=np.random.default_rng(7))
    got = sample_surface(fresh, 4000, np.random.default_rng(7))
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[1], want[1])
    cloud = sample_cloud(load_builtin(name).mesh, SamplingConfig(points_count=4000, normal_noise_sigma=0.0,
                                                                 position_noise_sigma=0.0), seed=7)
    np.testing.assert_array_equal(cloud.points, want[0])
    normals = mesh.face_normals[want[1]]
    np.testing.assert_array_equal(cloud.normals, normals / np.linalg.norm(normals, axis=1, keepdims=True))


def test_hand_boxes_are_the_gripper_and_grow_outward_but_not_at_the_pad_faces():
    hand = hand_boxes(GRIPPER)
    np.testing.assert_allclose(hand.plate_pos.lo[0], GRIPPER.max_opening / 2)
    np.testing.assert_allclose(hand.plate_pos.half * 2, [GRIPPER.finger_thickness, GRIPPER.finger_width,
                                                         GRIPPER.finger_length])
    np.testing.assert_allclose(hand.palm.hi[2], -(GRIPPER.finger_length / 2 + GRIPPER.palm_clearance))
    np.testing.assert_allclose(hand.palm.half[2] * 2, GRIPPER.palm_depth)
    grown = hand_boxes(GRIPPER, grow=0.005)
    assert grown.plate_pos.lo[0] == hand.plate_pos.lo[0] and grown.plate_neg.hi[0] == hand.plate_neg.hi[0]
    np.testing.assert_allclose(grown.palm.hi - hand.palm.hi, 0.005)
    np.testing.assert_allclose(hand.palm.lo - grown.palm.lo, 0.005)
    for box in hand.boxes + grown.boxes:
        np.testing.assert_allclose(box.center, (box.lo + box.hi) / 2, atol=1e-15)
        np.testing.assert_allclose(box.half, (box.hi - box.lo) / 2, atol=1e-15)
    assert hand_boxes(GRIPPER, opening=0.04).plate_pos.lo[0] == pytest.approx(0.02)


def test_the_simulator_builds_the_planner_hand():
    mujoco = pytest.importorskip("mujoco")
    from opgrasp.sim.scene import build_spec
    model = build_spec(load_builtin("box"), GRIPPER)[0].compile()
    hand = hand_boxes(GRIPPER)
    for name, box in (("palm", hand.palm), ("pad_neg", hand.plate_neg), ("pad_pos", hand.plate_pos)):
        geom = model.geom(name)
        np.testing.assert_array_equal(geom.size, box.half)
        at = geom.pos if name == "palm" else model.body(name).pos
        np.testing.assert_array_equal(at, box.center)
    assert mujoco is not None


def test_one_rejection_vocabulary_in_stats_grasp_rows_and_the_baseline():
    from opgrasp.planner.antipodal import AntipodalConfig, sample_antipodal
    from opgrasp.planner.pipeline import plan_cloud
    assert [r.value for r in Reason] == list(range(len(REASONS)))
    obj = load_builtin("box")
    cloud = sample_cloud(obj.mesh, SamplingConfig(points_count=4000), seed=0)
    res = plan_cloud(cloud, config=PlannerConfig(support_plane=(0.0, 0.0, 1.0, 0.0)), keep_rejected=True)
    assert set(res.stats["rejected"]) == set(REASONS) - {""}
    assert set(res.grasps.reasons) <= set(REASONS) and {"palm", "support"} <= set(res.grasps.reasons)
    base = sample_antipodal(cloud, config=AntipodalConfig(num_samples=60, keep_rejected=True, check_sweep=True,
                                                          table_z=0.0), seed=0).grasps
    assert set(base.reasons) <= set(REASONS) and "palm" in set(base.reasons)


@pytest.mark.parametrize("kind", ["surface", "volume", "duplicates"])
def test_grid_neighbours_are_the_kdtree_neighbours(kind):
    from scipy.spatial import cKDTree

    from opgrasp.planner.normals import grid_neighbours
    rng = np.random.default_rng(5)
    if kind == "surface":
        pts = sample_cloud(load_builtin("cylinder").mesh, SamplingConfig(points_count=20000, position_noise_sigma=0.0005),
                           seed=0).points
    elif kind == "volume":
        pts = rng.random((4000, 3)) * [0.1, 0.05, 0.02]
    else:
        pts = np.repeat(rng.random((300, 3)) * 0.1, 3, axis=0)
    got = grid_neighbours(pts, 12)
    want_d, want = cKDTree(pts).query(pts, k=12)
    got_d = np.linalg.norm(pts[got] - pts[:, None, :], axis=2)
    np.testing.assert_array_equal(got_d, want_d)         # the same distances, nearest first
    if kind != "duplicates":                               # ties aside, the same points
        assert all(set(a) == set(b) for a, b in zip(got.tolist(), want.tolist()))


@pytest.mark.parametrize("n", [50, 600, 5000])
def test_lmeds_kernels_fit_what_the_numpy_definition_fits(n):
    from opgrasp.planner.hough import _robust_fit_numpy, robust_fit
    rng = np.random.default_rng(8)
    core = rng.normal(scale=[0.1, 0.05, 0.2], size=(n, 3)) @ _random_frames(rng, 3)[0]
    coords = np.vstack([core, rng.uniform(-3, 3, size=(n // 10, 3))])     # a tenth outliers
    got_sig, got_members = robust_fit(coords, np.random.default_rng(n), 64)
    want_sig, want_members = _robust_fit_numpy(coords, np.random.default_rng(n), 64)
    np.testing.assert_allclose(got_sig, want_sig, rtol=1e-9)
    np.testing.assert_array_equal(got_members, want_members)
    assert 0.8 < got_members[:n].mean() and got_members[n:].mean() < 0.5      # the outliers are not members


def test_hough_coordinate_kernels_are_the_numpy_coordinates():
    from opgrasp.planner.hough import _bin_index, _local_coords, _perpendicular_frame, hough_coordinates
    cloud = sample_cloud(load_builtin("cylinder").mesh, SamplingConfig(points_count=20000), seed=0)
    config = PlannerConfig.paper()
    centroid = cloud.points.mean(axis=0)
    frame = _perpendicular_frame(cloud.normals)
    rho, keys, n_theta, n_phi = _bin_index(cloud.points, cloud.normals, centroid, frame, config)
    want_rho = np.einsum("ij,ij->i", cloud.points - centroid, cloud.normals)
    theta, phi = hough_coordinates(cloud.normals, frame)
    ti = np.clip(np.rint(theta / config.theta_bin).astype(np.int64), 0, n_theta)
    pj = np.where((ti == 0) | (ti == n_theta), 0, np.mod(np.rint(phi / config.phi_bin).astype(np.int64), n_phi))
    np.testing.assert_allclose(rho, want_rho, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(keys, np.column_stack([ti, pj, np.rint(want_rho / config.rho_bin).astype(np.int64)]))
    assert len(np.unique(keys, axis=0)) > 10
    coords, pole = _local_coords(cloud.normals, want_rho, config)
    local = _perpendicular_frame(cloud.normals)
    mean = cloud.normals.sum(axis=0)
    theta, phi = hough_coordinates(cloud.normals, local)
    phi = np.angle(np.exp(1j * (phi - np.arctan2(mean @ local[1], mean @ local[0]))))
    want = np.column_stack([theta / config.theta_bin, phi / config.phi_bin, want_rho / config.rho_bin])
    wrapped = np.abs(np.abs(phi) - np.pi) < 1e-9                  # +-pi may come out either side
    np.testing.assert_allclose(coords[~wrapped], want[~wrapped], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(pole, local[2])


@pytest.mark.parametrize("name", ["box", "cylinder", "sphere"])
@pytest.mark.parametrize("preset", ["paper", "everyday"])
def test_opposing_scan_finds_the_partners_all_pairs_find(name, preset, monkeypatch):
    """The grid scan against every (a, b) pair through the same exact tests."""
    import opgrasp.planner.opposing as opposing
    from opgrasp.planner.hough import classify_shapes
    from opgrasp.planner.voxels import voxelize
    config = PlannerConfig.paper() if preset == "paper" else PlannerConfig()
    cloud = sample_cloud(load_builtin(name).mesh, SamplingConfig(points_count=8000), seed=0)
    h = classify_shapes(cloud.points, cloud.normals, config)
    vox = voxelize(cloud.points, cloud.normals, h.labels, h.cluster, h.cluster_axes, h.centroid, config)
    got = opposing.find_opposing(vox, GRIPPER, config)

    def every_pair(c, n, query, radius, plane, half_w, tan_cone, reach, min_depth, max_angle):
        a, b = (g.ravel() for g in np.meshgrid(np.arange(len(c)), np.arange(len(c)), indexing="ij"))
        opposed = np.einsum("ij,ij->i", n[a], n[b]) <= -np.cos(max_angle)
        off = c[b] - query[a]
        inside = np.einsum("ij,ij->i", off, off) <= radius[a] ** 2
        return a[opposed & inside], b[opposed & inside]

    monkeypatch.setattr(opposing, "_opposed_ball_pairs", every_pair)
    want = opposing.find_opposing(vox, GRIPPER, config)
    np.testing.assert_array_equal(got.partner, want.partner)
    np.testing.assert_array_equal(got.depth, want.depth)
    assert got.keep.sum() > 100 and (got.partner[got.keep] >= 0).all()


def test_sampled_noise_is_the_numpy_formula_bit_for_bit():
    from opgrasp.planner.cloud import OrientedCloud, _face_crosses, _sampled_face_normals
    mesh = load_builtin("cylinder").mesh
    config = SamplingConfig(points_count=5000)
    got = sample_cloud(mesh, config, seed=3)
    mesh = load_builtin("cylinder").mesh          # fresh: the first call may leave normals in trimesh's cache
    rng = np.random.default_rng(3)
    crosses, areas = _face_crosses(mesh)
    points, faces = sample_surface(mesh, config.points_count, rng, areas)
    normals = _sampled_face_normals(mesh, faces, crosses)
    offset = rng.normal(scale=config.normal_noise_sigma, size=normals.shape)
    offset -= np.sum(offset * normals, axis=1, keepdims=True) * normals
    normals = normals + offset
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    points = points + rng.normal(scale=config.position_noise_sigma, size=points.shape)
    want = OrientedCloud(points, normals)                 # which renormalises, as sample_cloud's does
    np.testing.assert_array_equal(got.normals, want.normals)
    np.testing.assert_array_equal(got.points, want.points)


def test_voxel_kernels_are_the_numpy_definitions():
    from opgrasp.planner.voxels import _typical_count, _voxel_codes, group_codes, group_sums, key_range
    rng = np.random.default_rng(9)
    pts = rng.normal(scale=0.05, size=(20000, 3))
    origin = pts.mean(axis=0)
    code, low, span = _voxel_codes(pts, origin, 0.01)
    keys = np.floor((pts - origin) / 0.01 + 0.5).astype(np.int64)
    want_low, want_span = key_range(keys)
    np.testing.assert_array_equal(low, want_low)
    np.testing.assert_array_equal(span, want_span)
    np.testing.assert_array_equal(code, ((keys[:, 0] - low[0]) * span[1] + (keys[:, 1] - low[1])) * span[2]
                                  + (keys[:, 2] - low[2]))
    _, inverse, counts = group_codes(code)
    sums = group_sums(inverse, pts, len(counts))
    np.testing.assert_array_equal(sums, np.column_stack([np.bincount(inverse, weights=pts[:, i]) for i in range(3)]))
    assert _typical_count(counts) == np.median(np.take(counts, inverse)) and counts.max() > 1


def test_malloc_tuning_only_for_large_clouds_and_can_be_turned_off(monkeypatch):
    import sys
    from opgrasp.planner import cloud
    assert cloud.reuse_freed_memory(cloud.LARGE_CLOUD - 1) is False          # small clouds leave malloc alone
    monkeypatch.setenv("OPGRASP_NO_MALLOC_TUNING", "1")
    assert cloud.reuse_freed_memory(10 * cloud.LARGE_CLOUD) is False
    monkeypatch.delenv("OPGRASP_NO_MALLOC_TUNING")
    assert cloud.reuse_freed_memory(cloud.LARGE_CLOUD) is sys.platform.startswith("linux")


def test_cloud_normals_are_numpys_unit_normals_bit_for_bit():
    from opgrasp.errors import OpgraspError
    from opgrasp.planner.cloud import OrientedCloud
    rng = np.random.default_rng(5)
    points = rng.normal(size=(3000, 3))
    for scale in (1.0, 1e-3, 1e3):
        normals = rng.normal(size=(3000, 3)) * scale
        want = normals / np.linalg.norm(normals, axis=1)[:, None]
        np.testing.assert_array_equal(OrientedCloud(points, normals).normals, want)
    normals[[3, 9]] = 0.0
    with pytest.raises(OpgraspError, match="^2 normals have zero length"):
        OrientedCloud(points, normals)
    points[7, 1] = np.nan
    with pytest.raises(OpgraspError, match="1 rows with NaN"):
        OrientedCloud(points, normals)


def test_builtin_meshes_are_built_once_but_handed_out_as_copies():
    first = load_builtin("box")
    first.mesh.apply_translation([1.0, 0.0, 0.0])         # a caller moving its object...
    second = load_builtin("box")
    assert second.mesh is not first.mesh
    np.testing.assert_allclose(second.mesh.bounds, [[-0.04, -0.06, 0.0], [0.04, 0.06, 0.16]])   # ...moves no other
    assert second.mass == pytest.approx(0.29)
