"""sim/validate.py's adaptive rule and ordering: further chunks only while too few grasps pass,
the unperturbed-trial gate (known geometry and known counts)."""
import numpy as np
import pytest

from opgrasp.planner.grasps import GraspSet
from opgrasp.planner.gripper import load_gripper
from opgrasp.planner.objects import object_from_parts
from opgrasp.sim import trial_result
from opgrasp.sim.rollout import build_rollout_scene
from opgrasp.sim.validate import ValidationConfig, chunk_ends, draw_perturbations, validate, validated_order

GRIPPER = load_gripper()
FROM_ABOVE = np.array([[1.0, 0, 0], [0, -1, 0], [0, 0, -1]])
# 6 x 30 x 8 cm bar, 0.86 kg (as tests/test_validate.py): grasped across its 6 cm from above, at
# its centre it holds; 13 cm off-centre the weight's torque (1.1 N m, x2 under the mass draw) is
# far above the pads' friction torque (2 mu F r <= 0.59 N m), so it slips whatever the draw.
BAR = object_from_parts("bar", [{"type": "box", "size": [0.06, 0.30, 0.08], "pos": [0, 0, 0.04]}], density=600.0)


def grasps(ys):
    poses = []
    for y in ys:
        p = np.eye(4)
        p[:3, :3], p[:3, 3] = FROM_ABOVE, [0.0, y, 0.055]
        poses.append(p)
    n = len(ys)
    return GraspSet(np.array(poses), np.full(n, 0.06), np.full((n, 2), 1e-3), np.linspace(0.9, 0.5, n),
                    ["plane"] * n, [True] * n)


def test_order_gate_puts_failed_unperturbed_trials_last_and_ties_keep_the_score_order():
    gate = ValidationConfig(nominal="gate")
    lifted, scores = np.array([8, 8, 6, 8]), np.array([0.9, 0.8, 0.7, 0.6])
    nominal = np.array([False, True, True, True])
    assert validated_order(lifted, scores, 6, gate, nominal).tolist() == [1, 3, 2, 0, 4, 5]
    count = ValidationConfig(nominal="count")
    assert validated_order(lifted, scores, 4, count, nominal).tolist() == [0, 1, 3, 2]
    assert validated_order(np.array([5, 7, 7]), np.array([0.1, 0.5, 0.9]), 3, count).tolist() == [2, 1, 0]


def test_chunk_ends_cover_k_then_chunks_of_k_up_to_the_cap():
    assert chunk_ends(50, ValidationConfig(top=20, max_candidates=60)) == [20, 40, 50]
    assert chunk_ends(100, ValidationConfig(top=20, max_candidates=60)) == [20, 40, 60]
    assert chunk_ends(100, ValidationConfig(top=20, max_candidates=20)) == [20]
    assert chunk_ends(100, ValidationConfig(top=30, max_candidates=10)) == [30]     # never below K
    assert chunk_ends(5, ValidationConfig(top=20)) == [5] and chunk_ends(0, ValidationConfig()) == []


def test_first_perturbation_is_the_unperturbed_trial_unless_off():
    on = draw_perturbations(ValidationConfig(trials=4, seed=2), nominal_friction=0.9)
    off = draw_perturbations(ValidationConfig(trials=4, seed=2, nominal="off"))
    assert np.all(on.position[0] == 0) and np.all(on.rotation[0] == 0)
    assert on.friction[0] == 0.9 and on.mass_scale[0] == 1.0
    assert np.array_equal(on.position[1:], off.position[1:]) and np.array_equal(on.friction[1:], off.friction[1:])
    assert np.all(off.position[0] != 0)


@pytest.fixture(scope="module")
def scene():
    return build_rollout_scene(BAR, GRIPPER)


def test_adaptive_validation_goes_down_the_list_until_enough_grasps_pass(scene):
    # the two best-scored grasps are far off-centre and slip; the next chunk holds at the centre
    g = grasps([0.13, -0.13, 0.0, 0.004, 0.008, 0.012])
    assert trial_result(scene, g.poses[0])["outcome"] != "lifted"
    v = validate(g, BAR, GRIPPER, top=2, trials=4, target=2, success_bar=0.75, max_candidates=6, seed=0)
    assert len(v.trials) == 4                     # chunk 1 failed, chunk 2 gave the 2 wanted, no chunk 3
    assert v.robust_success[:2].max() <= 0.25 and v.robust_success[2:4].min() >= 0.75, v.outcomes
    assert set(v.order[:2].tolist()) == {2, 3} and v.order[4:].tolist() == [4, 5]
    # enough passing in the first chunk: nothing further runs
    early = validate(grasps([0.0, 0.004, 0.13, -0.13]), BAR, GRIPPER, top=2, trials=4, target=2,
                     max_candidates=4, seed=0)
    assert len(early.trials) == 2 and early.order.tolist() == [0, 1, 2, 3]
    # the cap bounds the search even when too few pass
    capped = validate(grasps([0.13, -0.13, 0.125, -0.125, 0.0]), BAR, GRIPPER, top=2, trials=4, target=2,
                      max_candidates=4, seed=0)
    assert len(capped.trials) == 4 and capped.order[4] == 4


def test_gate_trial_is_the_evaluation_trial(scene):
    g = grasps([0.0, 0.13])
    v = validate(g, BAR, GRIPPER, top=2, trials=3, seed=0, nominal="gate")
    nominal = [trial_result(scene, p)["outcome"] for p in g.poses]
    assert nominal[0] == "lifted" and nominal[1] != "lifted"
    assert list(v.unperturbed) == nominal and v.order.tolist() == [0, 1]
    assert validate(g, BAR, GRIPPER, top=2, trials=3, seed=0, nominal="off").unperturbed is None


def test_reject_rule_reads_only_the_perturbed_trials_and_keeps_an_objects_last_grasp():
    from opgrasp.sim.validate import LIFTED, perturbed_success, rejected_mask
    up, down = LIFTED, LIFTED + 1
    # trial 0 is the unperturbed one: grasp 0 lifts it but no perturbed trial, grasp 1 the reverse
    codes = np.array([[up, down, down, down], [down, up, up, up], [up, up, down, down]])
    gate = ValidationConfig(nominal="gate", reject_below=0.5)
    assert perturbed_success(codes, gate).tolist() == pytest.approx([0.0, 1.0, 1 / 3])
    assert perturbed_success(codes, ValidationConfig(nominal="off")).tolist() == pytest.approx([0.25, 0.75, 0.5])
    assert rejected_mask(codes, 4, gate).tolist() == [True, False, True]
    assert rejected_mask(codes, 4, ValidationConfig(reject_below=None)) is None
    # every grasp of the object rejected: the highest perturbed success stays (the best planned of
    # those tied), whatever trial 0 did
    few = np.array([[up, down, down, down], [down, up, down, down], [up, down, down, down]])
    assert rejected_mask(few, 3, gate).tolist() == [True, False, True]
    none_lift = np.full((2, 4), down)
    assert rejected_mask(none_lift, 2, gate).tolist() == [False, True]
    # ... but nothing stays when unvalidated grasps remain
    assert rejected_mask(none_lift, 3, gate).tolist() == [True, True]
    with pytest.raises(Exception, match="reject_below"):
        ValidationConfig(reject_below=1.5)


def test_rejected_grasps_leave_the_grasp_list_and_are_recorded():
    from opgrasp.sim import validate as vmod
    g = grasps([0.0, 0.13, 0.002, 0.004])
    # the 13 cm off-centre grasp slips whatever the draw (see BAR); the others hold
    v = validate(g, BAR, GRIPPER, top=4, trials=4, seed=0, max_candidates=4, reject_below=0.5)
    assert v.rejected.tolist() == [False, True, False, False], v.outcomes
    kept = vmod.reorder(g, v)
    assert len(kept) == 3 and not np.any(np.isclose(kept.poses[:, 1, 3], 0.13))
    rows = [{"pose": p.tolist(), "score": float(s)} for p, s in zip(g.poses, g.scores)]
    data = vmod.annotate_grasp_file({"format": "opgrasp.grasps/1", "grasps": rows}, v)
    assert len(data["grasps"]) == 3 and data["validation"]["candidates_rejected"] == 1
    assert [r["planned_rank"] for r in data["validation"]["rejected"]] == [1]
    off = validate(g, BAR, GRIPPER, top=4, trials=4, seed=0, max_candidates=4, reject_below=0.0)
    assert not off.rejected.any() and len(vmod.reorder(g, off)) == 4
