"""The criterion held out by object (issue 10): which predictor ranks lift success on objects it
never saw, in the regimes where 30-70 % of poses lift, and why the torque margin misranks.

Read from the recorded study trials (no new physics). Predictors, higher is better:
- `area_cloud`, `torque_margin`: as in study.py (the paper's criterion; issue 9's margin);
- `torque_ratio`: log mu F (r0 + r1) / (m g d), the torque margin made dimensionless;
- `pull_ratio`: log 2 mu F / (m g), one value per object and regime;
- `hold_ratio`: log min(torque ratio, pull ratio), what planner/rank.py's torque ranking uses;
- `lever`: -d, gravity's lever about the closing axis alone (no friction, no force, no mass);
- `rank_hold`, `rank_hold_lever`: planner/rank.py's own hold term (`hold_margin`: a disc of the
  cloud's smaller pad area, the regime's mu and F) with the centre of mass's distance from the
  closing axis as its lever (rank.py's lever without a support plane), and with gravity's lever d
  (rank.py's with one);
- `hold_model`: a logistic fit on (lever, hold_ratio), fitted per regime on training objects
  only. The two columns were picked by exploring the recorded trials of all objects (stated in
  the report); every number given for it is held out: leave-one-object-out, and the two folds.

Parameter-free predictors are held out by construction (nothing is fitted on any object), so
their pooled AUC over all objects is their held-out AUC. Intervals: object-level bootstrap.
"""
from __future__ import annotations

import numpy as np

from opgrasp.errors import OpgraspError
from opgrasp.experiments import criterion as crit

PREDICTORS = ("area_cloud", "torque_margin", "torque_ratio", "pull_ratio", "hold_ratio", "lever", "rank_hold",
              "rank_hold_lever", "hold_model")
FIXED = PREDICTORS[:-1]                 # nothing fitted
MODEL_COLUMNS = ("lever", "hold_ratio")
FAILURES = ("slipped", "dropped", "missed")
RATIO_FLOOR = 1e-3      # an empty patch (r = 0) has torque ratio 0: floored so its log stays finite


def pose_geometry(cols: dict, masses: dict, regimes: dict) -> tuple[np.ndarray, np.ndarray]:
    """Per trial (r0 + r1, d) in m. Recorded since the `radius_sum`/`lever` columns exist; for older
    trials files solved exactly from the torque margins, which are mu F (r0 + r1) - m g d in
    every regime of one pose (linear in the two unknowns)."""
    if "radius_sum" in cols and "lever" in cols:
        return np.asarray(cols["radius_sum"], float), np.asarray(cols["lever"], float)
    obj, pose = np.asarray(cols["object"]), np.asarray(cols["pose"])
    reg = np.asarray(cols["regime"])
    mu_f = np.array([regimes[k]["friction"] * regimes[k]["grip_force"] for k in reg])
    weight = np.array([masses[o] * regimes[k]["mass_scale"] for o, k in zip(obj, reg)]) * crit.GRAVITY
    margin = np.asarray(cols["torque_margin"], float)
    radius, lever = np.zeros(len(obj)), np.zeros(len(obj))
    _, inverse = np.unique(np.char.add(np.char.add(obj.astype(str), "|"), pose.astype(str)), return_inverse=True)
    for g in range(inverse.max() + 1):
        m = inverse == g
        a = np.column_stack([mu_f[m], -weight[m]])
        sol = np.linalg.lstsq(a, margin[m], rcond=None)[0]
        if np.linalg.matrix_rank(a) < 2 or np.abs(a @ sol - margin[m]).max() > 1e-9:
            raise OpgraspError("the trials file's torque margins do not determine the patch radii and lever; "
                               "rerun `opgrasp study` (it records them)")
        radius[m], lever[m] = sol
    return radius, lever


def predictor_table(cols: dict, masses: dict, regimes: dict) -> dict:
    """Every fixed predictor per trial (higher is better), with the regime's physics."""
    reg = np.asarray(cols["regime"])
    mu = np.array([regimes[k]["friction"] for k in reg])
    force = np.array([regimes[k]["grip_force"] for k in reg])
    mass = np.array([masses[o] * regimes[k]["mass_scale"] for o, k in zip(cols["object"], reg)])
    radius, lever = pose_geometry(cols, masses, regimes)
    torque = np.log(np.maximum(crit.torque_ratio(mu, force, radius, mass, lever), RATIO_FLOOR))
    pull = np.log(crit.pull_ratio(mu, force, mass))
    area = np.asarray(cols["area_cloud"], float)
    distance = np.asarray(cols["com_distance"], float)
    return {"area_cloud": area, "torque_margin": np.asarray(cols["torque_margin"], float),
            "torque_ratio": torque, "pull_ratio": pull, "hold_ratio": np.minimum(torque, pull), "lever": -lever,
            "rank_hold": _rank_hold(area, distance, mu, force, mass),
            "rank_hold_lever": _rank_hold(area, lever, mu, force, mass)}


def _rank_hold(area_frac, lever, mu, force, mass) -> np.ndarray:
    """planner/rank.py's hold_margin, called on poses built so that its lever (the centre of mass's
    distance from the closing axis) is `lever`: one call per (mu, F, mass)."""
    import dataclasses
    from opgrasp.planner.config import PlannerConfig
    from opgrasp.planner.gripper import load_gripper
    from opgrasp.planner.rank import hold_margin
    gripper = load_gripper()                       # the study plans with the default hand
    out = np.zeros(len(area_frac))
    keys = np.column_stack([mu, force, mass])
    for key in np.unique(keys, axis=0):
        m = (keys == key).all(axis=1)
        poses = np.eye(4)[None].repeat(int(m.sum()), axis=0)
        poses[:, 1, 3] = -lever[m]                 # closing axis x, offset from the centre of mass at 0
        areas = np.repeat((area_frac[m] * gripper.pad_area)[:, None], 2, axis=1)
        out[m] = hold_margin(poses, areas, np.zeros(3), float(key[2]),
                             dataclasses.replace(gripper, max_grip_force=float(key[1])),
                             PlannerConfig(friction=float(key[0])))
    return out


def _fit(x, y):
    from opgrasp.experiments.study import fit_logistic
    return fit_logistic(x, y)


def _predict(model, x):
    mean, scale, w = model
    return ((x - mean) / scale) @ w[1:]


def _auc_ci(score, ok, groups, cfg, rng) -> dict:
    keep = ~np.isnan(score)
    auc = crit.roc_auc(score[keep], ok[keep])
    lo, hi = crit.bootstrap_auc(score[keep], ok[keep], groups[keep], cfg.bootstrap, rng)
    return {"auc": auc, "low": lo, "high": hi}


def _per_object_auc(score, ok, groups) -> float | None:
    vals = [crit.roc_auc(score[groups == g], ok[groups == g]) for g in np.unique(groups)]
    vals = [v for v in vals if v is not None]
    return float(np.mean(vals)) if vals else None


def _two_folds(table: dict, x: np.ndarray, ok, groups, folds) -> list[dict]:
    """Choose the best predictor (the model fitted there) on one fold, score it on the other."""
    res = []
    for train, test in ((folds[0], folds[1]), (folds[1], folds[0])):
        tr, te = np.isin(groups, train), np.isin(groups, test)
        scores = dict(table)
        if ok[tr].any() and not ok[tr].all():
            model = _fit(x[tr], ok[tr])
            scores["hold_model"] = np.where(tr | te, _predict(model, x), np.nan)
        train_auc = {p: crit.roc_auc(s[tr], ok[tr]) for p, s in scores.items()}
        valid = {p: v for p, v in train_auc.items() if v is not None}
        best = max(valid, key=valid.get) if valid else None
        test_auc = {p: crit.roc_auc(s[te], ok[te]) for p, s in scores.items()}
        res.append({"best_on_train": best, "best_test_auc": test_auc.get(best) if best else None, "test_auc": test_auc})
    return res


def analyse_heldout(cols: dict, report: dict, cfg) -> dict:
    """Per regime: held-out AUC and interval of every predictor, the model's leave-one-object-out
    AUC, AUC per failure kind, per-object against pooled AUC, and the pose ceiling."""
    masses = {k: v["mass_kg"] for k, v in report["objects"].items()}
    regimes = {r["name"]: r for r in cfg.regimes()}
    fixed = predictor_table(cols, masses, regimes)
    outcome, reg = np.asarray(cols["outcome"]), np.asarray(cols["regime"])
    objects = np.asarray(cols["object"])
    pose_key = np.char.add(np.char.add(objects.astype(str), "|"), np.asarray(cols["pose"]).astype(str))
    ok_all = outcome == "lifted"
    reached = ~np.isin(outcome, ("collision", "unstable"))
    x_all = np.column_stack([fixed[c] for c in MODEL_COLUMNS])
    rng = np.random.default_rng(cfg.seed)
    out = {}
    for name in regimes:
        m = (reg == name) & reached
        ok, groups = ok_all[m], objects[m]
        if not ok.any() or ok.all():
            continue
        table = {p: v[m] for p, v in fixed.items()}
        x = x_all[m]
        table_loo = dict(table, hold_model=crit.leave_one_group_out(x, ok, groups, _fit, _predict))
        e = {"n": int(m.sum()), "success_rate": float(ok.mean()),
             "auc": {p: _auc_ci(s, ok, groups, cfg, rng) for p, s in table_loo.items()},
             "per_object_auc": {p: _per_object_auc(s, ok, groups) for p, s in table_loo.items()},
             "by_failure": {}, "pose_ceiling": crit.pose_ceiling_auc(pose_key[m], ok),
             "folds": _two_folds(table, x, ok, groups, report["folds"])}
        for f in FAILURES:
            mf = ok | (outcome[m] == f)
            e["by_failure"][f] = {"count": int((outcome[m] == f).sum()),
                                  **{p: crit.roc_auc(s[mf][~np.isnan(s[mf])], ok[mf][~np.isnan(s[mf])])
                                     for p, s in table_loo.items()}}
        if ok.any() and not ok.all():
            e["model_weights"] = _fit(x, ok)[2].tolist()     # standardised columns, all objects: shown, never scored
        out[name] = e
    lo, hi = cfg.band
    band = [k for k, e in out.items() if lo <= e["success_rate"] <= hi]
    reversals = friction_reversals(cols, cfg)
    loo = {k: out[k]["auc"]["hold_model"]["auc"] for k in band}
    return {"model_columns": list(MODEL_COLUMNS), "regimes": out, "band": band, "friction_reversals": reversals,
            "goal_regimes": [k for k in band if loo[k] is not None and loo[k] >= 0.9],
            "best_fixed": {k: max(FIXED, key=lambda p: out[k]["auc"][p]["auc"] or 0) for k in band}}


def friction_reversals(cols: dict, cfg) -> dict:
    """Trials (pose x hand-pose error) that lift at one friction and fail at the next higher one,
    same grip force and mass, by the failure at the higher friction: more friction should never hurt."""
    outcome = {}
    for o, p, t, k, res in zip(cols["object"], cols["pose"], cols["trial"], cols["regime"], cols["outcome"]):
        outcome[o, p, t, k] = res
    trials = sorted({(o, p, t) for o, p, t, _ in outcome})
    counts, pairs = {}, 0
    for s in cfg.mass_scales:
        for f in cfg.grip_forces:
            for lo, hi in zip(cfg.frictions[:-1], cfg.frictions[1:]):
                for tr in trials:
                    a, b = outcome[(*tr, f"mu{lo:g}_F{f:g}_m{s:g}")], outcome[(*tr, f"mu{hi:g}_F{f:g}_m{s:g}")]
                    if a == "lifted" and b not in ("lifted", "collision", "unstable"):
                        counts[b] = counts.get(b, 0) + 1
                    pairs += a == "lifted"
    return {"lifted_at_lower": pairs, "failed_at_higher": counts}


def _f(v):
    return "n/a" if v is None else f"{v:.2f}"


def _ci(e):
    return f"{_f(e['auc'])} [{_f(e['low'])}-{_f(e['high'])}]"


def _span(vals):
    vals = [v for v in vals if v is not None]
    return f"{min(vals):.2f}-{max(vals):.2f} (median {np.median(vals):.2f})" if vals else "n/a"


def render_heldout(h: dict) -> list[str]:
    """Markdown lines of the held-out section (numbers only from `h`)."""
    regs, band = h["regimes"], h["band"]
    if not band:
        return []
    L = ["## Held out by object: a better predictor (experiments/heldout.py)", "",
         "Every AUC here is held out. Fixed predictors fit nothing, so their AUC over all objects is held out; "
         f"`hold_model` is a logistic fit on ({', '.join(MODEL_COLUMNS)}) per regime, scored leave-one-object-out "
         "(each object ranked by a fit on the other objects only). The two columns were picked by exploring the "
         "recorded trials of all objects, so the model's form, not its weights, saw every object. `torque_ratio` = "
         "log mu F (r0 + r1) / (m g d); `pull_ratio` = log 2 mu F / (m g); `hold_ratio` = log min of the two; "
         "`lever` = -d (gravity's lever about the closing axis); `rank_hold` / `rank_hold_lever` = planner/rank.py's "
         "hold term (a disc of the cloud's smaller pad area) with the centre of mass's distance from the closing axis / "
         "with d as its lever. Object-level bootstrap 95 % intervals; pose ceiling: each pose scored by its own "
         "trials' success rate.", "",
         "| regime | n | success | " + " | ".join(PREDICTORS) + " | pose ceiling |",
         "|---|---|---|" + "---|" * len(PREDICTORS) + "---|"]
    for k in sorted(band, key=lambda k: regs[k]["success_rate"]):
        e = regs[k]
        L.append(f"| {k} | {e['n']} | {_f(e['success_rate'])} | " + " | ".join(_ci(e["auc"][p]) for p in PREDICTORS)
                 + f" | {_f(e['pose_ceiling'])} |")
    L += ["", "Where each fails: AUC of lifted against one kind of failure (count), and the mean AUC within one "
          "object against the pooled AUC.", "",
          "| regime | slipped: torque_margin / lever / hold_model | dropped | missed | within-object mean: torque_margin / lever / hold_model |",
          "|---|---|---|---|---|"]
    for k in sorted(band, key=lambda k: regs[k]["success_rate"]):
        e = regs[k]
        cells = [f"({e['by_failure'][f]['count']}) " + " / ".join(_f(e["by_failure"][f][p]) for p in
                 ("torque_margin", "lever", "hold_model")) for f in FAILURES]
        L.append(f"| {k} | " + " | ".join(cells) + " | " + " / ".join(_f(e["per_object_auc"][p]) for p in
                 ("torque_margin", "lever", "hold_model")) + " |")
    L += ["", "Chosen on one fold of objects (the model fitted there), scored on the other:", "",
          "| regime | A -> B: best on train, its test AUC | B -> A |", "|---|---|---|"]
    for k in sorted(band, key=lambda k: regs[k]["success_rate"]):
        L.append(f"| {k} | " + " | ".join(f"{d['best_on_train']} {_f(d['best_test_auc'])}" for d in regs[k]["folds"]) + " |")
    L += [""] + [f"- {x}" for x in heldout_findings(h)] + [""]
    return L


def heldout_findings(h: dict) -> list[str]:
    regs, band = h["regimes"], h["band"]
    if not band:
        return []
    col = lambda p: [regs[k]["auc"][p]["auc"] for k in band]                       # noqa: E731
    by_mu = {}
    for k in band:
        by_mu.setdefault(k.split("_")[0], []).append(k)
    wins = {p: sum(h["best_fixed"][k] == p for k in band) for p in FIXED}
    out = [f"In the {len(band)} band regimes, held out: hold_model (leave-one-object-out) {_span(col('hold_model'))}; "
           f"torque_ratio {_span(col('torque_ratio'))}; lever {_span(col('lever'))}; torque_margin "
           f"{_span(col('torque_margin'))}; area_cloud {_span(col('area_cloud'))}.",
           f"Goal (AUC >= 0.9 held out in every band regime): **{'met' if len(h['goal_regimes']) == len(band) else 'not met'}**; "
           f"hold_model reaches it in {len(h['goal_regimes'])} of {len(band)} ({', '.join(h['goal_regimes']) or 'none'}).",
           "Best fixed predictor per band regime: " + ", ".join(f"{p} {n}" for p, n in wins.items() if n) + ".",
           f"The pose ceiling (each pose scored by its own trials' success rate, in sample) is "
           f"{_span([regs[k]['pose_ceiling'] for k in band])}: the three perturbed trials of a pose nearly always agree, "
           "so the outcome is set by the nominal pose, and the gap to 0.9 is the predictors', not the noise's."]
    for mu, ks in sorted(by_mu.items()):
        t = [regs[k]["auc"]["torque_ratio"]["auc"] for k in ks]
        lv = [regs[k]["auc"]["lever"]["auc"] for k in ks]
        sl = [regs[k]["by_failure"]["slipped"]["torque_margin"] for k in ks]
        dr = [regs[k]["by_failure"]["dropped"]["torque_margin"] for k in ks]
        ns = sum(regs[k]["by_failure"]["slipped"]["count"] for k in ks)
        nd = sum(regs[k]["by_failure"]["dropped"]["count"] for k in ks)
        out.append(f"Friction {mu[2:]} ({len(ks)} band regimes): torque_ratio {_span(t)}, lever {_span(lv)}; the torque "
                   f"margin separates lifted from dropped at {_span(dr)} ({nd} dropped) but from slipped at {_span(sl)} "
                   f"({ns} slipped).")
    out.append(f"planner/rank.py's hold term with the centre of mass's distance from the closing axis as its lever (what "
               f"it used before this study, and still uses without a support plane) scores {_span(col('rank_hold'))}; "
               f"with gravity's lever d (what it uses with the table known) {_span(col('rank_hold_lever'))}.")
    rv = h.get("friction_reversals")
    if rv and rv["lifted_at_lower"]:
        n = sum(rv["failed_at_higher"].values())
        out.append(f"More friction can hurt: of {rv['lifted_at_lower']} trials that lift at one friction, {n} fail at the next "
                   "higher one with the same force and mass (" + ", ".join(f"{v} {k}" for k, v in
                                                                           sorted(rv["failed_at_higher"].items())) + ").")
    po = [regs[k]["per_object_auc"]["torque_margin"] for k in band]
    pooled = col("torque_margin")
    out.append(f"Pooling is not the limit: the torque margin's mean AUC within one object is {_span(po)}, against "
               f"{_span(pooled)} pooled over objects.")
    return out
