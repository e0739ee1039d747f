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
