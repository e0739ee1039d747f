"""The criterion held out by object (issue 10): which predictor ranks lift success on objects it
never saw, in the regimes where 30-70 % of poses lift, and where each fails.

Read from the recorded study trials (no new physics). Predictors, higher is better:
- `area_cloud`, `torque_margin`: as in study.py (the paper's criterion; issue 9's margin);
- `torque_ratio`: log mu F (r0 + r1) / (m g d), the torque margin made dimensionless;
- `pull_ratio`: log 2 mu F / (m g), one value per object and regime;
- `hold_ratio`: log min(torque ratio, pull ratio), what planner/rank.py's torque ranking uses;
- `lever`: -d, gravity's lever about the closing axis alone (no friction, no force, no mass);
- `swing`: minus the angle the object turns about the closing axis until its centre of mass hangs
  below it (study.swing_angle): what a grasp pivoting on an edge or point contact turns by;
- `rank_hold`, `rank_hold_lever`: planner/rank.py's own hold term (`hold_margin`: a disc of the
  cloud's smaller pad area, the regime's mu and F) with the centre of mass's distance from the
  closing axis as its lever (rank.py's lever without a support plane), and with gravity's lever d
  (rank.py's with one);
- `hold_model`: a logistic fit on (lever, hold_ratio); `phys_model`: on (lever, hold_ratio, swing,
  wedge, skew) (wedge: the two faces' angle from parallel, skew: the touched normals' angle from
  the closing axis, study.pose_features). Both fitted per regime on training objects only. Their
  columns were picked by exploring the recorded trials of all objects (stated in the report);
  every number given for them is held out: leave-one-object-out, and the two folds.

Parameter-free predictors are held out by construction (nothing is fitted on any object), so
their pooled AUC over all objects is their held-out AUC. Intervals: object-level bootstrap.
"""
from __future__ import annotations

import numpy as np

from opgrasp.errors import OpgraspError
from opgrasp.experiments import criterion as crit

FIXED = ("area_cloud", "torque_margin", "torque_ratio", "pull_ratio", "hold_ratio", "lever", "swing", "rank_hold",
         "rank_hold_lever")                          # nothing fitted
MODELS = {"hold_model": ("lever", "hold_ratio"), "phys_model": ("lever", "hold_ratio", "swing", "wedge", "skew")}
PREDICTORS = FIXED + tuple(MODELS)
MODEL_COLUMNS = MODELS["hold_model"]
CRITERION = "phys_model"                # the criterion this study proposes (hold_model on older trials files)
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
    """Every fixed predictor per trial (higher is better), with the regime's physics; `swing`,
    `wedge` and `skew` (negated: smaller is better) where the trials file records them."""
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
            "rank_hold_lever": _rank_hold(area, lever, mu, force, mass),
            **{k: -np.asarray(cols[k], float) for k in ("swing", "wedge", "skew") if k in cols}}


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


def _two_folds(table: dict, inputs: dict, ok, groups, folds) -> list[dict]:
    """Choose the best predictor (the models fitted there) on one fold, score it on the other."""
    res = []
    for train, test in ((folds[0], folds[1]), (folds[1], folds[0])):
        tr, te = np.isin(groups, train), np.isin(groups, test)
        scores = {p: v for p, v in table.items() if p in FIXED}
        if ok[tr].any() and not ok[tr].all():
            for name, x in inputs.items():
                scores[name] = np.where(tr | te, _predict(_fit(x[tr], ok[tr]), x), np.nan)
        train_auc = {p: crit.roc_auc(s[tr], ok[tr]) for p, s in scores.items()}
        valid = {p: v for p, v in train_auc.items() if v is not None}
        best = max(valid, key=valid.get) if valid else None
        test_auc = {p: crit.roc_auc(s[te], ok[te]) for p, s in scores.items()}
        res.append({"best_on_train": best, "best_test_auc": test_auc.get(best) if best else None, "test_auc": test_auc})
    return res


def _worst_object(score, ok, groups, min_trials: int = 12):
    """(object, AUC, trials) of the object this score ranks worst (both outcomes, >= min_trials)."""
    worst = None
    for g in np.unique(groups):
        m = groups == g
        auc = crit.roc_auc(score[m], ok[m]) if m.sum() >= min_trials else None
        if auc is not None and (worst is None or auc < worst[1]):
            worst = (str(g), auc, int(m.sum()))
    return worst


def analyse_heldout(cols: dict, report: dict, cfg) -> dict:
    """Per regime: held-out AUC and interval of every predictor, the models' leave-one-object-out
    AUC, AUC per failure kind, per-object against pooled AUC, worst object, and the pose ceiling
    (in sample and leave-one-trial-out)."""
    masses = {k: v["mass_kg"] for k, v in report["objects"].items()}
    regimes = {r["name"]: r for r in cfg.regimes()}
    fixed = predictor_table(cols, masses, regimes)
    models = {name: c for name, c in MODELS.items() if all(k in fixed for k in c)}
    predictors = [p for p in FIXED if p in fixed] + list(models)
    outcome, reg = np.asarray(cols["outcome"]), np.asarray(cols["regime"])
    objects = np.asarray(cols["object"])
    pose_key = np.char.add(np.char.add(objects.astype(str), "|"), np.asarray(cols["pose"]).astype(str))
    ok_all = outcome == "lifted"
    reached = ~np.isin(outcome, ("collision", "unstable"))
    x_all = {name: np.column_stack([fixed[k] for k in c]) for name, c in models.items()}
    rng = np.random.default_rng(cfg.seed)
    out = {}
    for name in regimes:
        m = (reg == name) & reached
        ok, groups = ok_all[m], objects[m]
        if not ok.any() or ok.all():
            continue
        table = {p: fixed[p][m] for p in predictors if p in fixed}
        inputs = {k: x[m] for k, x in x_all.items()}
        table.update({k: crit.leave_one_group_out(x, ok, groups, _fit, _predict) for k, x in inputs.items()})
        e = {"n": int(m.sum()), "success_rate": float(ok.mean()),
             "auc": {p: _auc_ci(s, ok, groups, cfg, rng) for p, s in table.items()},
             "per_object_auc": {p: _per_object_auc(s, ok, groups) for p, s in table.items()},
             "worst_object": {p: _worst_object(s, ok, groups) for p, s in table.items()},
             "by_failure": {}, "pose_ceiling": crit.pose_ceiling_auc(pose_key[m], ok),
             "pose_ceiling_loo": crit.pose_ceiling_auc(pose_key[m], ok, leave_one_out=True),
             "pose_agreement": crit.pose_agreement(pose_key[m], ok),
             "folds": _two_folds(table, inputs, ok, groups, report["folds"])}
        for f in FAILURES:
            mf = ok | (outcome[m] == f)
            e["by_failure"][f] = {"count": int((outcome[m] == f).sum()),
                                  **{p: crit.roc_auc(s[mf][~np.isnan(s[mf])], ok[mf][~np.isnan(s[mf])])
                                     for p, s in table.items()}}
        e["model_weights"] = {k: _fit(x, ok)[2].tolist() for k, x in inputs.items()}   # all objects: shown, never scored
        out[name] = e
    lo, hi = cfg.band
    band = [k for k, e in out.items() if lo <= e["success_rate"] <= hi]
    criterion = CRITERION if CRITERION in models else "hold_model"
    auc = {k: out[k]["auc"][criterion]["auc"] for k in band}
    best = {k: max(predictors, key=lambda p: out[k]["auc"][p]["auc"] or 0) for k in band}
    return {"model_columns": {k: list(v) for k, v in models.items()}, "predictors": predictors, "criterion": criterion,
            "regimes": out, "band": band, "friction_reversals": friction_reversals(cols, cfg),
            "goal_regimes": [k for k in band if auc[k] is not None and auc[k] >= 0.9],
            "best": best, "best_goal_regimes": [k for k in band if (out[k]["auc"][best[k]]["auc"] or 0) >= 0.9],
            "best_fixed": {k: max((p for p in FIXED if p in fixed), key=lambda p: out[k]["auc"][p]["auc"] or 0)
                           for k in band}}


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


SHOWN = ("torque_margin", "lever", "swing", "hold_model", "phys_model")     # per failure kind


def render_heldout(h: dict) -> list[str]:
    """Markdown lines of the held-out section (numbers only from `h`)."""
    regs, band, preds = h["regimes"], h["band"], h["predictors"]
    if not band:
        return []
    shown = [p for p in SHOWN if p in preds]
    models = "; ".join(f"`{k}` = logistic on ({', '.join(v)})" for k, v in h["model_columns"].items())
    L = ["## Held out by object: the criterion where grasps fail (experiments/heldout.py)", "",
         "Every AUC here is held out. Fixed predictors fit nothing, so their AUC over all objects is held out; "
         f"{models}, fitted per regime and scored leave-one-object-out (each object ranked by a fit on the other "
         "objects only). The models' columns were picked by exploring the recorded trials of all objects, so their "
         "form, not their weights, saw every object. `torque_ratio` = log mu F (r0 + r1) / (m g d); `pull_ratio` = "
         "log 2 mu F / (m g); `hold_ratio` = log min of the two; `lever` = -d (gravity's lever about the closing "
         "axis); `swing` = minus the angle the object turns about the closing axis until its centre of mass hangs "
         "below it; wedge / skew = the faces' angle from parallel / the touched normals' angle from the closing "
         "axis; `rank_hold` / `rank_hold_lever` = planner/rank.py's hold term (a disc of the cloud's smaller pad "
         "area) with the centre of mass's distance from the closing axis / with d as its lever. Object-level "
         "bootstrap 95 % intervals. Pose ceiling: each trial scored by its pose's success rate, in sample (its own "
         "outcome counted) / from the pose's other trials only; 'agree': the share of poses whose trials all agree.", "",
         "| regime | n | success | " + " | ".join(preds) + " | best held out | pose ceiling: in sample / other trials | agree |",
         "|---|---|---|" + "---|" * len(preds) + "---|---|---|"]
    for k in sorted(band, key=lambda k: regs[k]["success_rate"]):
        e, b = regs[k], h["best"][k]
        L.append(f"| {k} | {e['n']} | {_f(e['success_rate'])} | " + " | ".join(_ci(e["auc"][p]) for p in preds)
                 + f" | {b} {_ci(e['auc'][b])} | {_f(e['pose_ceiling'])} / {_f(e.get('pose_ceiling_loo'))} | "
                 f"{_f(e.get('pose_agreement'))} |")
    L += ["", "Where each fails: AUC of lifted against one kind of failure (count), and the mean AUC within one "
          "object against the pooled AUC.", "",
          f"| regime | slipped: {' / '.join(shown)} | dropped | missed | within-object mean: {' / '.join(shown)} |",
          "|---|---|---|---|---|"]
    for k in sorted(band, key=lambda k: regs[k]["success_rate"]):
        e = regs[k]
        cells = [f"({e['by_failure'][f]['count']}) " + " / ".join(_f(e["by_failure"][f][p]) for p in shown)
                 for f in FAILURES]
        L.append(f"| {k} | " + " | ".join(cells) + " | " + " / ".join(_f(e["per_object_auc"][p]) for p in shown) + " |")
    L += ["", "Chosen on one fold of objects (the models fitted there), scored on the other:", "",
          "| regime | A -> B: best on train, its test AUC | B -> A |", "|---|---|---|"]
    for k in sorted(band, key=lambda k: regs[k]["success_rate"]):
        L.append(f"| {k} | " + " | ".join(f"{d['best_on_train']} {_f(d['best_test_auc'])}" for d in regs[k]["folds"]) + " |")
    L += [""] + [f"- {x}" for x in heldout_findings(h)] + [""]
    return L


def heldout_findings(h: dict) -> list[str]:
    regs, band, preds, crit_name = h["regimes"], h["band"], h["predictors"], h["criterion"]
    if not band:
        return []
    col = lambda p: [regs[k]["auc"][p]["auc"] for k in band]                       # noqa: E731
    by_mu = {}
    for k in band:
        by_mu.setdefault(k.split("_")[0], []).append(k)
    wins = {p: sum(h["best_fixed"][k] == p for k in band) for p in FIXED if p in preds}
    best_wins = {p: sum(h["best"][k] == p for k in band) for p in preds}
    ceil_in = [regs[k]["pose_ceiling"] for k in band]
    ceil_loo = [regs[k].get("pose_ceiling_loo") for k in band]
    agree = [regs[k].get("pose_agreement") for k in band]
    out = [f"In the {len(band)} band regimes, held out: " + "; ".join(
               f"{p} {_span(col(p))}" for p in ("phys_model", "hold_model", "torque_ratio", "lever", "swing",
                                               "torque_margin", "area_cloud") if p in preds) + ".",
           f"Goal (AUC >= 0.9 held out in every band regime), for the proposed criterion {crit_name}: "
           f"**{'met' if len(h['goal_regimes']) == len(band) else 'not met'}**; it reaches 0.9 in "
           f"{len(h['goal_regimes'])} of {len(band)} ({', '.join(h['goal_regimes']) or 'none'}). The best of all "
           f"{len(preds)} held-out scores per regime (a choice made on every object, so slightly optimistic) reaches it "
           f"in {len(h['best_goal_regimes'])} of {len(band)}; best per regime: "
           + ", ".join(f"{p} {n}" for p, n in best_wins.items() if n) + ".",
           "Best fixed predictor per band regime: " + ", ".join(f"{p} {n}" for p, n in wins.items() if n) + "."]
    if all(v is not None for v in ceil_loo):
        split = 1 - float(np.median(agree))
        out.append(f"The pose ceiling is {_span(ceil_in)} in sample, but a trial's own outcome is in that score: scored "
                   f"by its pose's other trials only it is {_span(ceil_loo)} (a rate from two trials, so somewhat below "
                   f"what the exact rate would give), and only {_span(agree)} of poses have all their trials agree: the "
                   f"hand-pose error splits about one pose in {round(1 / split) if split > 0 else 'none'}, which no "
                   "predictor of the nominal pose can know.")
    for mu, ks in sorted(by_mu.items()):
        t = [regs[k]["auc"][crit_name]["auc"] for k in ks]
        lv = [regs[k]["auc"]["lever"]["auc"] for k in ks]
        sl = [regs[k]["by_failure"]["slipped"]["torque_margin"] for k in ks]
        dr = [regs[k]["by_failure"]["dropped"]["torque_margin"] for k in ks]
        ns = sum(regs[k]["by_failure"]["slipped"]["count"] for k in ks)
        nd = sum(regs[k]["by_failure"]["dropped"]["count"] for k in ks)
        out.append(f"Friction {mu[2:]} ({len(ks)} band regimes): {crit_name} {_span(t)}, lever {_span(lv)}; the torque "
                   f"margin separates lifted from dropped at {_span(dr)} ({nd} dropped) but from slipped at {_span(sl)} "
                   f"({ns} slipped).")
    out += where_each_fails(h)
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
    out.append(f"Pooling is not the limit: the torque margin's mean AUC within one object is {_span(po)}, against "
               f"{_span(col('torque_margin'))} pooled over objects.")
    return out


def where_each_fails(h: dict) -> list[str]:
    """One line per criterion: its AUC against each failure kind, its weakest friction and object."""
    regs, band = h["regimes"], h["band"]
    out = []
    for p in ("area_cloud", "torque_margin", "lever", "swing", "hold_model", "phys_model"):
        if p not in h["predictors"]:
            continue
        kinds = []
        for f in FAILURES:
            v = [regs[k]["by_failure"][f][p] for k in band]
            n = sum(regs[k]["by_failure"][f]["count"] for k in band)
            v = [x for x in v if x is not None]
            if v:
                kinds.append(f"{f} {np.median(v):.2f} ({n})")
        mus = {}
        for k in band:
            mus.setdefault(k.split("_")[0][2:], []).append(regs[k]["auc"][p]["auc"])
        mu, vals = min(mus.items(), key=lambda kv: np.median(kv[1]))
        worst = [(k, regs[k]["worst_object"][p]) for k in band if regs[k]["worst_object"][p]]
        line = (f"Where {p} fails: against each failure kind (median AUC over the band, trials) "
                + ", ".join(kinds) + f"; weakest at friction {mu} (median {np.median(vals):.2f})")
        if worst:
            k, (o, auc, n) = min(worst, key=lambda t: t[1][1])
            line += f"; within one object worst on {o} ({k}: AUC {auc:.2f}, n = {n})"
        out.append(line + ".")
    return out
