"""Does MuJoCo's noslip solver remove the study's friction reversals, and what does it cost?
(issue 10; the default stays noslip off.)

The study's recorded trials (experiments/results/study) are re-run, same seeded poses and hand-pose
errors (study.trial_poses), for one grip force and mass at two or more frictions, once as run
(noslip 0, which also checks that this MuJoCo reproduces the recorded outcomes) and once with
`noslip_iterations` N; a reversal is a trial that lifts at one friction and fails (not collision /
unstable) at the next higher one. Every `stride`-th pose of each object keeps the run short.

Run: python -m opgrasp.experiments.noslip DIR [--force 5] [--mass 1] [--frictions 0.6 1.0]
     [--noslip 3] [--stride 1] -o OUT.json
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np

from opgrasp.errors import OpgraspError

SET_APART = ("collision", "unstable")


def run(study_dir: Path, force: float, mass_scale: float, frictions: list, noslip: int, stride: int) -> dict:
    from opgrasp.experiments import reached, study
    from opgrasp.machine import machine_info
    from opgrasp.planner.config import config_from_dict
    from opgrasp.sim.batch import trial_result
    from opgrasp.sim.scene import build_scene
    report = json.loads((study_dir / "study.json").read_text())
    cfg = config_from_dict(study.StudyConfig, report["config"])
    cols = study._read_trials(study_dir / study.TRIALS_FILE)
    names = {f"mu{mu:g}_F{force:g}_m{mass_scale:g}": mu for mu in frictions}
    if any(k not in {r["name"] for r in cfg.regimes()} for k in names):
        raise OpgraspError(f"the study has no regime {sorted(names)}; pick --force, --mass, --frictions from its grid")
    recorded = {(o, p, t, k): res for o, p, t, k, res in zip(cols["object"], cols["pose"], cols["trial"],
                                                             cols["regime"], cols["outcome"]) if k in names}
    objects, _ = study.plan_objects(cfg)
    reached.check_replanned(objects, cols)
    outcome, seconds = {}, {0: 0.0, noslip: 0.0}
    for o in objects:
        poses = study.trial_poses(o, cfg)
        keep = [j for j in range(len(poses)) if (j // cfg.trials_per_pose) % stride == 0]
        for k, mu in names.items():
            base = study._physics({"friction": mu, "grip_force": force, "mass_scale": mass_scale}, o["obj"], o["gripper"])
            for n in (0, noslip):
                scene = build_scene(o["obj"], o["gripper"], dataclasses.replace(base, noslip_iterations=n), cfg.protocol)
                start = time.perf_counter()
                for j in keep:
                    outcome[o["object"], j // cfg.trials_per_pose, j % cfg.trials_per_pose, k, n] = \
                        trial_result(scene, poses[j])["outcome"]
                seconds[n] += time.perf_counter() - start
    trials = sorted({key[:3] for key in outcome})
    regs = list(names)
    result = {"format": "opgrasp.noslip/1", "machine": machine_info(), "study": str(study_dir), "force": force,
              "mass_scale": mass_scale, "frictions": list(frictions), "noslip": noslip, "stride": stride,
              "trials_per_regime": len(trials),
              "seconds_per_trial": {str(n): s / (len(trials) * len(regs)) for n, s in seconds.items()},
              "reproduced": {k: sum(outcome[(*t, k, 0)] == recorded[(*t, k)] for t in trials) for k in regs},
              "success": {str(n): {k: float(np.mean([outcome[(*t, k, n)] == "lifted" for t in trials
                                                     if outcome[(*t, k, n)] not in SET_APART])) for k in regs}
                          for n in (0, noslip)},
              "reversals": {}}
    for lo, hi in zip(regs[:-1], regs[1:]):
        result["reversals"][f"{lo} -> {hi}"] = {str(n): reversals(outcome, trials, lo, hi, n) for n in (0, noslip)}
    return result


def reversals(outcome: dict, trials: list, lower: str, higher: str, noslip: int) -> dict:
    """Of the trials lifted at the `lower` friction's regime, how many fail at the `higher` one
    (set-apart outcomes there not counted); outcome[(object, pose, trial, regime, noslip)]."""
    lifted = [t for t in trials if outcome[(*t, lower, noslip)] == "lifted"]
    lost = [t for t in lifted if outcome[(*t, higher, noslip)] not in ("lifted", *SET_APART)]
    return {"lifted_at_lower": len(lifted), "failed_at_higher": len(lost)}


def render(r: dict) -> list[str]:
    """Markdown lines (numbers only from `r`)."""
    n, regs = str(r["noslip"]), list(r["success"]["0"])
    sec = r["seconds_per_trial"]
    which = "every pose" if r["stride"] == 1 else f"every {r['stride']}th pose"
    L = [f"## Noslip against the friction reversals (experiments/noslip.py, MuJoCo {r['machine'].get('mujoco')})", "",
         f"Grip force {r['force']:g} N, mass x{r['mass_scale']:g}, frictions {', '.join(f'{m:g}' for m in r['frictions'])}; "
         f"{r['trials_per_regime']} trials per regime ({which}), re-run as recorded (noslip 0) and with "
         f"{n} noslip iterations; collisions and diverged trials set apart. The as-run replay reproduces "
         + ", ".join(f"{v} of {r['trials_per_regime']} recorded outcomes ({k})" for k, v in r["reproduced"].items()) + ".", "",
         "| friction step | noslip 0: lifted at lower / of them failed at higher | noslip " + n + ": lifted / failed |",
         "|---|---|---|"]
    for pair, v in r["reversals"].items():
        L.append(f"| {pair} | {v['0']['lifted_at_lower']} / {v['0']['failed_at_higher']} | "
                 f"{v[n]['lifted_at_lower']} / {v[n]['failed_at_higher']} |")
    L += ["", "Success: " + "; ".join(f"{k} {r['success']['0'][k]:.2f} -> {r['success'][n][k]:.2f}" for k in regs) + ".",
          f"Cost: {sec['0'] * 1000:.0f} ms per trial without noslip, {sec[n] * 1000:.0f} ms with {n} iterations "
          f"({sec[n] / sec['0']:.2f}x; one process, {r['machine'].get('cpu')}, a shared machine).", ""]
    return L


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("study_dir", type=Path)
    p.add_argument("--force", type=float, default=5.0)
    p.add_argument("--mass", type=float, default=1.0)
    p.add_argument("--frictions", type=float, nargs="+", default=[0.6, 1.0])
    p.add_argument("--noslip", type=int, default=3)
    p.add_argument("--stride", type=int, default=1)
    p.add_argument("-o", "--output", type=Path, required=True)
    a = p.parse_args(argv)
    r = run(a.study_dir, a.force, a.mass, sorted(a.frictions), a.noslip, max(a.stride, 1))
    a.output.write_text(json.dumps(r, indent=1))      # study.md shows it after `--reanalyse`
    print("\n".join(render(r)))


if __name__ == "__main__":
    main()


def finding(results: list[dict]) -> list[str]:
    """One sentence per noslip iteration count over the study folder's runs (numbers only from them)."""
    out = []
    for iters in sorted({r["noslip"] for r in results}):
        runs = [r for r in results if r["noslip"] == iters]
        tot = {"0": [0, 0], str(iters): [0, 0]}
        for r in runs:
            for v in r["reversals"].values():
                for n, c in v.items():
                    tot[n][0] += c["lifted_at_lower"]
                    tot[n][1] += c["failed_at_higher"]
        on = tot[str(iters)]
        cost = [r["seconds_per_trial"][str(iters)] / r["seconds_per_trial"]["0"] for r in runs]
        names = ", ".join(f"F {r['force']:g} N x{r['mass_scale']:g} mass" for r in runs)
        out.append(f"Noslip ({iters} iterations; {names}; every friction step): of {tot['0'][0]} trials that lift at "
                   f"the lower friction, {tot['0'][1]} fail at the next higher one as run, and with noslip {on[1]} of "
                   f"{on[0]}: noslip {'removes' if on[1] == 0 else 'does not remove'} the reversals, at "
                   f"{min(cost):.2f}-{max(cost):.2f}x the time per trial. The default stays noslip off.")
    return out
