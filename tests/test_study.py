"""The criterion study's predictors on known geometry, its statistics, and its quick run end to end."""
import json

import numpy as np
import pytest
import trimesh

from opgrasp.experiments import criterion as crit
from opgrasp.experiments.study import (TRIALS_FILE, StudyConfig, _read_trials, closed_patches, ferrari_canny,
                                       gravity_lever, patch_radius, run_study, split_objects, torque_margin)
from opgrasp.planner.cloud import sample_cloud
from opgrasp.planner.config import SamplingConfig
from opgrasp.planner.gripper import load_gripper

GRIPPER = load_gripper("plate")


@pytest.fixture(scope="module")
def slab():
    """A 6 cm thick slab with 20 x 20 cm faces, noise-free points at 40 per cm^2."""
    mesh = trimesh.creation.box(extents=(0.06, 0.2, 0.2))
    return sample_cloud(mesh, SamplingConfig(points_count=int(mesh.area * 4e5), normal_noise_sigma=0.0,
                                             position_noise_sigma=0.0), seed=0)


def test_pads_closed_on_a_face_cover_the_whole_pad(slab):
    patches, areas = closed_patches(np.eye(4), slab.points, slab.normals, GRIPPER, 0.0025, 0.005)
    assert np.allclose(areas, GRIPPER.pad_area)                     # 5 x 10 cells of 5 mm, all touched
    assert np.allclose([p[:, 0].mean() for p in patches], [-0.03, 0.03])   # each pad stopped on its face
    # mean distance of the 50 cell centres from their centroid, by hand
    y, z = np.meshgrid(np.arange(5) * 0.005 - 0.01, np.arange(10) * 0.005 - 0.0225)
    assert patch_radius(patches[0]) == pytest.approx(np.hypot(y, z).mean(), rel=1e-9)


def test_a_pad_over_the_edge_covers_half(slab):
    pose = np.eye(4)
    pose[2, 3] = 0.1            # the approach axis z: the pad's centre on the slab's edge at z = 0.1
    _, areas = closed_patches(pose, slab.points, slab.normals, GRIPPER, 0.0025, 0.005)
    assert np.allclose(areas / GRIPPER.pad_area, 0.5)


def test_ferrari_canny_grows_with_friction_and_needs_a_patch(slab):
    patches, _ = closed_patches(np.eye(4), slab.points, slab.normals, GRIPPER, 0.0025, 0.005)
    com = np.zeros(3)
    eps = [ferrari_canny(patches, (1.0, 0.0, 0.0), mu, com, 0.1) for mu in (0.3, 0.6, 1.0)]
    assert 0 < eps[0] < eps[1] < eps[2]
    points = [p[:1] for p in patches]                                 # one point per pad: no torque about x
    assert ferrari_canny(points, (1.0, 0.0, 0.0), 1.0, com, 0.1) == 0.0
    assert ferrari_canny([patches[0], np.zeros((0, 3))], (1.0, 0.0, 0.0), 1.0, com, 0.1) == 0.0


def test_gravity_lever_and_torque_margin():
    pose = np.eye(4)                                     # closing axis along world x through the origin
    assert gravity_lever(pose, np.array([0.0, 0.05, 0.0])) == pytest.approx(0.05)
    assert gravity_lever(pose, np.array([0.3, 0.0, 0.05])) == pytest.approx(0.0)   # straight below: no torque
    # mu F (r0 + r1) - m g d = 0.5 * 10 * 0.02 - 0.2 * 9.81 * 0.05
    assert torque_margin(0.5, 10.0, (0.01, 0.01), 0.2, 0.05) == pytest.approx(0.1 - 0.0981)


def test_object_bootstrap_interval_and_folds():
    rng = np.random.default_rng(0)
    groups = np.repeat(list("abcdef"), 10)
    score = np.arange(60.0)
    ok = score >= 30
    assert crit.bootstrap_auc(score, ok, groups, 200, rng) == (1.0, 1.0)
    noisy = ok ^ (rng.random(60) < 0.2)
    lo, hi = crit.bootstrap_auc(score, noisy, groups, 200, rng)
    auc = crit.roc_auc(score, noisy)
    assert lo <= auc <= hi and hi - lo > 0.01
    names = ["box", "cylinder", "box-quadric", "soda_can", "jar", "tea_box", "mug"]
    a, b = split_objects(names, 0)
    assert sorted(a + b) == sorted(names) and not set(a) & set(b)
    assert all(set(f) & {"box", "cylinder", "box-quadric"} and set(f) - {"box", "cylinder", "box-quadric"} for f in (a, b))
    assert split_objects(names, 0) == (a, b)


def test_quick_study_writes_its_report(tmp_path):
    cfg = StudyConfig.quick()
    report = run_study(tmp_path, quick=True, workers=1)
    n_poses = sum(o["poses"] for o in report["objects"].values())
    assert report["trials"] == n_poses * cfg.trials_per_pose * len(cfg.regimes())
    cols = _read_trials(tmp_path / TRIALS_FILE)
    assert len(cols["outcome"]) == report["trials"]
    assert all(0 <= v <= 1 for v in cols["area_mesh"] + cols["area_cloud"])
    for name in report["figures"].values():
        assert (tmp_path / name).stat().st_size > 1000
    text = (tmp_path / "study.md").read_text()
    assert "Held out" in text and "mu0.3_F5_m1" in text
    # the reached-pose rows: one per trial; --reanalyse re-plans and rewrites them byte for byte
    from opgrasp.experiments import reached
    from opgrasp.experiments.study import reanalyse
    path = tmp_path / reached.REACHED_FILE
    rows, data = reached.read(path), path.read_bytes()
    assert len(rows["object"]) == report["trials"] // len(cfg.regimes())
    path.unlink()
    (tmp_path / "noslip_F5_m1.json").write_text(json.dumps(NOSLIP))
    again = reanalyse(tmp_path)
    assert path.read_bytes() == data and again["reached"]["band"] == report["reached"]["band"]
    assert "Noslip against the friction reversals" in (tmp_path / "study.md").read_text()
    assert any(x.startswith("Noslip (3 iterations") for x in again["findings"])
    # the simulator as the criterion: fresh scoring trials of every pose, folded into the report
    from opgrasp.experiments import simulated
    simulated.run(tmp_path, "all", trials=2, workers=1)
    third = reanalyse(tmp_path)
    sim = third["simulated"]
    assert sim["regimes"] and set(sim["regimes"]) <= {r["name"] for r in cfg.regimes()} and sim["trials"] == 2
    assert all(set(e["auc"]) == set(simulated.SCORES) for e in sim["regimes"].values())
    assert all(0 <= e["auc"]["sim_regime"]["auc"] <= 1 for e in sim["regimes"].values())
    assert "The simulator as the criterion" in (tmp_path / "study.md").read_text()


NOSLIP = {"machine": {"mujoco": "4.1.0", "cpu": "x"}, "force": 5.0, "mass_scale": 1.0, "frictions": [0.3, 1.0],
          "noslip": 3, "stride": 1, "trials_per_regime": 5, "seconds_per_trial": {"0": 0.05, "3": 0.06},
          "reproduced": {"mu0.3_F5_m1": 5, "mu1_F5_m1": 5},
          "success": {"0": {"mu0.3_F5_m1": 0.4, "mu1_F5_m1": 0.2}, "3": {"mu0.3_F5_m1": 0.4, "mu1_F5_m1": 0.4}},
          "reversals": {"mu0.3_F5_m1 -> mu1_F5_m1": {"0": {"lifted_at_lower": 2, "failed_at_higher": 1},
                                                     "3": {"lifted_at_lower": 2, "failed_at_higher": 0}}}}


def test_logistic_fit_weights_the_informative_column():
    from opgrasp.experiments.study import fit_logistic
    rng = np.random.default_rng(1)
    x = rng.normal(size=(400, 2))
    y = x[:, 0] + 0.3 * rng.normal(size=400) > 0          # column 0 decides, column 1 is noise
    _, _, w = fit_logistic(x, y)
    assert w[1] > 1.0 and abs(w[2]) < 0.3 * w[1]


def test_regime_physics_carries_the_regime_and_the_studys_noslip():
    from opgrasp.experiments.study import _physics
    from opgrasp.planner.objects import load_builtin
    obj = load_builtin("box")
    regime = {"friction": 0.3, "grip_force": 5.0, "mass_scale": 3.0}
    p = _physics(regime, obj, GRIPPER)
    assert p.friction[0] == 0.3 and p.grip_force == 5.0 and p.noslip_iterations == 0
    assert p.density == pytest.approx(3.0 * obj.density)
    assert _physics(regime, obj, GRIPPER, noslip=3).noslip_iterations == 3
