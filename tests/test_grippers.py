"""Gripper assets people own (Franka Hand, Robotiq 2F-85): published numbers, --gripper in the
commands, the Franka lifting end to end, and objects too big for a hand refused."""
import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from opgrasp.cli import main
from opgrasp.errors import OpgraspError
import opgrasp.assets
from opgrasp.planner.gripper import Gripper, gripper_from_dict, gripper_names, load_gripper

ASSETS = Path(opgrasp.assets.__file__).resolve().parent / "grippers"

# Published ranges (see each asset's `why`): datasheets, MuJoCo Menagerie, franka_description.
PUBLISHED = {
    "franka": {"max_opening": (0.08, 0.08), "finger_width": (0.017, 0.017), "finger_length": (0.017, 0.017),
               "max_grip_force": (70.0, 140.0), "pad_centre_z": (0.1029, 0.1034), "palm_mass": (0.7, 0.73)},
    "robotiq-2f85": {"max_opening": (0.085, 0.085), "finger_width": (0.022, 0.022),
                     "finger_length": (0.0375, 0.0375), "max_grip_force": (20.0, 235.0),
                     "palm_mass": (0.777, 0.925)},
}


def test_the_builtin_grippers_are_listed():
    assert {"plate", "franka", "robotiq-2f85"} <= set(gripper_names())


@pytest.mark.parametrize("name", sorted(PUBLISHED))
def test_asset_numbers_are_within_the_published_ranges_and_each_is_cited(name):
    g = load_gripper(name)
    assert g.name == name
    for field, (lo, hi) in PUBLISHED[name].items():
        assert lo - 1e-12 <= getattr(g, field) <= hi + 1e-12, field
    raw = json.loads((ASSETS / f"{name}.json").read_text())
    numbers = [k for k, v in raw.items() if isinstance(v, (int, float))]
    assert set(numbers) <= set(raw["why"])                      # every number has its reason
    for k in numbers:
        assert any(src in raw["why"][k] for src in ("Menagerie", "datasheet", "manual", "franka_description",
                                                     " = ")), k   # a source, or the sum it comes from
    # the pad fits the hand: its centre sits in front of the palm, as the asset's sum says
    assert g.pad_area == pytest.approx(g.finger_width * g.finger_length)


def test_franka_palm_sits_at_the_published_finger_base():
    g = load_gripper("franka")
    # pad centre - half pad - clearance = finger base (0.0584 m); palm back face = hand base (0)
    assert g.pad_centre_z - g.finger_length / 2 - g.palm_clearance == pytest.approx(0.0584, abs=1e-9)
    assert g.pad_centre_z - g.finger_length / 2 - g.palm_clearance - g.palm_depth == pytest.approx(0.0, abs=1e-9)


def test_optional_pad_centre_round_trips_and_is_absent_for_the_plate():
    franka = load_gripper("franka")
    assert gripper_from_dict(json.loads(json.dumps(franka.to_dict()))) == franka
    assert "pad_centre_z" not in load_gripper("plate").to_dict()
    with pytest.raises(OpgraspError, match="pad_centre_z must be > 0"):
        Gripper(pad_centre_z=-0.1)


def test_unknown_gripper_names_the_known_ones_and_a_json_path_works(tmp_path):
    with pytest.raises(OpgraspError, match=r"'franka-hand' not found; use one of .*'franka'.*'robotiq-2f85'"):
        load_gripper("franka-hand")
    custom = {**load_gripper("franka").to_dict(), "name": "wide-franka", "max_opening": 0.12}
    (tmp_path / "wide.json").write_text(json.dumps(custom))
    assert load_gripper(str(tmp_path / "wide.json")).max_opening == 0.12


def test_run_with_the_franka_lifts_the_cylinder_end_to_end(tmp_path, capsys):
    out = tmp_path / "cyl.grasps.json"
    assert main(["run", "--object", "cylinder", "--gripper", "franka", "--top", "3", "-o", str(out)]) == 0
    assert "gripper franka (opening 80 mm)" in capsys.readouterr().out
    grasps = json.loads(out.read_text())
    assert grasps["gripper"]["name"] == "franka" and grasps["gripper"]["pad_centre_z"] == 0.1034
    assert max(g["width"] for g in grasps["grasps"]) <= 0.08          # every width fits the 80 mm hand
    results = json.loads((tmp_path / "cyl.results.json").read_text())
    assert results["physics"]["grip_force"] == 70.0                   # the Franka's force, not the plate's 20 N
    assert [t["outcome"] for t in results["trials"]] == ["lifted"] * 3


def test_the_box_does_not_fit_the_franka_but_fits_the_robotiq(tmp_path, capsys):
    # the box's narrowest side is 80 mm: the Franka's whole opening, leaving no room to close onto it
    assert main(["run", "--object", "box", "--gripper", "franka", "-o", str(tmp_path / "f.grasps.json")]) == 2
    assert "no grasp candidate" in capsys.readouterr().err
    assert not (tmp_path / "f.grasps.json").exists()
    assert main(["plan", "--object", "box", "--gripper", "robotiq-2f85", "-o", str(tmp_path / "r.grasps.json")]) == 0
    widths = [g["width"] for g in json.loads((tmp_path / "r.grasps.json").read_text())["grasps"]]
    assert widths and max(widths) <= 0.085


def test_an_object_wider_than_the_robotiq_is_too_big_for_the_hand(tmp_path, capsys):
    cube = trimesh.creation.box([0.09, 0.09, 0.09])           # 90 mm every way: > 85 mm, < the plate's 100 mm
    cube.apply_translation([0, 0, 0.045])
    cube.export(tmp_path / "cube.stl")
    # noise-free and with the paper's noise (with 5 mm noise some voxel pairs pass pruning and the
    # search finds nothing: the fit is then judged on the true mesh, not the noisy cloud)
    for noise in (["--position-noise-mm", "0", "--normal-noise-deg", "0"], []):
        args = ["plan", "--mesh", str(tmp_path / "cube.stl"), "--points-count", "3000", *noise]
        assert main(args + ["--gripper", "robotiq-2f85", "-o", str(tmp_path / "r.grasps.json")]) == 2
        err = capsys.readouterr().err
        assert "more than the hand's 85 mm opening" in err and len(err.strip().splitlines()) == 1
        assert not (tmp_path / "r.grasps.json").exists()
        assert main(args + ["--gripper", "plate", "-o", str(tmp_path / "p.grasps.json")]) == 0


def test_batch_plans_and_simulates_with_the_gripper_given(tmp_path, capsys):
    assert main(["batch", "everyday:soda_can", "--gripper", "franka", "--top", "2", "-o", str(tmp_path / "b")]) == 0
    summary = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert summary["settings"]["gripper"] == "franka"
    grasps = json.loads((tmp_path / "b" / "soda_can.grasps.json").read_text())
    assert grasps["gripper"]["name"] == "franka"
    assert np.all(np.array([g["width"] for g in grasps["grasps"]]) <= 0.08)
    assert main(["batch", "everyday:soda_can", "--gripper", "nope", "-o", str(tmp_path / "c")]) == 2
    assert "'nope' not found" in capsys.readouterr().err


def test_a_gripper_in_millimetres_or_a_stray_json_is_refused(tmp_path):
    with pytest.raises(OpgraspError, match=r"max_opening = 100 m is above the plausible 0.5 m; give SI units"):
        Gripper(max_opening=100.0)
    with pytest.raises(OpgraspError, match=r"max_grip_force = 20000 N is above"):
        Gripper(max_grip_force=20000.0)
    with pytest.raises(OpgraspError, match=r"palm_mass = 300 kg is above"):
        Gripper(palm_mass=300.0)
    (tmp_path / "objects.json").write_text(json.dumps({"mug": {"mass": 0.35}}))
    with pytest.raises(OpgraspError, match=r"lacks max_opening, finger_width, finger_length, finger_thickness"):
        load_gripper(str(tmp_path / "objects.json"))
    # a file without a name is named after itself, not silently "plate"
    (tmp_path / "mine.json").write_text(json.dumps({k: v for k, v in Gripper().to_dict().items() if k != "name"}))
    assert load_gripper(str(tmp_path / "mine.json")).name == "mine"
