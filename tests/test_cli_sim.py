"""The simulation commands end to end: simulate, run, demo, paper --quick, view without a display."""
import json


from opgrasp.cli import main


def test_plan_then_simulate_writes_results_in_grasp_order(tmp_path, capsys):
    grasps = tmp_path / "box.grasps.json"
    assert main(["plan", "--object", "box", "-o", str(grasps)]) == 0
    results = tmp_path / "box.results.json"
    assert main(["simulate", str(grasps), "--top", "3", "-o", str(results)]) == 0
    assert "success rate" in capsys.readouterr().out
    data = json.loads(results.read_text())
    assert data["format"] == "opgrasp.results/1" and data["protocol"] == "table"
    assert [t["index"] for t in data["trials"]] == [0, 1, 2]
    assert all(t["outcome"] == "lifted" for t in data["trials"])     # the box's best three
    assert data["physics"]["timestep"] > 0


def test_run_plans_and_simulates(tmp_path, capsys):
    out = tmp_path / "c.grasps.json"
    assert main(["run", "--object", "cylinder", "--top", "2", "--protocol", "float", "-o", str(out)]) == 0
    res = json.loads((tmp_path / "c.results.json").read_text())
    assert res["protocol"] == "float" and len(res["trials"]) == 2


def test_simulate_refuses_an_old_grasp_file_with_one_line(tmp_path, capsys):
    old = tmp_path / "old.grasps.json"
    old.write_text(json.dumps({"format": "opgrasp.grasps/0", "grasps": []}))
    out = tmp_path / "x.results.json"
    assert main(["simulate", str(old), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "format" in err[0] and not out.exists()


def test_demo_writes_report_and_picture(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "-o", str(out), "--top", "3"]) == 0
    report = (out / "report.md").read_text()
    assert "Lift success of the top 3" in report and (out / "box.png").stat().st_size > 10_000
    assert "opgrasp run --mesh PATH.stl" in report and "next: your own object" in capsys.readouterr().out


def test_paper_quick_report_has_every_section(tmp_path, capsys):
    out = tmp_path / "paper"
    assert main(["paper", "--quick", "-o", str(out), "--workers", "1"]) == 0
    text = (out / "report.md").read_text()
    for section in ("Table 1 (box)", "Table 2 (cylinder)", "Data reduction", "Stage timings",
                    "Lift success of the candidates", "support plane", "The criterion study", "Where the criterion"):
        assert section in text
    report = json.loads((out / "report.json").read_text())
    assert report["experiments"]["box"]["stats"]["points"] == 8400
    assert report["experiments"]["cylinder"]["stats"]["points"] == 10800
    assert {"table", "float"} <= set(report["criterion"])
    for name in ("labels_box", "hough_box", "hough_cylinder", "grasps_box", "area_table"):
        assert (out / report["figures"][name]).exists()


def test_view_without_display_is_one_clear_line(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    grasps = tmp_path / "b.grasps.json"
    assert main(["plan", "--object", "box", "-o", str(grasps)]) == 0
    capsys.readouterr()
    assert main(["view", str(grasps), "--index", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "display" in err[0].lower()


def test_run_from_two_simulated_cameras_lifts_the_box(tmp_path, capsys):
    out = tmp_path / "cam.grasps.json"
    assert main(["run", "--object", "box", "--view-from", "camera", "--views", "2", "--top", "2", "-o", str(out)]) == 0
    res = json.loads((tmp_path / "cam.results.json").read_text())
    assert [t["outcome"] for t in res["trials"]] == ["lifted", "lifted"]


def test_pads_friction_and_grip_force_reach_the_planner_the_validation_and_the_trials(tmp_path, capsys):
    """A 0.3 kg box held by two pads: 2 mu F = 40 N at the defaults lifts it; at mu 0.3 and 2 N per
    pad the pads can bear 1.2 N against its 2.9 N weight, so every trial drops it."""
    runs = {}
    for name, flags in (("default", []), ("weak", ["--friction", "0.3", "--grip-force", "2"])):
        out = tmp_path / f"{name}.grasps.json"
        assert main(["run", "--object", "box", "--mass", "0.3", "--top", "3", "--validate", "3",
                     "--validate-trials", "2", "-o", str(out), *flags]) == 0
        runs[name] = (json.loads(out.read_text()), json.loads((tmp_path / f"{name}.results.json").read_text()))
        # a validation whose best grasp mostly fails says so (the weak pads), a good one does not
        assert ("the best validated grasp lifts in 0 %" in capsys.readouterr().err) == (name == "weak")
    grasps, results = runs["weak"]
    assert grasps["gripper"]["max_grip_force"] == 2.0 and grasps["planner"]["friction"] == 0.3
    assert grasps["validation"]["config"]["friction_range"] == [0.15, 0.3]
    assert grasps["validation"]["physics"]["friction"][0] == 0.3 and grasps["validation"]["physics"]["grip_force"] == 2.0
    assert results["physics"]["friction"][0] == 0.3 and results["physics"]["grip_force"] == 2.0
    assert results["outcomes"]["lifted"] == 0 and runs["default"][1]["outcomes"]["lifted"] == 3
    # simulate reads the file's friction, and --friction overrides it
    again = tmp_path / "again.results.json"
    assert main(["simulate", str(tmp_path / "weak.grasps.json"), "--top", "1", "-o", str(again)]) == 0
    assert json.loads(again.read_text())["physics"]["friction"][0] == 0.3
    assert main(["simulate", str(tmp_path / "weak.grasps.json"), "--top", "1", "--friction", "1", "-o", str(again)]) == 0
    assert json.loads(again.read_text())["physics"]["friction"][0] == 1.0
    # grasps planned at the defaults, executed at the weak pads: every one drops, and the results
    # file records the gripper it ran
    assert main(["simulate", str(tmp_path / "default.grasps.json"), "--top", "3", "--friction", "0.3", "--grip-force", "2",
                 "-o", str(again)]) == 0
    weak = json.loads(again.read_text())
    assert weak["gripper"]["max_grip_force"] == 2.0 and weak["physics"]["grip_force"] == 2.0
    assert weak["outcomes"].get("lifted", 0) == 0 and sum(weak["outcomes"].values()) == 3


def test_bad_pad_values_are_one_line_and_write_nothing(tmp_path, capsys):
    out = tmp_path / "x.grasps.json"
    for flags in (["--friction", "0"], ["--friction", "nan"], ["--grip-force", "-3"], ["--grip-force", "9e9"]):
        try:
            code = main(["plan", "--object", "box", "-o", str(out), *flags])
        except SystemExit as exc:
            code = exc.code
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1 and flags[0] in err[0] and not out.exists(), (flags, err)
