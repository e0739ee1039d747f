"""Out-of-sample evaluation of validated grasps (experiments/heldout_eval.py)."""
import json

import numpy as np
import pytest

from opgrasp.batch import run_batch
from opgrasp.errors import OpgraspError
from opgrasp.experiments.heldout_eval import heldout_config, order_scores, run
from opgrasp.sim.batch import heldout_lifted
from opgrasp.planner.gripper import load_gripper
from opgrasp.sim import resolve
from opgrasp.sim.rollout import build_rollout_scene
from opgrasp.sim.validate import ValidationConfig, draw_perturbations, validate

from test_validate import BAR, grasps

GRIPPER = load_gripper()
VALIDATION = {"top": 2, "trials": 8, "seed": 0, "nominal": "gate"}


def test_heldout_draws_differ_from_the_validation_and_its_seed_is_refused():
    cfg = heldout_config(VALIDATION, 8, None)
    assert (cfg.seed, cfg.trials, cfg.nominal) == (1, 8, "off")
    held, val = draw_perturbations(cfg), draw_perturbations(ValidationConfig(**VALIDATION))
    assert not (held.friction[:, None] == val.friction[None]).any()           # no draw repeated
    assert np.abs(held.position[0]).max() > 0                                      # trial 0 perturbed too
    with pytest.raises(OpgraspError, match="validation's seed"):
        heldout_config(VALIDATION, 8, 0)
    with pytest.raises(OpgraspError, match="eval-perturbations must be"):
        heldout_config(VALIDATION, 0, 5)


def test_heldout_rate_equals_validate_on_the_same_draws():
    # the bar's off-centre grasp (y = 5 cm) fails part of its perturbed trials, the centred one few
    g = grasps([0.05, 0.0], [0.9, 0.5])
    cfg = heldout_config(VALIDATION, 8, 7)
    scene = build_rollout_scene(BAR, GRIPPER, resolve(None, GRIPPER), "table")
    lifted = heldout_lifted(scene, g, cfg)
    v = validate(g, BAR, GRIPPER, ValidationConfig(top=2, trials=8, seed=7, nominal="off", max_candidates=2))
    assert lifted.shape == (2, 8)
    assert np.allclose(lifted.mean(axis=1), v.robust_success)
    assert lifted[0].mean() < 1.0 and lifted[1].mean() > lifted[0].mean()


def test_order_scores_read_top1_and_top10_from_the_order():
    lifted = np.array([[1, 1, 0, 0], [1, 1, 1, 1], [0, 0, 0, 0]], bool)
    assert order_scores(lifted, [1, 0, 2]) == {"top1": 1.0, "top10": pytest.approx(6 / 12)}
    assert order_scores(lifted, [2, 1], top=1) == {"top1": 0.0, "top10": 0.0}
    assert order_scores(lifted, []) == {"top1": None, "top10": None}


def test_results_file_records_m_seed_and_the_three_orders(tmp_path):
    run_batch(["builtin:box"], tmp_path, top=2, seed=0, validate=2, validate_max=2)
    res = run(tmp_path, tmp_path / "heldout.json", 3, 11)
    saved = json.loads((tmp_path / "heldout.json").read_text())
    assert saved["m"] == 3 and saved["eval_seed"] == 11 and saved["validation_seed"] == 0
    assert saved["heldout_config"]["trials"] == 3 and saved["heldout_config"]["nominal"] == "off"
    box = saved["objects"][0]
    grasp_file = json.loads((tmp_path / "box.grasps.json").read_text())["grasps"]
    assert box["gate"]["planned_ranks"] == [g["planned_rank"] for g in grasp_file[:2]]
    assert box["planner"]["planned_ranks"] == [0, 1]
    assert box["heldout_trials"] == box["evaluated"] * 3
    for label in ("planner", "gate", "off"):
        assert 0 <= box[label]["top1"] <= 1 and box[label]["top1"] * 3 == pytest.approx(round(box[label]["top1"] * 3))
    assert res["pooled"]["covered"] == 1


def test_batch_eval_perturbations_records_m_seed_and_matches_the_experiment(tmp_path):
    from opgrasp.cli import main
    out = tmp_path / "b"
    assert main(["batch", "builtin:box", "-o", str(out), "--top", "2", "--validate", "2", "--validate-max", "2",
                 "--eval-perturbations", "3", "--eval-seed", "11"]) == 0
    res = json.loads((out / "box.results.json").read_text())
    assert res["batch"]["settings"]["heldout"]["trials"] == 3 and res["heldout"]["config"]["seed"] == 11
    row = res["batch"]["row"]
    assert row["heldout_trials"] == 6 and res["heldout"]["index"] == [0, 1]
    assert row["heldout_top1"] == pytest.approx(res["heldout"]["lifted"][0] / 3)
    assert row["heldout_top10"] == pytest.approx(sum(res["heldout"]["lifted"]) / 6)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["overall"]["heldout_top10"] == pytest.approx(row["heldout_top10"])
    exp = run(out, tmp_path / "h.json", 3, 11)["objects"][0]["gate"]          # same grasps, same draws
    assert (exp["top1"], exp["top10"]) == pytest.approx((row["heldout_top1"], row["heldout_top10"]))
    assert main(["batch", "builtin:box", "-o", str(tmp_path / "c"), "--eval-perturbations", "3",
                 "--eval-seed", "0"]) == 2                                   # the validation's seed
    assert not (tmp_path / "c" / "summary.json").exists()


def test_pose_noise_keeps_the_hand_pose_draws_at_the_objects_own_mass_and_friction():
    full, pose = heldout_config(VALIDATION, 8, 3), heldout_config(VALIDATION, 8, 3, noise="pose")
    a, b = draw_perturbations(full), draw_perturbations(pose)
    assert np.array_equal(a.position, b.position) and np.array_equal(a.rotation, b.rotation)   # paired
    assert np.all(b.friction == resolve(None, GRIPPER).friction[0]) and np.all(b.mass_scale == 1.0)
    assert a.friction.min() < 0.9 and not np.allclose(a.mass_scale, 1.0)                     # full varies them
    with pytest.raises(OpgraspError, match="eval-noise 'mass' unknown"):
        heldout_config(VALIDATION, 8, 3, noise="mass")


def test_batch_eval_noise_pose_is_recorded_and_named_in_the_summary(tmp_path):
    from opgrasp.cli import main
    out = tmp_path / "b"
    assert main(["batch", "builtin:box", "-o", str(out), "--top", "2", "--validate", "2", "--validate-max", "2",
                 "--eval-perturbations", "2", "--eval-noise", "pose"]) == 0
    held = json.loads((out / "box.results.json").read_text())["batch"]["settings"]["heldout"]
    assert held["noise"] == "pose" and held["mass_scale_range"] == [1.0, 1.0]
    assert held["friction_range"][0] == held["friction_range"][1] == resolve(None, GRIPPER).friction[0]
    assert "hand-pose error only" in (out / "summary.md").read_text()


def test_oracle_order_bounds_the_validated_order(tmp_path):
    from opgrasp.experiments.heldout_oracle import run as oracle
    run_batch(["builtin:box", "builtin:cylinder"], tmp_path, top=2, seed=0, validate=3, validate_max=3)
    res = oracle(tmp_path, tmp_path / "o.json", 2, 5, "pose")
    assert [r["validated"] for r in res["objects"]] == [3, 3]
    for r in res["objects"]:
        rates = np.array(r["heldout"])
        assert r["validated_order"]["top1"] == rates[0] and r["oracle"]["top1"] == rates.max()
        assert r["oracle"]["top10"] >= r["validated_order"]["top10"]
    assert json.loads((tmp_path / "o.json").read_text())["noise"] == "pose"
