"""The simulator itself as a criterion (issue 10): does checking a pose in physics before it is
executed predict the study's held-out trials better than any geometric criterion?

The study's geometric predictors read the planned pose alone. opgrasp's own answer to "will this
grasp hold" is to simulate it first (sim/validate.py), so this module scores every study pose by
simulated trials that are *not* the study's: fresh seeded hand-pose errors, drawn from a stream
of their own, so no scoring trial repeats a scored one. Two scores per pose:
- `sim_regime`: the share of `trials` perturbed trials that lift at the regime's own friction,
  grip force and mass (a validator told the physics): the study's hand-pose error (sigma 2.5 mm,
  5 deg per axis), nothing else perturbed. Its first m trials give the score at m = 1, 2, 4, ...;
- `sim_shipped`: the validator as shipped, whatever the regime: `ValidationConfig()`'s N trials
  (the first unperturbed, the others with pose error, friction U[0.5, 1] and mass x[0.5, 2]) at
  the default physics (friction 1.0, the gripper's 20 N, the object's own mass), scored as the
  validator orders grasps: unperturbed lift first, then the share that lift;
- `sim_told`: the same validator told the regime's physics as a user tells it (`--friction MU
  --grip-force N --mass KG`): friction MU with perturbed friction in [MU/2, MU], the regime's
  grip force, the regime's mass (still perturbed x[0.5, 2]).
`sim_regime` shares the study's own physics and error model, so it is the best a criterion that
knows the physics can do (a sharper pose ceiling); `sim_told` is what opgrasp gives a user.
Neither is fitted, so every AUC is a held-out AUC; it is reported on each of the study's two
object folds (the goal's "held out by object") with an object-level bootstrap interval, beside
the pose ceiling (a trial scored by its pose's other study trials) and the best geometric
criterion. Trials that collide or diverge are set apart as everywhere in the study.

Run (after `opgrasp study -o DIR`; re-plans the study's poses, seeded, then simulates):
    python -m opgrasp.experiments.simulated DIR [--regimes band|all] [--trials 8] [--workers 2]
writes DIR/study_simulated.json.gz; `python -m opgrasp.experiments.study --reanalyse DIR` (or this
command, which calls it) folds it into DIR/study.md.
"""
from __future__ import annotations

import argparse
import dataclasses
import gzip
import json
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

from opgrasp.errors import OpgraspError
from opgrasp.experiments import criterion as crit

SIMULATED_FILE = "study_simulated.json.gz"
SCORES = ("sim_regime", "sim_shipped", "sim_told")
STREAM = 7                 # the scoring draws' own seed-sequence entry: the study's trials use none
SET_APART = ("collision", "unstable")


# ---------------------------------------------------------------- scoring trials

def scoring_poses(o: dict, cfg, trials: int) -> np.ndarray:
    """(poses, trials, 4, 4): fresh hand-pose errors for every pose of one study object, from a
    seed sequence that differs from `study.trial_poses`' by one entry (independent draws)."""
    from opgrasp.experiments import study
    index = study.PAPER_OBJECTS.index(o["object"]) if o["set"] == "paper" else 100
    rng = np.random.default_rng([cfg.seed, index, sum(map(ord, o["object"])), STREAM])
    return np.array([[study.perturb(p, rng, cfg) for _ in range(trials)] for p in o["poses"]])


def _task(job):
    """(key, obj, gripper, physics, protocol, poses, friction, mass_scale) -> (key, outcome names)."""
    from opgrasp.sim.rollout import build_rollout_scene, run_trials
    key, obj, gripper, physics, protocol, poses, friction, mass_scale = job
    scene = build_rollout_scene(obj, gripper, physics, protocol, frame_sensors=False, sample_sensors=True)
    res = run_trials(scene, poses, friction=friction, mass_scale=mass_scale, early_stop=True)
    return key, [r["outcome"] for r in res]


def _jobs(objects: list[dict], regimes: list[dict], cfg, trials: int, done: dict | None = None) -> list:
    """Every scoring job (key, obj, gripper, physics, protocol, poses, friction, mass_scale), but
    those whose outcomes `done` already holds."""
    from opgrasp.experiments import study
    from opgrasp.sim.config import PhysicsConfig, resolve
    from opgrasp.sim.validate import ValidationConfig, draw_perturbations, friction_range_for, perturbed_poses
    shipped = ValidationConfig()
    pert = draw_perturbations(shipped, nominal_friction=PhysicsConfig().friction[0])
    jobs = []
    for o in objects:
        flat = scoring_poses(o, cfg, trials).reshape(-1, 4, 4)
        for r in regimes:
            physics = study._physics(r, o["obj"], o["gripper"], cfg.noslip_iterations)
            jobs.append(((o["object"], r["name"]), o["obj"], o["gripper"], physics, cfg.protocol, flat, None, None))
        k = len(o["poses"])
        default = study._physics({"friction": PhysicsConfig().friction[0],
                                  "grip_force": resolve(None, o["gripper"]).grip_force, "mass_scale": 1.0},
                                 o["obj"], o["gripper"], cfg.noslip_iterations)
        jobs.append(((o["object"], "shipped"), o["obj"], o["gripper"], default, cfg.protocol,
                     perturbed_poses(np.asarray(o["poses"]), pert).reshape(-1, 4, 4),
                     np.tile(pert.friction, k), np.tile(pert.mass_scale, k)))
        for r in regimes:                  # the validator told the regime's friction, force and mass
            told = dataclasses.replace(shipped, friction_range=friction_range_for(r["friction"]))
            tp = draw_perturbations(told, nominal_friction=r["friction"])
            jobs.append(((o["object"], f"told|{r['name']}"), o["obj"], o["gripper"],
                         study._physics(r, o["obj"], o["gripper"], cfg.noslip_iterations), cfg.protocol,
                         perturbed_poses(np.asarray(o["poses"]), tp).reshape(-1, 4, 4),
                         np.tile(tp.friction, k), np.tile(tp.mass_scale, k)))
    return [j for j in jobs if f"{j[0][0]}|{j[0][1]}" not in (done or {})]


def simulate(objects: list[dict], regimes: list[dict], cfg, trials: int, workers: int, progress=None,
             done: dict | None = None) -> dict:
    """{"object|regime": [[outcome per trial] per pose]}, "object|shipped" for the shipped validator,
    "object|told|regime" for the validator told the regime; `done`'s entries are kept, not rerun."""
    from opgrasp.sim.validate import ValidationConfig
    jobs = _jobs(objects, regimes, cfg, trials, done)
    per = {o["object"]: len(o["poses"]) for o in objects}
    out = dict(done or {})

    def keep(key, res):
        n = trials if len(key) == 2 and not key[1].startswith(("shipped", "told|")) else ValidationConfig().trials
        out[f"{key[0]}|{key[1]}"] = np.array(res).reshape(per[key[0]], n).tolist()
        if progress:
            progress(len(res))
    if workers <= 1:
        for j in jobs:
            keep(*_task(j))
        return out
    with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        for fut in as_completed([pool.submit(_task, j) for j in jobs]):
            keep(*fut.result())
    return out


# ---------------------------------------------------------------- scores and their AUCs

def pose_scores(outcomes: list, shipped: bool = False, m: int | None = None) -> np.ndarray:
    """One score per pose from its scoring trials: the share that lift (the first `m` of them), or,
    `shipped`, the validator's order: unperturbed lift (trial 0) first, then the share of all."""
    lifted = np.asarray(outcomes) == "lifted"
    if shipped:
        return lifted[:, 0] + lifted.mean(axis=1)
    return lifted[:, :m].mean(axis=1)


def score_columns(cols: dict, sim: dict, m: int | None = None) -> dict:
    """Per study trial row, each score of its pose (NaN where the row's regime was not scored)."""
    out = {s: np.full(len(cols["outcome"]), np.nan) for s in SCORES}
    cache = {}
    for i, (o, p, r) in enumerate(zip(cols["object"], cols["pose"], cols["regime"])):
        for s, key in (("sim_regime", f"{o}|{r}"), ("sim_shipped", f"{o}|shipped"), ("sim_told", f"{o}|told|{r}")):
            if key in sim:
                if key not in cache:
                    validator = s != "sim_regime"
                    cache[key] = pose_scores(sim[key], shipped=validator, m=None if validator else m)
                out[s][i] = cache[key][p]
    return out


def analyse(cols: dict, report: dict, sim: dict, trials: int) -> dict:
    """Per scored regime: AUC with its interval, on each object fold, per object, at m = 1, 2, 4 ...
    scoring trials, beside the pose ceiling and the best geometric criterion."""
    from opgrasp.experiments.heldout import _per_object_auc
    cfg_seed, boot = report["config"]["seed"], report["config"]["bootstrap"]
    outcome, reg, objects = (np.asarray(cols[k]) for k in ("outcome", "regime", "object"))
    ok, reached = outcome == "lifted", ~np.isin(outcome, SET_APART)
    full = score_columns(cols, sim)
    ms = [m for m in (1, 2, 4, 8, 16, 32) if m < trials] + [trials]
    partial = {m: score_columns(cols, sim, m)["sim_regime"] for m in ms}
    held = report.get("heldout") or {}
    band = set(report["summary"]["band"])
    rng = np.random.default_rng(cfg_seed)
    out = {}
    scores = [sc for sc in SCORES if not np.isnan(full[sc]).all()]
    for name in sorted({k.split("|")[1] for k in sim} - {"shipped", "told"}):
        mask = (reg == name) & reached
        if not ok[mask].any() or ok[mask].all():
            continue
        e = {"n": int(mask.sum()), "success_rate": float(ok[mask].mean()), "band": name in band, "auc": {}, "folds": {}}
        for s in scores:
            score, y, g = full[s][mask], ok[mask], objects[mask]
            lo, hi = crit.bootstrap_auc(score, y, g, boot, rng)
            e["auc"][s] = {"auc": crit.roc_auc(score, y), "low": lo, "high": hi}
            e["folds"][s] = [crit.roc_auc(score[np.isin(g, f)], y[np.isin(g, f)]) for f in report["folds"]]
        e["per_object_auc"] = {s: _per_object_auc(full[s][mask], ok[mask], objects[mask]) for s in scores}
        e["by_trials"] = {str(m): crit.roc_auc(partial[m][mask], ok[mask]) for m in ms}
        h = held.get("regimes", {}).get(name)
        if h:
            best = max(h["auc"], key=lambda p: h["auc"][p]["auc"] or 0)
            e["pose_ceiling_loo"] = h["pose_ceiling_loo"]
            e["best_geometric"] = {"name": best, **h["auc"][best],
                                   "folds": [f["best_test_auc"] for f in h["folds"]],
                                   "criterion": held["criterion"], "criterion_auc": h["auc"][held["criterion"]]["auc"]}
        out[name] = e
    def meets(e, sc):
        return sc in e["folds"] and all(v is not None and v >= 0.9 for v in e["folds"][sc])
    goal = [k for k, e in out.items() if e["band"] and meets(e, "sim_regime")]
    scored_band = [k for k in out if out[k]["band"]]
    told = [k for k in scored_band if meets(out[k], "sim_told")] if "sim_told" in scores else None
    return {"trials": trials, "shipped_trials": len(next(v for k, v in sim.items() if k.endswith("|shipped"))[0]),
            "regimes": out, "band": scored_band, "goal_regimes": goal, "told_goal_regimes": told,
            "goal_met": bool(scored_band) and len(goal) == len(band)}


# ---------------------------------------------------------------- report

def _f(v):
    return "n/a" if v is None else f"{v:.2f}"


def render(a: dict | None) -> list[str]:
    if not a or not a["regimes"]:
        return []
    ms = list(next(iter(a["regimes"].values()))["by_trials"])
    L = ["## The simulator as the criterion (experiments/simulated.py)", "",
         f"Each pose scored by simulated trials that are not the study's: `sim_regime`, the share of {a['trials']} fresh "
         "hand-pose draws that lift at the regime's own physics (the study's own physics and error model: the best a "
         "criterion that knows the physics can do); `sim_shipped`, the validator as shipped "
         f"({a['shipped_trials']} trials: unperturbed first, friction U[0.5, 1], mass x[0.5, 2], at friction 1.0, 20 N, "
         "the object's own mass, whatever the regime); `sim_told`, the same validator told the regime as a user tells "
         "it (`--friction MU --grip-force N --mass KG`: friction U[MU/2, MU], the regime's force and mass, mass still "
         "perturbed). Not fitted, so each AUC is held out; folds A / B as above.", "",
         "| regime | success | " + " | ".join(f"{sc} AUC [95 %] | fold A / B" for sc in SCORES) + " | pose ceiling | "
         "best geometric (folds A / B) | sim_regime AUC at m = " + " / ".join(ms) + " trials |",
         "|---|---|" + "---|---|" * len(SCORES) + "---|---|---|"]
    for k, e in sorted(a["regimes"].items(), key=lambda kv: kv[1]["success_rate"]):
        b = e.get("best_geometric")
        cells = [f"{_f(e['auc'][sc]['auc'])} [{_f(e['auc'][sc]['low'])}-{_f(e['auc'][sc]['high'])}] | "
                 f"{' / '.join(map(_f, e['folds'][sc]))}" if sc in e["auc"] else "n/a | n/a" for sc in SCORES]
        L.append(f"| {k}{' (band)' if e['band'] else ''} | {e['success_rate']:.2f} | " + " | ".join(cells)
                 + f" | {_f(e.get('pose_ceiling_loo'))} | "
                 + (f"{b['name']} {_f(b['auc'])} ({' / '.join(map(_f, b['folds']))})" if b else "n/a")
                 + " | " + " / ".join(_f(e["by_trials"][m]) for m in ms) + " |")
    L += ["", f"Goal (issue 10) with the simulator as the criterion (`sim_regime`): held-out AUC >= 0.9 on both folds in "
          f"every band regime: **{'met' if a['goal_met'] else 'not met'}** ({len(a['goal_regimes'])} of {len(a['band'])})"
          + (f"; with the validator told the physics (`sim_told`): {len(a['told_goal_regimes'])} of {len(a['band'])}."
             if a.get("told_goal_regimes") is not None else "."), ""]
    return L


def findings(a: dict | None) -> list[str]:
    if not a or not a["band"]:
        return []
    regs = [a["regimes"][k] for k in a["band"]]
    sim = [e["auc"]["sim_regime"]["auc"] for e in regs]
    folds = [v for e in regs for v in e["folds"]["sim_regime"] if v is not None]
    ship = [e["auc"]["sim_shipped"]["auc"] for e in regs]
    geo = [e["best_geometric"]["auc"] for e in regs if e.get("best_geometric")]
    told = [e["auc"]["sim_told"]["auc"] for e in regs if "sim_told" in e["auc"]]
    told_text = (f"; told the regime's friction, grip force and mass as a user tells it, {min(told):.2f}-{max(told):.2f} "
                 f"(both folds >= 0.9 in {len(a['told_goal_regimes'])} of {len(a['band'])})" if told else "")
    return [f"Simulated before it is executed ({a['trials']} fresh draws per pose at the regime's physics), a pose's "
            f"lift share ranks the study's trials at AUC {min(sim):.2f}-{max(sim):.2f} in the band (folds "
            f"{min(folds):.2f}-{max(folds):.2f}; >= 0.9 on both folds in {len(a['goal_regimes'])} of {len(a['band'])}), "
            f"against {min(geo):.2f}-{max(geo):.2f} for the best geometric criterion; the validator as shipped, at its "
            f"fixed physics, {min(ship):.2f}-{max(ship):.2f}{told_text}."] if geo else []


def figure(a: dict, heldout: dict):
    """Held-out AUC with its interval per band regime: the simulator's two scores beside the best
    geometric criterion, the paper's contact area and the pose ceiling."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    band = sorted(a["band"], key=lambda k: a["regimes"][k]["success_rate"])
    x = np.arange(len(band))
    fig, ax = plt.subplots(figsize=(8, 4))
    series = [("sim_regime", f"simulated, {a['trials']} draws at the regime's physics", "o",
               [a["regimes"][k]["auc"]["sim_regime"] for k in band]),
              ("best", "best geometric criterion (pooled)", "s",
               [{k2: heldout["regimes"][k]["auc"][heldout["best"][k]][k2] for k2 in ("auc", "low", "high")} for k in band]),
              ("area", "paper's contact area (cloud)", "^", [heldout["regimes"][k]["auc"]["area_cloud"] for k in band]),
              ("sim_shipped", "validator as shipped (fixed physics)", "v",
               [a["regimes"][k]["auc"]["sim_shipped"] for k in band])]
    if all("sim_told" in a["regimes"][k]["auc"] for k in band):
        series.insert(1, ("sim_told", "validator told the physics (--friction, --grip-force, --mass)", "D",
                          [a["regimes"][k]["auc"]["sim_told"] for k in band]))
    for off, (_, label, marker, e) in zip(np.linspace(-0.24, 0.24, len(series)), series):
        y = np.array([v["auc"] for v in e], float)
        lo, hi = np.array([v["low"] for v in e], float), np.array([v["high"] for v in e], float)
        ax.errorbar(x + off, y, yerr=[y - lo, hi - y], fmt=marker, ms=4, capsize=2, label=label)
    ax.plot(x, [a["regimes"][k].get("pose_ceiling_loo") or np.nan for k in band], "k_", ms=14, label="pose ceiling")
    ax.axhline(0.9, color="k", lw=0.6, ls="--")
    ax.set_xticks(x, [f"{k}\n{a['regimes'][k]['success_rate'] * 100:.0f} % lift" for k in band], rotation=40,
                  ha="right", fontsize=7)
    ax.set_ylim(0.4, 1.0)
    ax.set_ylabel("held-out ROC AUC (object bootstrap 95 %)")
    ax.legend(fontsize=7, loc="lower left")
    ax.set_title(f"The simulator as the criterion: the {len(band)} band regimes (30-70 % lift), reached trials", fontsize=9)
    return fig


def write(path: Path, sim: dict, meta: dict) -> None:
    tmp = path.with_suffix(".tmp")
    with gzip.open(tmp, "wt") as f:
        json.dump({"meta": meta, "outcomes": sim}, f, separators=(",", ":"))
    tmp.replace(path)


def read(path: Path) -> tuple[dict, dict]:
    with gzip.open(path, "rt") as f:
        d = json.load(f)
    return d["outcomes"], d["meta"]


def run(study_dir: Path, regimes: str = "band", trials: int = 8, workers: int = 2) -> Path:
    """Re-plan the study's poses, simulate their scoring trials, write DIR/study_simulated.json.gz."""
    from tqdm import tqdm

    from opgrasp.experiments import reached, study
    from opgrasp.machine import machine_info
    from opgrasp.planner.config import config_from_dict
    if regimes not in ("band", "all"):
        raise OpgraspError(f"--regimes must be band or all, got {regimes!r}")
    if int(trials) < 1 or int(workers) < 1:
        raise OpgraspError(f"--trials and --workers must be >= 1, got {trials} and {workers}")
    report = json.loads((study_dir / "study.json").read_text())
    cfg = config_from_dict(study.StudyConfig, report["config"])
    cols = study._read_trials(study_dir / study.TRIALS_FILE)
    chosen = [r for r in cfg.regimes() if regimes == "all" or r["name"] in report["summary"]["band"]]
    objects, _ = study.plan_objects(cfg)
    reached.check_replanned(objects, cols)
    path, digest = study_dir / SIMULATED_FILE, study_digest(cols)
    done, meta = read(path) if path.exists() else ({}, {})
    if meta.get("study") not in (None, digest) or meta.get("trials") != int(trials) or meta.get("stream") != STREAM:
        done, meta = {}, {}                # another study or settings: nothing is reused
    pending = sum(len(j[5]) for j in _jobs(objects, chosen, cfg, int(trials), done))
    start = time.perf_counter()
    with tqdm(total=pending, unit="trial", desc="scoring trials") as bar:
        sim = simulate(objects, chosen, cfg, int(trials), int(workers), bar.update, done=done)
    meta = {"format": "opgrasp.study_simulated/1", "machine": machine_info(), "trials": int(trials),
            "regimes": sorted(set(meta.get("regimes", [])) | {r["name"] for r in chosen}), "stream": STREAM,
            "study": digest, "workers": int(workers),
            "seconds": round(meta.get("seconds", 0.0) + time.perf_counter() - start, 1),
            "scoring_trials": int(meta.get("scoring_trials", 0)) + pending}
    write(path, sim, meta)
    return path


def study_digest(cols: dict) -> str:
    """A fingerprint of a study's recorded trials (objects, poses, their geometry, regimes,
    outcomes): scoring trials belong to the study they were drawn for."""
    import hashlib
    text = json.dumps([cols[k] for k in ("object", "pose", "trial", "regime", "outcome", "area_mesh", "lever")],
                      separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("study_dir", type=Path)
    p.add_argument("--regimes", default="band", help="band (the 30-70 %% regimes) or all")
    p.add_argument("--trials", type=int, default=8, help="scoring trials per pose and regime")
    p.add_argument("--workers", type=int, default=2)
    args = p.parse_args(argv)
    if not (args.study_dir / "study.json").exists():
        raise SystemExit(f"error: {args.study_dir} has no study.json; run `opgrasp study -o {args.study_dir}` first")
    try:
        path = run(args.study_dir, args.regimes, args.trials, args.workers)
        from opgrasp.experiments.study import reanalyse
        reanalyse(args.study_dir)
    except OpgraspError as e:
        raise SystemExit(f"error: {e}")
    print(f"wrote {path} and {args.study_dir / 'study.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
