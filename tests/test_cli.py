"""The command line: a grasp file that other tools can read, and one clear error line per bad input."""
import json
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from opgrasp.errors import OpgraspError
from opgrasp.cli import main
from opgrasp.planner.grasps import read_grasp_file


def _run(argv, capsys):
    code = main(argv)
    out = capsys.readouterr()
    return code, out.out, out.err


def test_plan_writes_a_complete_grasp_file(tmp_path, capsys):
    out = tmp_path / "box.grasps.json"
    code, stdout, _ = _run(["plan", "--object", "box", "-o", str(out), "--seed", "3"], capsys)
    assert code == 0 and "candidate poses" in stdout
    data = json.loads(out.read_text())
    assert data["format"] == "opgrasp.grasps/1" and data["units"] == "m"
    assert data["object"]["source"] == "builtin:box"
    assert data["gripper"]["max_opening"] == pytest.approx(0.1)
    assert data["planner"]["seed"] == 3 and data["planner"]["voxel_size"] == pytest.approx(0.01)
    assert data["planner"]["sampling"]["points_count"] == 8400
    for key in ("points", "voxels", "voxels_pruned", "candidates"):
        assert key in data["stats"]
    assert "seconds" not in data["stats"]          # timings are printed, never written (determinism)
    assert data["support"] == {"plane": [0.0, 0.0, 1.0, 0.0]}   # the table rule: under the box's base
    g = data["grasps"][0]
    assert np.array(g["pose"]).shape == (4, 4) and g["width"] > 0 and g["contact_area"] > 0
    assert data["stats"]["candidates"] == len(data["grasps"])


def test_same_seed_gives_identical_bytes(tmp_path, capsys):
    files = []
    for name in ("a", "b"):
        out = tmp_path / f"{name}.grasps.json"
        code, stdout, _ = _run(["plan", "--object", "cylinder", "-o", str(out)], capsys)
        assert code == 0 and "time hough" in stdout          # timings go to the screen
        files.append(out.read_bytes())
    assert files[0] == files[1]
    other = tmp_path / "c.grasps.json"
    assert _run(["plan", "--object", "cylinder", "--seed", "1", "-o", str(other)], capsys)[0] == 0
    assert other.read_bytes() != files[0]


def test_api_keeps_timings_in_stats():
    import opgrasp
    job = opgrasp.plan("box", seed=0)
    assert set(job.stats["seconds"]) >= {"hough", "voxels", "pruning", "search", "total"}
    assert "seconds" not in job.to_dict()["stats"] and job.to_dict()["support"] is None


def test_keep_rejected_writes_rejected_poses_with_reasons(tmp_path, capsys):
    out = tmp_path / "r.grasps.json"
    assert _run(["plan", "--object", "box", "-o", str(out), "--keep-rejected"], capsys)[0] == 0
    grasps = json.loads(out.read_text())["grasps"]
    rejected = [g for g in grasps if not g["accepted"]]
    assert rejected and all(g["reason"] in ("area", "width", "palm", "finger", "support", "hold") for g in rejected)
    first_rejected = next(i for i, g in enumerate(grasps) if not g["accepted"])
    assert all(g["accepted"] for g in grasps[:first_rejected])


def _bad_inputs(tmp_path):
    empty = tmp_path / "empty.npy"
    np.save(empty, np.zeros((0, 6)))
    nan = tmp_path / "nan.npy"
    arr = np.ones((100, 6))
    arr[3, 1] = np.nan
    np.save(nan, arr)
    zero = tmp_path / "zero.npy"
    arr = np.ones((100, 6))
    arr[:, 3:] = 0
    np.save(zero, arr)
    mm = tmp_path / "mm.stl"
    trimesh.creation.box(extents=[80, 120, 160]).export(mm)
    big = tmp_path / "big.stl"
    trimesh.creation.box(extents=[0.3, 0.3, 0.3]).export(big)
    shape = tmp_path / "shape.npy"
    np.save(shape, np.ones((10, 4)))
    return [
        (["--mesh", str(tmp_path / "missing.stl")], "not found"),
        (["--points", str(empty)], "empty"),
        (["--points", str(nan)], "NaN"),
        (["--points", str(zero)], "zero length"),
        (["--points", str(shape)], "N x 6"),
        (["--mesh", str(mm)], "--scale"),
        (["--mesh", str(big)], "opening"),
        (["--object", "teapot"], "unknown object"),
    ]


def test_each_bad_input_gives_one_error_line_and_no_file(tmp_path, capsys):
    for args, message in _bad_inputs(tmp_path):
        out = tmp_path / "out.grasps.json"
        code, _, err = _run(["plan", *args, "-o", str(out)], capsys)
        assert code != 0, args
        lines = err.strip().splitlines()
        assert len(lines) == 1 and message in lines[0], (args, err)
        assert not out.exists()
        assert not list(tmp_path.glob(".out.grasps.json*"))


def test_millimetre_mesh_plans_with_scale(tmp_path, capsys):
    mm = tmp_path / "mm.stl"
    trimesh.creation.box(extents=[80, 120, 160]).export(mm)
    out = tmp_path / "mm.grasps.json"
    code, _, _ = _run(["plan", "--mesh", str(mm), "--scale", "0.001", "-o", str(out)], capsys)
    assert code == 0
    data, grasps = read_grasp_file(out)
    assert data["object"]["scale"] == 0.001 and len(grasps) > 0
    np.testing.assert_allclose(grasps.widths, 0.08, atol=0.01)


def test_points_file_round_trip(tmp_path, capsys):
    from opgrasp.planner.cloud import sample_cloud
    from opgrasp.planner.objects import load_builtin
    cloud = sample_cloud(load_builtin("box").mesh, seed=0)
    path = tmp_path / "box.npy"
    np.save(path, np.hstack([cloud.points, cloud.normals]))
    out = tmp_path / "p.grasps.json"
    assert _run(["plan", "--points", str(path), "-o", str(out)], capsys)[0] == 0
    assert len(read_grasp_file(out)[1]) > 50


def test_bad_flag_is_one_line(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["plan", "--object", "box", "-o", "x.json", "--voxel-mm", "ten"])
    assert exc.value.code == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_wrong_grasp_file_version_is_refused(tmp_path):
    path = tmp_path / "old.grasps.json"
    path.write_text(json.dumps({"format": "opgrasp.grasps/0", "grasps": []}))
    with pytest.raises(OpgraspError, match="format"):
        read_grasp_file(path)


def test_planner_imports_and_plans_without_mujoco():
    code = ("import sys; sys.modules['mujoco'] = None\n"
            "import opgrasp\nfrom opgrasp.planner.pipeline import plan\n"
            "job = plan('box', seed=0)\nassert len(job.grasps) > 0\n"
            "assert sys.modules['mujoco'] is None\n")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_cli_plan_never_imports_mujoco(tmp_path):
    code = ("import sys; sys.modules['mujoco'] = None\n"
            "from opgrasp.cli import main\n"
            f"assert main(['plan', '--object', 'box', '-o', {str(tmp_path / 'b.json')!r}]) == 0\n"
            "assert 'opgrasp.sim' not in sys.modules\n")
    subprocess.run([sys.executable, "-c", code], check=True, stdout=subprocess.DEVNULL)


def test_preset_paper_plans_the_papers_pipeline_and_says_so_in_the_file(tmp_path):
    out = {}
    for preset in ("paper", "everyday"):
        path = tmp_path / f"{preset}.grasps.json"
        assert main(["plan", "--object", "box", "--preset", preset, "-o", str(path)]) == 0
        out[preset] = json.loads(path.read_text())
    assert out["paper"]["planner"]["offer_criterion"] is False and out["everyday"]["planner"]["offer_criterion"] is True
    # the paper's box at seed 0: 1,152 occupied voxels (the everyday preset splits two-faced voxels: more)
    assert out["paper"]["stats"]["voxels_occupied"] == 1152 < out["everyday"]["stats"]["voxels_occupied"]
