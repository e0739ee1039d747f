"""`opgrasp compare` passes batch's validation and held-out flags on to both planners' batches."""
import json

from opgrasp.cli import main


def test_compare_passes_validation_and_heldout_flags_to_both_planners(tmp_path, capsys):
    out = tmp_path / "cmp"
    assert main(["compare", "everyday:hex_bar", "-o", str(out), "--top", "1", "--sample", "0",
                 "--validate", "1", "--validate-trials", "2", "--validate-max", "1", "--validate-nominal", "off",
                 "--eval-perturbations", "1", "--eval-seed", "5"]) == 0
    for planner in ("paper", "antipodal"):
        settings = json.loads((out / planner / "summary.json").read_text())["settings"]
        assert settings["validate"]["max_candidates"] == 1 and settings["validate"]["nominal"] == "off"
        assert settings["validate"]["trials"] == 2
        assert settings["heldout"]["trials"] == 1 and settings["heldout"]["seed"] == 5
    base = json.loads((out / "antipodal" / "summary.json").read_text())["settings"]["planner_config"]
    assert base["pregrasp_margin"] == 0.02        # the everyday preset's opening rule for the baseline too
    assert "Pre-grasp opening: paper planner at width + 20 mm" in (out / "compare.md").read_text()


def _row(name, n, top1, top10, all_):
    return {"name": name, "source": name, "candidates": n, "simulated": min(n, 10), "top1": top1, "top10": top10,
            "top10_n": min(n, 10), "success_simulated": top10, "success_all": all_, "outcomes": {},
            "plan_seconds": 0.1, "sim_seconds": 0.1}


def test_all_grasps_goal_is_not_claimed_when_only_the_best_grasps_were_simulated():
    from opgrasp.batch import batch_settings, summarize_batch
    from opgrasp.experiments.compare import compare_markdown, join

    def summary(planner, rows):
        return summarize_batch(rows, batch_settings(planner=planner, top=10, sample=0))
    # a: 50 grasps, only the best 10 simulated (all grasps unknown); b: 5 grasps, all simulated
    paper = summary("paper", [_row("a", 50, True, 1.0, None), _row("b", 5, True, 1.0, 1.0)])
    base = summary("antipodal", [_row("a", 80, True, 0.8, None), _row("b", 5, False, 0.2, 0.2)])
    result = join({"paper": paper, "antipodal": base})
    g = result["goals"]
    assert g["all_grasps_points_mean"] is None and not g["all_grasps_met"]   # the batch mean covers b alone: +80
    assert g["top1_points"] == 50.0 and g["top10_points"] == 50.0
    assert "**not measured** here" in compare_markdown(result, figure=None)


def test_compare_reuses_a_stored_baseline_only_when_it_is_what_would_be_rerun(tmp_path, capsys):
    import mujoco
    import pytest

    from opgrasp.batch import batch_settings, summarize_batch
    from opgrasp.errors import OpgraspError
    from opgrasp.experiments.compare import check_baseline, compare_objects
    refs = compare_objects("everyday:hex_bar")
    kw = dict(protocol="table", top=1, sample=0, seed=0, support=True, gripper="plate", validate=None,
              validate_trials=8, validate_max=None, validate_nominal="gate", eval_perturbations=None,
              eval_seed=None, preset="everyday")
    stored = {**summarize_batch([_row("hex_bar", 1, False, 0.0, 0.0)], batch_settings(planner="antipodal", **kw)),
              "machine": {"mujoco": mujoco.__version__}}
    path = tmp_path / "summary.json"
    path.write_text(json.dumps(stored))
    assert check_baseline(path, refs, kw)["objects"][0]["name"] == "hex_bar"
    with pytest.raises(OpgraspError, match="other settings"):
        check_baseline(path, refs, {**kw, "seed": 1})
    with pytest.raises(OpgraspError, match="other objects"):
        check_baseline(path, compare_objects("everyday:remote"), kw)
    path.write_text(json.dumps({**stored, "machine": {"mujoco": "0.0.1"}}))
    with pytest.raises(OpgraspError, match="MuJoCo 0.0.1"):
        check_baseline(path, refs, kw)
    # through the command line: the paper planner runs, the baseline is the stored one
    path.write_text(json.dumps(stored))
    out = tmp_path / "cmp"
    assert main(["compare", "everyday:hex_bar", "-o", str(out), "--top", "1", "--sample", "0", "--no-validate",
                 "--baseline", str(path)]) == 0
    assert json.loads((out / "compare.json").read_text())["objects"][0]["antipodal"]["candidates"] == 1
    assert (out / "paper" / "hex_bar.results.json").exists() and not (out / "antipodal" / "hex_bar.results.json").exists()


def test_compare_runs_both_planners_at_the_given_pads(tmp_path, capsys):
    """The hex bar weighs 0.93 N; at friction 0.6 and 0.6 N per pad two pads bear at most
    2 mu F = 0.72 N, so no grasp of either planner can lift it: the paper planner's hold test offers
    none, and the baseline's best drops. Its grasp files record the pads, so simulating one again
    runs at them."""
    out = tmp_path / "cmp"
    assert main(["compare", "everyday:hex_bar", "-o", str(out), "--top", "1", "--sample", "0", "--validate", "1",
                 "--validate-trials", "2", "--friction", "0.6", "--grip-force", "0.6"]) == 0
    for planner in ("paper", "antipodal"):
        summary = json.loads((out / planner / "summary.json").read_text())
        assert summary["settings"]["grip_force"] == 0.6 and summary["settings"]["friction"] == 0.6
        assert summary["settings"]["physics"]["friction"][0] == 0.6
        row = summary["objects"][0]
        assert not row["top1"], (planner, row)
        files = list((out / planner).rglob("*.grasps.json"))
        assert files or planner == "paper"
        for f in files:
            data = json.loads(f.read_text())
            assert data["gripper"]["max_grip_force"] == 0.6 and data["planner"]["friction"] == 0.6
    base = json.loads((out / "antipodal" / "summary.json").read_text())
    assert base["objects"][0]["candidates"] > 0 and base["settings"]["planner_config"]["friction_coef"] == 0.5
    assert "both planners' trials at pads' friction 0.6 and 0.6 N per pad" in (out / "compare.md").read_text()
    again = tmp_path / "again.results.json"
    assert main(["simulate", str(next((out / "antipodal").rglob("*.grasps.json"))), "--top", "1", "-o", str(again)]) == 0
    assert json.loads(again.read_text())["physics"]["friction"][0] == 0.6
