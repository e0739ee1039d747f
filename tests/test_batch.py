"""Batches: one results file per object, a summary, and resuming without recomputing finished objects."""
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import trimesh

from opgrasp.errors import OpgraspError
from opgrasp.batch import (resolve_objects, run_batch, simulated_indices, summary_row)
from opgrasp.cli import main
from opgrasp.planner.grasps import read_grasp_file
from opgrasp.results import simulate_file

OBJECTS = ["builtin:box", "builtin:cylinder"]
SKIP_TIMES = ("plan_seconds", "sim_seconds", "resumed")


def _rows(summary):
    return {r["name"]: {k: v for k, v in r.items() if k not in SKIP_TIMES} for r in summary["objects"]}


@pytest.fixture(scope="module")
def first(tmp_path_factory):
    out = tmp_path_factory.mktemp("batch")
    seen = []
    summary = run_batch(OBJECTS, out, top=4, seed=0, progress=seen.append)
    return out, summary, seen


def test_batch_writes_grasps_results_and_summary_for_every_object(first):
    out, summary, seen = first
    assert [r["name"] for r in seen] == ["box", "cylinder"] and not any(r["resumed"] for r in seen)
    for name in ("box", "cylinder"):
        data, grasps = read_grasp_file(out / f"{name}.grasps.json")
        assert data["planner"]["name"] == "paper" and len(grasps) > 10
        assert data["planner"]["support_plane"] == [0.0, 0.0, 1.0, 0.0]    # the table under the object
        results = json.loads((out / f"{name}.results.json").read_text())
        assert results["format"] == "opgrasp.results/1" and results["protocol"] == "table"
        assert [t["index"] for t in results["trials"]] == [0, 1, 2, 3]
        row = results["batch"]["row"]
        assert row["candidates"] == len(grasps) and row["simulated"] == 4
        assert row["top1"] == results["trials"][0]["success"]
        assert row["top10_n"] == 4 and row["success_all"] is None   # only the best 4 were run
    stored = json.loads((out / "summary.json").read_text())
    assert stored["format"] == "opgrasp.batch/1" and "machine" in stored
    assert [r["name"] for r in stored["objects"]] == ["box", "cylinder"]
    assert stored["overall"]["objects"] == 2 and stored["overall"]["simulated"] == 8
    table = (out / "summary.md").read_text()
    assert "| box |" in table and "| cylinder |" in table and "**overall**" in table


def test_batch_trials_match_simulating_the_written_grasp_file(first):
    out, _, _ = first
    again = simulate_file(out / "box.grasps.json", top=4)
    stored = json.loads((out / "box.results.json").read_text())
    assert [t["outcome"] for t in again["trials"]] == [t["outcome"] for t in stored["trials"]]


def test_rerun_resumes_everything_and_deleting_one_result_recomputes_only_it(first, tmp_path):
    out, summary, _ = first
    mtimes = {p.name: p.stat().st_mtime_ns for p in out.glob("*.json") if p.name != "summary.json"}
    seen = []
    again = run_batch(OBJECTS, out, top=4, seed=0, progress=seen.append)
    assert again["computed"] == 0 and all(r["resumed"] for r in seen)
    assert _rows(again) == _rows(summary)
    (out / "cylinder.results.json").unlink()
    seen = []
    again = run_batch(OBJECTS, out, top=4, seed=0, progress=seen.append)
    assert again["computed"] == 1
    assert [(r["name"], r["resumed"]) for r in seen] == [("box", True), ("cylinder", False)]
    for name in ("box.grasps.json", "box.results.json"):
        assert (out / name).stat().st_mtime_ns == mtimes[name]
    assert _rows(again) == _rows(summary)    # same seed, same grasps and outcomes


def test_broken_or_stale_results_are_recomputed(first):
    out, _, _ = first
    path = out / "box.results.json"
    path.write_text(path.read_text()[:200])          # a half-written file (not from us: we write atomically)
    again = run_batch(OBJECTS, out, top=4, seed=0)
    assert again["computed"] == 1 and json.loads(path.read_text())["batch"]["row"]["name"] == "box"
    before = path.read_bytes()
    with pytest.raises(OpgraspError, match="other settings.*top"):   # never silently replaced
        run_batch(OBJECTS, out, top=3, seed=0)
    assert path.read_bytes() == before
    again = run_batch(OBJECTS, out.parent / "top3", top=3, seed=0)   # a new folder: nothing is reused
    assert again["computed"] == 2 and again["overall"]["simulated"] == 6


def test_killed_batch_resumes_where_it_stopped(tmp_path, capsys):
    out = tmp_path / "killed"
    argv = ["batch", "builtin:box,cylinder,stacked-cylinders", "-o", str(out), "--top", "4"]
    proc = subprocess.Popen([sys.executable, "-m", "opgrasp.cli", *argv],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while not (out / "box.results.json").exists():
            assert proc.poll() is None and time.monotonic() < deadline, "batch ended before its first object"
            time.sleep(0.005)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    finished = sorted(p.name for p in out.glob("*.results.json"))
    assert "box.results.json" in finished and len(finished) < 3, "killed too late to test resuming"
    assert not (out / "summary.json").exists()
    box_mtime = (out / "box.results.json").stat().st_mtime_ns
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert f"{3 - len(finished)} object(s) computed, {len(finished)} resumed" in printed
    assert (out / "box.results.json").stat().st_mtime_ns == box_mtime
    summary = json.loads((out / "summary.json").read_text())
    assert [r["name"] for r in summary["objects"]] == ["box", "cylinder", "stacked-cylinders"]
    assert all(len(json.loads((out / f"{n}.results.json").read_text())["trials"]) == 4
               for n in ("box", "cylinder", "stacked-cylinders"))


def test_folder_of_meshes_with_the_antipodal_planner(tmp_path):
    meshes = tmp_path / "meshes"
    meshes.mkdir()
    trimesh.creation.box(extents=(0.06, 0.08, 0.10)).apply_translation((0, 0, 0.05)).export(meshes / "carton.stl")
    (meshes / "notes.txt").write_text("not a mesh")
    assert resolve_objects(str(meshes)) == [("carton", str(meshes / "carton.stl"))]
    summary = run_batch(str(meshes), tmp_path / "out", planner="antipodal", top=2, seed=1)
    row = summary["objects"][0]
    assert row["name"] == "carton" and row["candidates"] > 0 and row["simulated"] == 2
    data, grasps = read_grasp_file(tmp_path / "out" / "carton.grasps.json")
    assert data["planner"]["name"] == "antipodal" and data["planner"]["table_z"] == 0.0
    # 6 and 8 cm pairs of faces fit the 10 cm hand; the 10 cm pair does not (2.5 mm noise).
    near = np.abs(grasps.widths[:, None] - np.array([0.06, 0.08])[None]).min(axis=1)
    assert np.all(near < 0.015) and np.all(grasps.widths < 0.095)


def test_all_grasps_rate_is_stratified_over_top_and_sample():
    # 100 grasps: the best 10 all lift; of a sample of 10 of the other 90, 5 lift -> 10 + 0.5 x 90 of 100.
    idx = np.concatenate([np.arange(10), np.arange(20, 30)])
    trials = [{"index": int(i), "success": bool(i < 10 or i % 2), "outcome": "lifted" if (i < 10 or i % 2) else "dropped"}
              for i in idx]
    row = summary_row("x", "builtin:x", trials, 100, 10, 0.0, 0.0)
    assert row["success_all"] == pytest.approx(0.55)
    assert row["success_simulated"] == pytest.approx(0.75) and row["top1"] is True and row["top10"] == 1.0
    assert summary_row("x", "x", [], 0, 10, 0.0, 0.0)["top1"] is False     # no grasp: the object failed


def test_simulated_indices_are_the_head_plus_a_seeded_sorted_sample():
    a = simulated_indices(50, 5, 10, seed=3)
    assert list(a[:5]) == [0, 1, 2, 3, 4] and len(set(a)) == 15 and (np.diff(a[5:]) > 0).all() and a[5] >= 5
    np.testing.assert_array_equal(a, simulated_indices(50, 5, 10, seed=3))
    assert list(simulated_indices(3, 5, 10, seed=0)) == [0, 1, 2]
    assert len(simulated_indices(50, None, None, seed=0)) == 50


def test_bad_inputs_raise_one_clear_error(tmp_path, monkeypatch):
    with pytest.raises(OpgraspError, match="neither a folder of meshes nor a set"):
        resolve_objects(str(tmp_path / "missing"))
    with pytest.raises(OpgraspError, match="holds no mesh files"):
        resolve_objects(str(tmp_path))
    with pytest.raises(OpgraspError, match="unknown builtin object"):
        resolve_objects("builtin:box,teapot")
    with pytest.raises(OpgraspError, match="planner 'gpd' unknown"):
        run_batch(OBJECTS, tmp_path, planner="gpd")
    with pytest.raises(OpgraspError, match="--workers"):
        run_batch(OBJECTS, tmp_path, workers=0)
    monkeypatch.setitem(sys.modules, "ray", None)             # as if Ray were not installed
    with pytest.raises(OpgraspError, match=r"pip install -e \.\[ray\]"):
        run_batch(["builtin:box"], tmp_path / "r", top=1, use_ray=True)


def test_ray_runs_the_same_per_object_function(first, tmp_path):
    pytest.importorskip("ray")
    _, local, _ = first
    summary = run_batch(OBJECTS, tmp_path, top=4, seed=0, workers=2, use_ray=True)
    assert summary["executor"] == "ray" and summary["computed"] == 2
    assert _rows(summary) == _rows(local)


def _summary(planner, rows):
    from opgrasp.batch import batch_settings, summarize_batch
    return summarize_batch(rows, batch_settings(planner=planner, top=10))


def _row(name, n, top1, top10, all_):
    return {"name": name, "source": name, "candidates": n, "simulated": min(n, 10), "top1": top1, "top10": top10,
            "top10_n": min(n, 10), "success_simulated": top10, "success_all": all_, "outcomes": {},
            "plan_seconds": 0.1, "sim_seconds": 0.1}


def test_compare_states_where_the_baseline_wins_and_the_goals():
    from opgrasp.experiments.compare import compare_markdown, join
    paper = _summary("paper", [_row("a", 50, True, 1.0, 0.9), _row("b", 0, False, None, None)])
    base = _summary("antipodal", [_row("a", 80, True, 0.8, 0.5), _row("b", 30, True, 0.5, 0.4)])
    result = join({"paper": paper, "antipodal": base})
    assert {(w["name"], w["metric"]) for w in result["baseline_wins"]} == {("b", "top1"), ("b", "top10"),
                                                                         ("b", "success_all")}
    g = result["goals"]
    assert g["paper_top1"] == 0.5 and not g["top1_met"]
    assert g["all_grasps_points_mean"] == pytest.approx(100 * (0.9 - 0.45))          # means over objects with grasps
    assert g["all_grasps_points_pooled"] == pytest.approx(100 * (0.9 - (40 + 12) / 110), abs=0.1)
    assert g["all_grasps_met"]
    text = compare_markdown(result)
    assert "| paper | 1/2 |" in text and "b (100.0 % vs 0.0 %)" in text


def test_compare_cli_writes_report_json_and_figure(tmp_path, capsys):
    out = tmp_path / "cmp"
    assert main(["compare", "builtin:box,cylinder", "-o", str(out), "--top", "2", "--sample", "2"]) == 0
    assert "Paper planner vs antipodal baseline" in capsys.readouterr().out
    data = json.loads((out / "compare.json").read_text())
    assert [r["name"] for r in data["objects"]] == ["box", "cylinder"] and data["settings"]["support"] is True
    for planner in ("paper", "antipodal"):
        batch = json.loads((out / planner / "summary.json").read_text())
        assert data["overall"][planner] == batch["overall"] and batch["overall"]["simulated"] == 8
    assert (out / "compare.png").read_bytes()[:4] == b"\x89PNG" and "## Where the baseline wins" in (out / "compare.md").read_text()


def test_batch_records_the_sampling_actually_used_and_the_physics(first):
    from opgrasp.planner.gripper import load_gripper
    from opgrasp.sim import physics_dict, resolve
    out, summary, _ = first
    rows = {r["name"]: r for r in summary["objects"]}
    assert rows["box"]["points"] == 8400 and rows["cylinder"]["points"] == 10800     # the paper's counts
    cyl = json.loads((out / "cylinder.results.json").read_text())
    assert cyl["batch"]["sampling"]["points_count"] == 10800
    assert read_grasp_file(out / "cylinder.grasps.json")[0]["planner"]["sampling"]["points_count"] == 10800
    assert cyl["batch"]["settings"]["physics"] == physics_dict(resolve(None, load_gripper()))
    assert "seconds" not in json.loads((out / "box.grasps.json").read_text())["stats"]


def test_a_physics_change_is_never_resumed(first, tmp_path):
    import shutil
    out = tmp_path / "old"
    shutil.copytree(first[0], out)
    res = json.loads((out / "box.results.json").read_text())
    res["batch"]["settings"]["physics"]["timestep"] *= 2          # results from an older physics
    (out / "box.results.json").write_text(json.dumps(res))
    (out / "summary.json").unlink()
    with pytest.raises(OpgraspError, match="other settings.*physics"):
        run_batch(OBJECTS, out, top=4, seed=0)


def test_bad_objects_become_error_rows_and_the_batch_goes_on(tmp_path, capsys):
    meshes = tmp_path / "my@meshes"                                   # an '@' in the path
    meshes.mkdir()
    trimesh.creation.box(extents=(0.06, 0.08, 0.10)).apply_translation((0, 0, 0.05)).export(meshes / "good@1.stl")
    trimesh.creation.box(extents=(60, 80, 100)).export(meshes / "millimetres.stl")
    (meshes / "unreadable.stl").write_bytes(b"\x00garbage" * 10)
    open_box = trimesh.creation.box(extents=(0.05, 0.05, 0.05))
    open_box.faces = open_box.faces[:-2]
    open_box.export(meshes / "open.stl")
    out = tmp_path / "out"
    out.mkdir()
    (out / ".good@1.grasps.json.x1y2.tmp").write_text("left by a killed run")
    code = main(["batch", str(meshes), "-o", str(out), "--top", "1"])
    printed = capsys.readouterr().out
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    rows = {r["name"]: r for r in summary["objects"]}
    assert sorted(rows) == ["good@1", "millimetres", "open", "unreadable"]
    assert rows["good@1"]["simulated"] == 1 and "error" not in rows["good@1"]
    assert "millimetres" in rows["millimetres"]["error"] and "not a closed surface" in rows["open"]["error"]
    assert rows["unreadable"]["error"] and all(rows[n]["top1"] is False for n in ("millimetres", "open", "unreadable"))
    assert summary["overall"]["objects"] == 4 and summary["overall"]["objects_with_grasps"] == 1
    assert "| millimetres (error) |" in printed and "error: open: mesh" in printed and "3 failed" in printed
    assert not list(out.glob(".*.tmp"))                                # stale temporary files removed


def test_batch_preset_paper_is_the_papers_planner_and_is_recorded(tmp_path, capsys):
    # hex_bar on the table: the paper's fully open hand finds nothing, the everyday preset does
    for preset in ("paper", "everyday"):
        assert main(["batch", "everyday:hex_bar", "-o", str(tmp_path / preset), "--preset", preset,
                     "--top", "1", "--validate", "1", "--validate-trials", "1", "--validate-max", "1"]) == 0
    paper = json.loads((tmp_path / "paper" / "summary.json").read_text())
    everyday = json.loads((tmp_path / "everyday" / "summary.json").read_text())
    assert paper["settings"]["preset"] == "paper" and everyday["settings"]["preset"] == "everyday"
    assert paper["settings"]["planner_config"]["pregrasp_margin"] is None
    assert everyday["settings"]["planner_config"]["pregrasp_margin"] == pytest.approx(0.020)
    assert read_grasp_file(tmp_path / "paper" / "hex_bar.grasps.json")[1].poses.shape[0] == 0
    assert read_grasp_file(tmp_path / "everyday" / "hex_bar.grasps.json")[1].poses.shape[0] > 0
    assert "preset paper" in (tmp_path / "paper" / "summary.md").read_text()
    with pytest.raises(OpgraspError, match="preset 'fast' unknown; use one of everyday, paper"):
        run_batch(["everyday:hex_bar"], tmp_path / "bad", preset="fast")


def test_compare_passes_the_preset_to_the_paper_planner_only(tmp_path, capsys):
    out = tmp_path / "cmp"
    assert main(["compare", "everyday:hex_bar", "-o", str(out), "--top", "1", "--sample", "0", "--preset", "paper",
                 "--validate", "1", "--validate-trials", "1"]) == 0
    paper = json.loads((out / "paper" / "summary.json").read_text())["settings"]
    base = json.loads((out / "antipodal" / "summary.json").read_text())["settings"]
    assert paper["preset"] == "paper" and paper["planner_config"]["pregrasp_margin"] is None
    assert base["preset"] is None
    assert json.loads((out / "paper" / "summary.json").read_text())["overall"]["candidates"] == 0   # fully open


def test_planner_settings_over_the_preset_are_applied_recorded_and_checked(tmp_path):
    """The phone lies flat (9 mm): its grasps are backed off until the hand clears the table by
    `support_margin`, so the setting shows in every grasp's lowest hand point."""
    from opgrasp.planner.gripper import load_gripper
    from opgrasp.planner.search import hand_heights
    lowest = {}
    for margin in (None, 0.006):
        out = tmp_path / f"m{margin}"
        run_batch(["everyday:phone"], out, top=1, planner_set=None if margin is None else {"support_margin": margin})
        data, grasps = read_grasp_file(out / "phone.grasps.json")
        assert len(grasps) > 0
        lowest[margin] = hand_heights(grasps.poses, load_gripper(), np.array([0.0, 0.0, 1.0]), grasps.openings).min()
        settings = json.loads((out / "summary.json").read_text())["settings"]
        assert settings.get("planner_set") == (None if margin is None else {"support_margin": margin})
        assert data["planner"]["support_margin"] == pytest.approx(0.002 if margin is None else margin)
    assert 0.002 <= lowest[None] < 0.004 and lowest[0.006] >= 0.006 - 1e-6, lowest
    with pytest.raises(OpgraspError, match="planner setting.s. seed, voxel_size_mm cannot be set here"):
        run_batch(["everyday:phone"], tmp_path / "bad", planner_set={"voxel_size_mm": 3, "seed": 1})
    with pytest.raises(OpgraspError, match="paper planner only"):
        run_batch(["everyday:phone"], tmp_path / "bad", planner="antipodal", planner_set={"support_margin": 0.004})


def test_physics_settings_over_the_default_run_every_trial_and_are_recorded(tmp_path):
    out = tmp_path / "tors"
    run_batch(["builtin:box"], out, top=1, physics_set={"friction": (1.0, 0.002, 1e-4)})
    settings = json.loads((out / "summary.json").read_text())["settings"]
    assert settings["physics_set"] == {"friction": [1.0, 0.002, 1e-4]}
    assert settings["physics"]["friction"] == [1.0, 0.002, 1e-4]
    results = json.loads((out / "box.results.json").read_text())
    assert results["physics"]["friction"] == [1.0, 0.002, 1e-4]       # what the trials ran with
    with pytest.raises(OpgraspError, match="physics setting.s. grip unknown"):
        run_batch(["builtin:box"], tmp_path / "bad", physics_set={"grip": 10})
    with pytest.raises(OpgraspError, match="settings"):                   # a resume with other physics is refused
        run_batch(["builtin:box"], out, top=1)


def test_pads_friction_and_grip_force_run_the_whole_batch_and_are_recorded(tmp_path):
    """The 0.29 kg box: at mu 0.3 and 2 N per pad the pads bear 2 mu F = 1.2 N against its 2.8 N
    weight, so every simulated grasp drops; the planner, validation and trials all used them."""
    out = tmp_path / "weak"
    summary = run_batch(["builtin:box"], out, top=2, validate=2, validate_trials=2, validate_max=2,
                        friction=0.3, grip_force=2.0)
    settings = summary["settings"]
    assert settings["friction"] == 0.3 and settings["grip_force"] == 2.0
    assert settings["physics"]["friction"][0] == 0.3 and settings["physics"]["grip_force"] == 2.0
    assert settings["validate"]["friction_range"] == [0.15, 0.3]
    data, _ = read_grasp_file(out / "box.grasps.json")
    assert data["planner"]["friction"] == 0.3 and data["gripper"]["max_grip_force"] == 2.0
    results = json.loads((out / "box.results.json").read_text())
    assert results["physics"]["grip_force"] == 2.0 and results["outcomes"]["lifted"] == 0
    with pytest.raises(OpgraspError, match="grip-force"):
        run_batch(["builtin:box"], tmp_path / "bad", grip_force=-1.0)
    # the baseline at the same pads: its trials run at them, and its grasp files record the friction
    base = run_batch(["builtin:box"], tmp_path / "base", planner="antipodal", top=2, friction=0.3, grip_force=2.0)
    assert base["settings"]["physics"]["friction"][0] == 0.3 and "planner_set" not in base["settings"]
    data, _ = read_grasp_file(tmp_path / "base" / "box.grasps.json")
    assert data["planner"]["friction"] == 0.3 and data["planner"]["friction_coef"] != 0.3
    results = json.loads((tmp_path / "base" / "box.results.json").read_text())
    assert results["physics"]["friction"][0] == 0.3 and results["outcomes"]["lifted"] == 0
    assert simulate_file(tmp_path / "base" / "box.grasps.json", top=1)["physics"]["friction"][0] == 0.3
    # the settings keep everything else: the mesh scale, the physics_set's torsional coefficient, and
    # the held-out draws take the pads' friction range without validation too
    from opgrasp.batch import batch_settings
    s = batch_settings(friction=0.5, scale=0.001, physics_set={"friction": (1.0, 0.001, 1e-4)},
                       eval_perturbations=4)
    assert s["scale"] == 0.001 and s["physics"]["friction"] == [0.5, 0.001, 1e-4]
    assert s["heldout"]["friction_range"] == [0.25, 0.5]
    assert batch_settings(friction=0.5, scale=0.001) != batch_settings(friction=0.5, scale=0.002)
    with pytest.raises(OpgraspError, match="settings"):                   # other pads are never resumed
        run_batch(["builtin:box"], out, top=2, validate=2, validate_trials=2, validate_max=2, friction=0.3)
