"""Simulation-validated output (sim/validate.py): seeded perturbations, robust success, reordering."""
import json
import math

import numpy as np
import pytest

from opgrasp.errors import OpgraspError
from opgrasp.planner.grasps import GraspSet
from opgrasp.planner.gripper import load_gripper
from opgrasp.planner.objects import object_from_parts
from opgrasp.sim import trial_result
from opgrasp.sim.outcome import OUTCOMES
from opgrasp.sim.rollout import build_rollout_scene
from opgrasp.sim.validate import (ValidationConfig, annotate_grasp_file, draw_perturbations, perturbed_poses,
                                  reorder, validate)

GRIPPER = load_gripper()
FROM_ABOVE = np.array([[1.0, 0, 0], [0, -1, 0], [0, 0, -1]])
# A 6 x 30 x 8 cm bar at 600 kg/m^3 (0.86 kg), grasped across its 6 cm from above. At its centre
# of mass the grasp holds under nearly every perturbation; 5 cm off-centre the weight's torque
# (0.42 N m nominal, x2 under the mass perturbation) exceeds the pads' friction torque
# (2 mu F r = 0.59 N m at mu 1, 0.30 at mu 0.5) once friction drops or the mass grows: it lifts
# unperturbed but fails a large share of the perturbed trials.
BAR = object_from_parts("bar", [{"type": "box", "size": [0.06, 0.30, 0.08], "pos": [0, 0, 0.04]}], density=600.0)


def pose(y):
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = FROM_ABOVE, [0.0, y, 0.055]
    return out


def grasps(ys, scores, areas=None):
    n = len(ys)
    areas = np.full((n, 2), 1e-3) if areas is None else np.repeat(np.asarray(areas, float)[:, None], 2, axis=1)
    return GraspSet(np.array([pose(y) for y in ys]), np.full(n, 0.06), areas, scores, ["plane"] * n, [True] * n)


@pytest.fixture(scope="module")
def bar_validation():
    # the high-score, high-area grasp is the off-centre one
    g = grasps([0.05, 0.0], [0.9, 0.5], areas=[1.25e-3, 0.8e-3])
    return g, validate(g, BAR, GRIPPER, top=2, trials=8, seed=0, reject_below=None)   # ordering alone


def test_perturbation_draws_stay_in_their_ranges_and_have_the_stated_spread():
    cfg = ValidationConfig(trials=4000, seed=3)
    p = draw_perturbations(cfg)
    assert p.friction.min() >= 0.5 and p.friction.max() <= 1.0
    assert p.mass_scale.min() >= 0.5 and p.mass_scale.max() <= 2.0
    assert np.median(p.mass_scale) == pytest.approx(1.0, abs=0.05)          # log-uniform: x0.5 as likely as x2
    assert p.position.std(axis=0) == pytest.approx([0.0025] * 3, rel=0.06)
    assert p.rotation.std(axis=0) == pytest.approx([math.radians(5)] * 3, rel=0.06)
    same = draw_perturbations(cfg)
    assert np.array_equal(p.position, same.position) and np.array_equal(p.mass_scale, same.mass_scale)
    other = draw_perturbations(ValidationConfig(trials=4000, seed=4))
    assert not np.array_equal(p.friction, other.friction)


def test_perturbed_poses_are_rigid_and_move_the_hand_by_the_drawn_error():
    cfg = ValidationConfig(trials=5, seed=1)
    p = draw_perturbations(cfg)
    base = np.array([pose(0.0), pose(0.05)])
    out = perturbed_poses(base, p)
    assert out.shape == (2, 5, 4, 4)
    rot = out[..., :3, :3]
    assert np.allclose(np.einsum("knji,knjl->knil", rot, rot), np.eye(3), atol=1e-12)
    err = np.linalg.inv(base[:, None]) @ out          # the error in the gripper frame
    assert np.allclose(err[..., :3, 3], p.position[None], atol=1e-12)
    angle = np.arccos(np.clip((np.trace(err[..., :3, :3], axis1=-2, axis2=-1) - 1) / 2, -1, 1))
    assert np.allclose(angle, np.linalg.norm(p.rotation, axis=1)[None], atol=1e-9)


def test_validation_reorders_a_high_score_grasp_that_fails_under_perturbation(bar_validation):
    g, v = bar_validation
    scene = build_rollout_scene(BAR, GRIPPER)
    assert trial_result(scene, g.poses[0])["outcome"] == "lifted"   # unperturbed, both lift
    assert trial_result(scene, g.poses[1])["outcome"] == "lifted"
    assert v.robust_success[0] <= 0.625 and v.robust_success[1] >= 0.75, v.outcomes
    assert v.order.tolist() == [1, 0]
    assert reorder(g, v).scores.tolist() == [0.5, 0.9]
    assert np.all((v.robust_success >= 0) & (v.robust_success <= 1))
    assert v.trials.tolist() == [8, 8] and v.outcomes.sum(axis=1).tolist() == [8, 8]
    assert v.outcomes.shape == (2, len(OUTCOMES))
    # with the default reject rule (perturbed trials below 0.57) the slipping grasp leaves the output
    dropped = validate(g, BAR, GRIPPER, top=2, trials=8, seed=0)
    assert dropped.rejected.tolist() == [True, False] and reorder(g, dropped).scores.tolist() == [0.5]


def test_validation_is_deterministic_for_a_seed_and_the_same_on_both_engines(bar_validation):
    g, v = bar_validation
    again = validate(g, BAR, GRIPPER, top=2, trials=8, seed=0, reject_below=None)
    assert np.array_equal(again.outcomes, v.outcomes) and np.array_equal(again.order, v.order)
    step = validate(g, BAR, GRIPPER, top=2, trials=8, seed=0, engine="step")
    assert np.array_equal(step.outcomes, v.outcomes)


def test_ties_in_robust_success_keep_the_score_order_and_only_top_k_are_validated():
    g = grasps([0.0, 0.002, 0.004], [0.9, 0.8, 0.7])
    v = validate(g, BAR, GRIPPER, top=2, trials=2, seed=0, max_candidates=2)
    assert len(v.trials) == 2 and v.order[2] == 2          # the unvalidated third stays last
    if v.robust_success[0] == v.robust_success[1]:
        assert v.order[:2].tolist() == [0, 1]


def test_grasp_file_records_robust_success_trials_and_perturbations(bar_validation):
    g, v = bar_validation
    rows = [{"pose": p.tolist(), "width": 0.06, "contact_area": 1e-3, "score": s} for p, s in zip(g.poses, g.scores)]
    data = annotate_grasp_file({"format": "opgrasp.grasps/1", "grasps": rows}, v)
    assert [r["score"] for r in data["grasps"]] == [0.5, 0.9]
    first = data["grasps"][0]
    assert first["trials"] == 8 and first["robust_success"] == pytest.approx(v.robust_success[1])
    assert first["planned_rank"] == 1 and sum(first["outcomes"].values()) == 8
    rec = json.loads(json.dumps(data["validation"]))      # plain JSON
    assert len(rec["perturbations"]["friction"]) == 8 and rec["config"]["trials"] == 8
    assert rec["config"]["friction_range"] == [0.5, 1.0] and rec["physics"]["friction"][0] == 1.0


@pytest.mark.parametrize("kw", [dict(top=0), dict(trials=0), dict(friction_range=(0.0, 1.0)),
                                dict(mass_scale_range=(2.0, 0.5)), dict(engine="cuda"), dict(threads=0)])
def test_bad_validation_settings_are_one_line_errors(kw):
    with pytest.raises(OpgraspError):
        ValidationConfig(**kw)


def test_plan_validate_writes_robust_success_and_refuses_bad_counts(tmp_path, capsys):
    from opgrasp.cli import main
    out = tmp_path / "box.grasps.json"
    assert main(["plan", "--object", "box", "-o", str(out), "--validate", "2", "--validate-trials", "2",
                 "--validate-max", "2"]) == 0
    data = json.loads(out.read_text())
    validated = [g for g in data["grasps"] if "robust_success" in g]
    assert len(validated) == 2 and all(g["trials"] == 2 and 0 <= g["robust_success"] <= 1 for g in validated)
    assert data["grasps"][:2] == validated                       # validated grasps come first
    assert data["validation"]["config"]["max_candidates"] == 2
    assert all(g["unperturbed_outcome"] in OUTCOMES for g in validated)
    assert data["validation"]["config"]["top"] == 2 and len(data["validation"]["perturbations"]["mass_scale"]) == 2
    bad = tmp_path / "bad.grasps.json"
    with pytest.raises(SystemExit) as exit_:                   # argparse's one-line error, exit 2
        main(["plan", "--object", "box", "-o", str(bad), "--validate", "2", "--validate-trials", "0"])
    assert exit_.value.code == 2
    assert not bad.exists() and "must be an integer >= 1, got 0" in capsys.readouterr().err
