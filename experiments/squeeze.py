"""The contact MuJoCo makes, per trial, at the end of the squeeze (issue 10, exploratory): the
recorded study trials of the band regimes re-run as recorded (same seeded poses and errors; the
re-run outcome is kept beside the recorded one, which the analysis uses), keeping per trial the fewer pad-object contact points of
the two pads after the squeeze and the angle the object turned while the pads closed and squeezed.
Both are known before the lift, so they are a contact criterion's inputs, but only a simulation
(or a sensor) can give them; the report says so.

Run: python -m opgrasp.experiments.squeeze DIR [--stride 1]   (writes DIR/study_squeeze.json.gz)
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

SQUEEZE_FILE = "study_squeeze.json.gz"
KEYS = ("object", "pose", "trial", "regime")


def squeeze_state(scene, pose) -> tuple[str, int, float]:
    """(outcome, fewer contact points of the two pads after the squeeze, rad turned while closing)."""
    from opgrasp.experiments.study import _angle_between
    from opgrasp.sim.outcome import classify
    from opgrasp.sim.trial import CLOSE, SQUEEZE, run_trial
    rec = run_trial(scene, pose)
    closing = np.flatnonzero(np.isin(rec.phase, (CLOSE, SQUEEZE)))
    outcome = classify(rec, scene.physics)["outcome"]
    if len(closing) < 2:
        return outcome, 0, 0.0
    a, b = closing[0], closing[-1]
    return outcome, int(rec.pad_contacts[b].min()), _angle_between(rec.object_quat[a], rec.object_quat[b])


def run(study_dir: Path, stride: int = 1) -> dict:
    from opgrasp.experiments import reached, study
    from opgrasp.planner.config import config_from_dict
    from opgrasp.sim.scene import build_scene
    report = json.loads((study_dir / "study.json").read_text())
    cfg = config_from_dict(study.StudyConfig, report["config"])
    cols = study._read_trials(study_dir / study.TRIALS_FILE)
    band = set(report["heldout"]["band"])
    regimes = [r for r in cfg.regimes() if r["name"] in band]
    recorded = {(o, p, t, g): res for o, p, t, g, res in zip(*(cols[c] for c in KEYS), cols["outcome"])}
    objects, _ = study.plan_objects(cfg)
    reached.check_replanned(objects, cols)
    rows = {k: [] for k in (*KEYS, "outcome", "contacts", "turn")}
    for o in objects:
        poses = study.trial_poses(o, cfg)
        for r in regimes:
            scene = build_scene(o["obj"], o["gripper"], study._physics(r, o["obj"], o["gripper"]), cfg.protocol)
            for j, pose in enumerate(poses):
                p, t = j // cfg.trials_per_pose, j % cfg.trials_per_pose
                if p % stride:
                    continue
                outcome, contacts, turn = squeeze_state(scene, pose)
                for k, v in zip(rows, (o["object"], p, t, r["name"], outcome, contacts, turn)):
                    rows[k].append(v)
    rows["recorded"] = [recorded[k] for k in zip(*(rows[c] for c in KEYS))]   # the analysis uses these outcomes
    return rows


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("study_dir", type=Path)
    p.add_argument("--stride", type=int, default=1)
    a = p.parse_args(argv)
    from opgrasp.experiments import reached
    rows = run(a.study_dir, max(a.stride, 1))
    reached.write(a.study_dir / SQUEEZE_FILE, rows)
    same = sum(a == b for a, b in zip(rows["outcome"], rows["recorded"]))
    print(f"{len(rows['object'])} trials re-run, {same} with the recorded outcome")


if __name__ == "__main__":
    main()
