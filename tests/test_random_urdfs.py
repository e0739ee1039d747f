"""pybullet random_urdfs converter (issue 9): URDF scale and mass read, blobs fused, subset loads in metres."""
import io
import json
import tarfile
import zipfile

import numpy as np
import pytest
import trimesh

from opgrasp.batch import _index_entries, _load, random_urdfs_dir, resolve_objects, run_batch
from opgrasp.errors import OpgraspError
from opgrasp.experiments.random_urdfs import (DENSITY, choose_ids, convert_set, parse_urdf, read_archive,
                                              urdf_files)

def _obj(ref):
    """A batch reference's ObjectModel, as the batch loads it."""
    return _load(ref, None)


URDF = """<robot name="blob{id}">
  <link name="random_obj_{id}">
    <contact><lateral_friction value="0.8"/></contact>
    <inertial><origin rpy="0 0 0" xyz="0 0 0"/><mass value="{mass}"/>
      <inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="0"/></inertial>
    <visual><geometry><mesh filename="{id}.obj" scale="{scale}"/></geometry></visual>
    <collision><origin rpy="0 0 0" xyz="0 0 0"/>
      <geometry><mesh filename="{id}.obj" scale="{scale}"/></geometry></collision>
  </link>
</robot>"""


def _cube_obj(centres) -> str:
    """OBJ text of unit-half-size cubes (side 2) at the given centres, one `o` block each."""
    lines = []
    for k, c in enumerate(centres):
        box = trimesh.creation.box(extents=(2, 2, 2))
        box.apply_translation(c)
        lines.append(f"o cube_{k}")
        lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in box.vertices]
        base = 8 * k + 1
        lines += [f"f {a + base} {b + base} {c_ + base}" for a, b, c_ in box.faces]
    return "\n".join(lines) + "\n"


def _files(objects: dict) -> dict:
    """{member: bytes} as in the pybullet wheel, for {id: (centres, scale, mass)}."""
    files = {}
    for oid, (centres, scale, mass) in objects.items():
        root = f"pybullet_data/random_urdfs/{oid}/"
        files[root + f"{oid}.urdf"] = URDF.format(id=oid, scale=scale, mass=mass).encode()
        files[root + f"{oid}.obj"] = _cube_obj(centres).encode()
    return files


def test_urdf_scale_is_applied_and_its_mass_and_friction_read(tmp_path):
    files = _files({"007": ([(0, 0, 0)], "0.02 0.03 0.04", 0.25)})
    doc = convert_set(files, tmp_path, ["007"])
    entry = doc["objects"]["blob_007"]
    mesh = trimesh.load(tmp_path / "blob_007.stl")
    # a 2-unit cube scaled per axis: 4 x 6 x 8 cm; it comes to rest on its largest face (z = 4 cm)
    np.testing.assert_allclose(sorted(mesh.extents), [0.04, 0.06, 0.08], atol=1e-8)
    assert mesh.extents[2] == pytest.approx(0.04, abs=1e-8)
    assert mesh.bounds[0][2] == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose((mesh.bounds[0][:2] + mesh.bounds[1][:2]) / 2, 0.0, atol=1e-8)
    assert entry["urdf_mass"] == 0.25 and entry["urdf_friction"] == 0.8
    assert entry["urdf_scale"] == [0.02, 0.03, 0.04]
    assert entry["volume"] == pytest.approx(0.04 * 0.06 * 0.08, rel=1e-6)
    assert entry["mass"] == pytest.approx(DENSITY * 0.04 * 0.06 * 0.08, rel=1e-5)   # 0.1152 kg
    assert entry["watertight"] and entry["convex"] and entry["min_width"] == pytest.approx(0.04, abs=1e-4)
    # the collision hull is the URDF's blob in the STL's frame: the same 8 corners
    hulls = json.loads((tmp_path / entry["collision"]).read_text())["hulls"]
    assert len(hulls) == 1
    np.testing.assert_allclose(np.sort(np.asarray(hulls[0]), axis=0), np.sort(mesh.vertices[np.unique(
        mesh.convex_hull.faces)], axis=0), atol=1e-6)


def test_touching_and_overlapping_blobs_fuse_into_one_shell(tmp_path):
    # three 2 cm cubes: the second touches the first face to face, the third overlaps it by half
    files = _files({"001": ([(0, 0, 0), (2, 0, 0), (0, 1, 0)], "0.01 0.01 0.01", 0.1)})
    entry = convert_set(files, tmp_path, ["001"])["objects"]["blob_001"]
    mesh = trimesh.load(tmp_path / "blob_001.stl")
    assert entry["blobs"] == 3 and entry["pieces"] == 1 and mesh.body_count == 1 and mesh.is_watertight
    # union volume: 2 + 0.5 (the overlapping cube adds half of itself) cubes of 8 cm^3, grown by 0.02 mm
    assert entry["volume"] == pytest.approx(2.5 * 8e-6, rel=0.01)
    assert not entry["convex"]


def test_open_mesh_is_skipped_with_its_reason(tmp_path):
    files = _files({"002": ([(0, 0, 0)], "0.01 0.01 0.01", 0.1)})
    obj = "pybullet_data/random_urdfs/002/002.obj"
    text = files[obj].decode().splitlines()
    files[obj] = ("\n".join(text[:-1]) + "\n").encode()       # drop one triangle: a hole
    doc = convert_set(files, tmp_path, ["002"])
    assert doc["objects"] == {} and "blob_002" in doc["skipped"]
    assert not (tmp_path / "blob_002.stl").exists()


def test_urdf_origin_rpy_is_roll_pitch_yaw_about_fixed_axes():
    text = URDF.format(id="003", scale="1 1 1", mass=0.1).replace(
        '<collision><origin rpy="0 0 0" xyz="0 0 0"/>', '<collision><origin rpy="0 0 1.5707963267948966" xyz="1 2 3"/>')
    urdf = parse_urdf(text, "pybullet_data/random_urdfs/003/003.urdf")
    (mesh,) = urdf.meshes
    assert mesh.path == "pybullet_data/random_urdfs/003/003.obj"
    np.testing.assert_allclose(mesh.origin[:3, :3] @ [1, 0, 0], [0, 1, 0], atol=1e-12)   # yaw 90 deg: x -> y
    np.testing.assert_allclose(mesh.origin[:3, 3], [1, 2, 3])
    with pytest.raises(OpgraspError, match="no mesh geometry"):
        parse_urdf("<robot name='r'><link name='l'/></robot>")


def test_archive_is_read_from_a_wheel_or_an_sdist(tmp_path):
    files = _files({"000": ([(0, 0, 0)], "0.015 0.015 0.015", 0.1), "011": ([(0, 0, 0)], "0.015 0.015 0.015", 0.1)})
    wheel = tmp_path / "pybullet-0-py3-none-any.whl"
    with zipfile.ZipFile(wheel, "w") as z:
        for name, data in files.items():
            z.writestr(name, data)
        z.writestr("pybullet_data/teddy.urdf", b"<robot/>")            # outside random_urdfs: ignored
    sdist = tmp_path / "pybullet-0.tar.gz"
    with tarfile.open(sdist, "w:gz") as t:
        for name, data in files.items():
            info = tarfile.TarInfo("pybullet-0/data/" + name.split("pybullet_data/")[1])
            info.size = len(data)
            t.addfile(info, io.BytesIO(data))
    for archive in (wheel, sdist):
        got = read_archive(archive)
        assert list(urdf_files(got)) == ["000", "011"] and len(got) == 4
    with pytest.raises(OpgraspError, match="archive not found"):
        read_archive(tmp_path / "missing.whl")


def test_seeded_sample_is_reproducible_and_checked():
    ids = [f"{i:03d}" for i in range(1000)]
    a, b = choose_ids(ids, sample=200, seed=3), choose_ids(ids, sample=200, seed=3)
    assert a == b and len(set(a)) == 200 and a == sorted(a) and a != choose_ids(ids, sample=200, seed=4)
    assert choose_ids(ids, only=["017", "005"]) == ["005", "017"]
    with pytest.raises(OpgraspError, match="unknown random_urdfs id"):
        choose_ids(ids, only=["1000"])
    with pytest.raises(OpgraspError, match="--sample must be"):
        choose_ids(ids, sample=0)


def test_converted_folder_is_read_through_its_index_with_density(tmp_path):
    files = _files({"004": ([(0, 0, 0)], "0.02 0.02 0.02", 0.1), "005": ([(0, 0, 0)], "0.03 0.02 0.02", 0.1)})
    convert_set(files, tmp_path, ["004", "005"], density=800.0)
    refs = resolve_objects(str(tmp_path))
    assert [n for n, _ in refs] == ["blob_004", "blob_005"]
    obj = _obj(refs[1][1])
    assert obj.name == "blob_005" and obj.density == 800.0 and "800 kg/m^3" in obj.mass_source
    assert obj.mass == pytest.approx(800.0 * 0.06 * 0.04 * 0.04, rel=1e-5)


SUBSET = resolve_objects("random_urdfs")


def test_committed_subset_is_small_and_licensed():
    folder = random_urdfs_dir()
    assert 10 <= len(SUBSET) <= 30
    assert sum(p.stat().st_size for p in folder.iterdir()) < 2_000_000
    readme = (folder / "README.md").read_text()
    assert "zlib" in readme and "pybullet" in readme and (folder / "LICENSE.txt").is_file()


@pytest.mark.parametrize("name,ref", SUBSET)
def test_committed_subset_object_loads_in_metres_resting_on_the_table(name, ref):
    obj = _obj(ref)
    mesh = obj.mesh
    assert obj.name == name and mesh.is_watertight and mesh.volume > 0
    assert 0.005 < mesh.extents.max() < 0.3                    # metres, not the OBJ's units
    assert mesh.bounds[0][2] == pytest.approx(0.0, abs=1e-9)
    assert obj.density == DENSITY and obj.mass == pytest.approx(DENSITY * mesh.volume, rel=1e-9)
    info = _index_entries(random_urdfs_dir() / "objects.json")[name]
    assert obj.mass == pytest.approx(info["mass"], rel=1e-3)   # the index agrees with the mesh
    np.testing.assert_allclose(mesh.extents, info["extents"], atol=1e-4)
    assert info["urdf_scale"] == [0.015, 0.015, 0.015] and info["urdf_mass"] == 0.1


def test_subset_collision_hulls_match_the_surface_and_compile_in_mujoco():
    from opgrasp.planner.gripper import load_gripper
    from opgrasp.sim.scene import build_scene
    name, ref = SUBSET[1]
    obj = _obj(ref)
    hulls = [trimesh.convex.convex_hull(np.asarray(p["vertices"])) for p in obj.parts]
    assert obj.parts and all(p["type"] == "hull" for p in obj.parts)
    # the blobs cover the surface: their union has the fused mesh's volume (blobs grown 0.02 mm there)
    union = trimesh.boolean.union(hulls, engine="manifold")
    assert union.volume == pytest.approx(obj.mesh.volume, rel=0.02)
    np.testing.assert_allclose(union.bounds, obj.mesh.bounds, atol=1e-4)
    scene = build_scene(obj, load_gripper("plate"), None, "table")
    body = scene.model.body("object").id
    assert int(np.sum(scene.model.geom_bodyid == body)) == len(hulls)
    assert scene.model.body_mass[body] == pytest.approx(obj.mass, rel=1e-9)


def test_failure_classes_follow_the_hand_and_table_geometry(tmp_path):
    from opgrasp.experiments.random_urdfs import horizontal_width, shape_class
    slab = trimesh.creation.box(extents=(0.09, 0.12, 0.03))
    assert horizontal_width(slab) == pytest.approx(0.09, abs=1e-4)
    # a box turned 45 degrees about z is still 9 cm across its narrowest horizontal direction
    slab.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 4, [0, 0, 1]))
    assert horizontal_width(slab) == pytest.approx(0.09, abs=1e-3)
    info = {"extents": [0.09, 0.12, 0.03], "min_width": 0.03}
    assert shape_class(info, slab, None) == "low and wide"
    stick = trimesh.creation.box(extents=(0.03, 0.15, 0.03))
    assert shape_class({"extents": [0.03, 0.15, 0.03], "min_width": 0.03}, stick, None) == "low"
    cube = trimesh.creation.box(extents=(0.09, 0.09, 0.09))
    assert shape_class({"extents": [0.09] * 3, "min_width": 0.09}, cube, None) == "wide"
    assert shape_class({"extents": [0.06] * 3, "min_width": 0.06}, cube, None) == "other"
    assert shape_class({"extents": [0.02] * 3, "min_width": 0.02}, cube, None) == "tiny"
    assert shape_class({"extents": [0.11] * 3, "min_width": 0.11}, cube,
                       "the object is at least 110 mm thick in every direction") == "too big"


def test_failure_report_counts_coverage_per_class(tmp_path):
    from opgrasp.experiments.random_urdfs import failure_markdown, write_failure_report
    files = _files({"004": ([(0, 0, 0)], "0.045 0.06 0.015", 0.1), "005": ([(0, 0, 0)], "0.03 0.03 0.03", 0.1)})
    convert_set(files, tmp_path / "set", ["004", "005"])          # a 9 x 12 x 3 cm slab, a 6 cm cube

    def row(name, candidates, top1, outcomes):
        return {"name": name, "source": str(tmp_path / "set" / f"{name}.stl"), "candidates": candidates,
                "top1": top1, "top10": 1.0 if top1 else None, "outcomes": outcomes}
    compare = {"objects": [
        {"name": "blob_004", "paper": row("blob_004", 0, False, {}), "antipodal": row("blob_004", 3, True, {"lifted": 3})},
        {"name": "blob_005", "paper": row("blob_005", 5, True, {"lifted": 5}), "antipodal": row("blob_005", 0, False, {})}]}
    (tmp_path / "cmp" / "paper").mkdir(parents=True)
    (tmp_path / "cmp" / "compare.json").write_text(json.dumps(compare))
    (tmp_path / "cmp" / "paper" / "blob_004.grasps.json").write_text(json.dumps(
        {"stats": {"rejected": {"area": 3, "support": 40, "palm": 0}}}))
    report = write_failure_report(tmp_path / "cmp")
    assert report["classes"] == {
        "low and wide": {"objects": 1, "paper_covered": 0, "paper_top1": 0, "antipodal_covered": 1, "antipodal_top1": 1},
        "other": {"objects": 1, "paper_covered": 1, "paper_top1": 1, "antipodal_covered": 0, "antipodal_top1": 0}}
    assert report["objects"][0]["paper_main_rejection"] == "support"
    text = failure_markdown(report)
    assert "main rejection per object support 1" in text and "| blob_004 | low and wide |" in text
    assert (tmp_path / "cmp" / "failures.md").read_text() == text


def test_scale_flag_is_refused_for_an_indexed_folder(tmp_path):
    convert_set(_files({"006": ([(0, 0, 0)], "0.02 0.02 0.02", 0.1)}), tmp_path, ["006"])
    with pytest.raises(OpgraspError, match="drop --scale"):
        run_batch(str(tmp_path), tmp_path / "out", scale=0.001)
    assert not (tmp_path / "out").exists()


def test_a_batch_grasp_file_is_simulated_again_with_the_sets_own_hulls(tmp_path):
    """The grasp file records the collision pieces its trials used, so `opgrasp simulate` on it
    builds the same scene (no convex decomposition of the STL) and gives the same outcomes."""
    from opgrasp.batch import run_batch
    from opgrasp.planner.objects import resolve_object
    from opgrasp.results import simulate_file
    name, ref = SUBSET[1]
    run_batch([(name, ref)], tmp_path, top=3, validate=None)
    data = json.loads((tmp_path / f"{name}.grasps.json").read_text())
    assert data["object"]["collision"].endswith(f"{name}.hulls.json")
    obj = resolve_object(data["object"])
    assert obj.parts == _obj(ref).parts and len(obj.parts) > 0
    again = simulate_file(tmp_path / f"{name}.grasps.json", protocol="table", top=3)
    batch = json.loads((tmp_path / f"{name}.results.json").read_text())
    assert [t["outcome"] for t in again["trials"]] == [t["outcome"] for t in batch["trials"]]
    assert [t["slip_m"] for t in again["trials"]] == [t["slip_m"] for t in batch["trials"]]
