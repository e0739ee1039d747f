"""Contact geometry at the pose the hand reached (issue 10): per trial, the planned pose composed
with that trial's recorded hand-pose error (study.trial_poses, seeded), with the pads closed onto
the object's TRUE surface there. This is the contact the physics sees, so it is fair for a contact
criterion (which judges the contact that is made); a planner, which knows only the nominal pose,
cannot compute it. The report keeps the two apart: every predictor is named `..._planned` (the
nominal pose) or `..._reached` (this module).

Per trial, regime-free (SI):
- `area_cloud`: the paper's criterion (planner/contact.py on the noisy cloud) with the pads where
  they stop on the true surface (centre and width re-fitted to the closed pads);
- `area_mesh`: the same on the true mesh, noise-free (study.closed_patches);
- `radius_sum`: r0 + r1, the two patches' mean cell distance from their centroids;
- `lever`, `swing`, `com_distance`: gravity's lever about the closing axis, the turn until the
  centre of mass hangs below it, the centre of mass's distance from the axis (study.py);
- `wedge`, `skew`, `span`, `couple`, `tilt`: study.pose_features at the reached pose;
- `radius_tight`: r0 + r1 of the patches touched within `ReachedConfig.tight_tolerance` only: a
  rigid plate tilted on a face meets it along its first edge, which the planner's 2.5 mm tolerance
  (its position noise) smears into a partial patch.
"""
from __future__ import annotations

import gzip
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from opgrasp.errors import OpgraspError

REACHED_FILE = "study_reached.json.gz"      # one row per (object, pose, trial), columnar
FEATURES = ("area_cloud", "area_mesh", "radius_sum", "radius_tight", "lever", "swing", "com_distance", "wedge",
            "skew", "span", "couple", "tilt")
KEYS = ("object", "pose", "trial")


@dataclass(frozen=True)
class ReachedConfig:
    """The one number of this module that the planner's config does not already fix."""

    tight_tolerance: float = 0.0005   # m: surface within this of a closed pad counts as touching for
    # `radius_tight`; a fifth of the planner's 2.5 mm, about the soft-contact penetration of MuJoCo's
    # default solref at 20 N on a pad (sub-millimetre), so a tilted pad keeps only its touching edge


def closed_pads(pose, points, gripper) -> tuple[np.ndarray, float] | None:
    """The pose re-centred along its closing axis midway between where the two pads stop on
    `points` (each slides in until it meets the outermost point in its footprint), and the pads'
    separation there; None when a pad meets nothing."""
    local = (points - pose[:3, 3]) @ pose[:3, :3]
    foot = (np.abs(local[:, 1]) <= gripper.finger_width / 2) & (np.abs(local[:, 2]) <= gripper.finger_length / 2)
    planes = []
    for side in (-1.0, 1.0):
        face = foot & (side * local[:, 0] > 0)
        if not face.any():
            return None
        planes.append(float((side * local[face, 0]).max()))
    out = pose.copy()
    out[:3, 3] = pose[:3, 3] + pose[:3, 0] * (planes[1] - planes[0]) / 2
    return out, planes[0] + planes[1]


def trial_features(o: dict, cfg, rcfg: ReachedConfig = ReachedConfig()) -> dict:
    """Columnar FEATURES (and KEYS) of every trial of one study object (study.object_poses's dict,
    which carries the noisy cloud, the true surface and the planner config)."""
    from scipy.spatial import cKDTree

    from opgrasp.experiments import study
    from opgrasp.planner.contact import pad_contact_areas
    gr, conf, com = o["gripper"], o["config"], o["obj"].center_of_mass
    true, cloud = o["true"], o["cloud"]
    tree = cKDTree(cloud.points)
    poses = study.trial_poses(o, cfg)
    rows = {k: [] for k in KEYS + FEATURES}
    for j, pose in enumerate(poses):
        rows["object"].append(o["object"])
        rows["pose"].append(j // cfg.trials_per_pose)
        rows["trial"].append(j % cfg.trials_per_pose)
        patches, areas = study.closed_patches(pose, true.points, true.normals, gr, conf.contact_tolerance,
                                              conf.contact_cell)
        tight, _ = study.closed_patches(pose, true.points, true.normals, gr, rcfg.tight_tolerance, conf.contact_cell)
        closed = closed_pads(pose, true.points, gr)
        if closed is None:
            rows["area_cloud"].append(0.0)
        else:
            c, width = closed
            x, z = c[None, :3, 0], c[None, :3, 2]
            a = pad_contact_areas(c[None, :3, 3], x, np.array([width]), z, np.cross(x, z), np.zeros(1), cloud.points,
                                  cloud.normals, tree, gr, conf)
            rows["area_cloud"].append(float(a[0, 0].min() / gr.pad_area))
        rows["area_mesh"].append(float(areas.min() / gr.pad_area))
        rows["radius_sum"].append(float(sum(study.patch_radius(p) for p in patches)))
        rows["radius_tight"].append(float(sum(study.patch_radius(p) for p in tight)))
        rows["lever"].append(study.gravity_lever(pose, com))
        rows["swing"].append(study.swing_angle(pose, com))
        rows["com_distance"].append(study.com_distance(pose, com))
        geo = study.pose_features(pose, true.points, true.normals, gr, conf.contact_tolerance, com)
        for k in ("wedge", "skew", "span", "couple", "tilt"):
            rows[k].append(geo[k])
    return rows


def reached_table(objects: list[dict], cfg, rcfg: ReachedConfig = ReachedConfig()) -> dict:
    """FEATURES of every trial of every object, columnar."""
    out = {k: [] for k in KEYS + FEATURES}
    for o in objects:
        for k, v in trial_features(o, cfg, rcfg).items():
            out[k].extend(v)
    return out


def expand(reached: dict, cols: dict) -> dict:
    """The reached features aligned to the trial table's rows (one per trial and regime)."""
    index = {key: i for i, key in enumerate(zip(*(reached[k] for k in KEYS)))}
    try:
        rows = np.array([index[key] for key in zip(*(cols[k] for k in KEYS))])
    except KeyError as exc:
        raise OpgraspError(f"the reached-pose file has no trial {exc.args[0]}; delete {REACHED_FILE} and reanalyse") \
            from None
    return {k: np.asarray(reached[k], float)[rows] for k in FEATURES}


def write(path: Path, reached: dict) -> None:
    """Gzipped JSON with no timestamp in its header, so the bytes depend only on the rows."""
    with open(path, "wb") as raw, gzip.GzipFile(fileobj=raw, mode="wb", mtime=0) as f:
        f.write(json.dumps(reached, separators=(",", ":")).encode())


def read(path: Path) -> dict:
    with gzip.open(path, "rt") as f:
        return json.load(f)


def check_replanned(objects: list[dict], cols: dict) -> None:
    """Refuse re-planned poses (study.plan_objects) whose nominal geometry is not the recorded run's:
    the reached poses are the re-planned poses composed with the seeded errors, so they are the
    simulated ones only if the planned poses are."""
    recorded = {}
    for o, p, a, lv in zip(cols["object"], cols["pose"], cols["area_mesh"], cols["lever"]):
        recorded[o, p] = (a, lv)
    for o in objects:
        for i, (a, lv) in enumerate(zip(o["area_mesh"], o["lever"])):
            rec = recorded.get((o["object"], i))
            if rec is None or abs(rec[0] - a) > 1e-9 or abs(rec[1] - lv) > 1e-9:
                raise OpgraspError(f"re-planned pose {i} of {o['object']} differs from the recorded run; "
                                   "rerun `opgrasp study`")
    if {k[0] for k in recorded} != {o["object"] for o in objects}:
        raise OpgraspError("re-planned objects differ from the recorded run; rerun `opgrasp study`")


# ---------------------------------------------------------------- planned pose against reached pose

PAIRS = (("area_cloud", "area_cloud_reached"), ("area_mesh", "area_mesh_reached"), ("lever", "lever_reached"),
         ("hold_ratio", "hold_ratio_reached"), ("phys_model", "reached_model"))
REACHED_MODEL = ("lever_reached", "hold_ratio_reached", "swing_reached", "wedge_reached", "skew_reached")
# phys_model's columns (experiments/heldout.py) at the reached pose: the form fixed before the
# reached features existed, so nothing about it was chosen on the trials it scores


SQUEEZE_MODEL = REACHED_MODEL + ("contacts_squeeze", "turn_squeeze")
# reached_model plus what MuJoCo's contact is at the end of the squeeze (experiments/squeeze.py):
# log(1 + the fewer contact points of the two pads) and minus the turn while closing; form fixed a priori


def squeeze_columns(squeeze: dict | None, cols: dict) -> dict:
    """experiments/squeeze.py's rows aligned to the trial table (NaN for trials it did not re-run)."""
    if not squeeze:
        return {}
    index = {k: i for i, k in enumerate(zip(*(squeeze[c] for c in ("object", "pose", "trial", "regime"))))}
    rows = np.array([index.get(k, -1) for k in zip(*(cols[c] for c in ("object", "pose", "trial", "regime")))])
    have = rows >= 0
    pick = lambda v: np.where(have, np.asarray(v, float)[np.maximum(rows, 0)], np.nan)   # noqa: E731
    return {"contacts_squeeze": np.log1p(pick(squeeze["contacts"])), "turn_squeeze": -pick(squeeze["turn"])}


def reached_predictors(cols: dict, feats: dict, masses: dict, regimes: dict) -> dict:
    """Per trial row, higher is better: the reached pose's area, lever, hold ratio (with the
    regime's mu, F and mass, as heldout.predictor_table at the planned pose), swing, wedge, skew."""
    from opgrasp.experiments import criterion as crit
    from opgrasp.experiments.heldout import RATIO_FLOOR
    reg = np.asarray(cols["regime"])
    mu = np.array([regimes[k]["friction"] for k in reg])
    force = np.array([regimes[k]["grip_force"] for k in reg])
    mass = np.array([masses[o] * regimes[k]["mass_scale"] for o, k in zip(cols["object"], reg)])
    torque = np.log(np.maximum(crit.torque_ratio(mu, force, feats["radius_sum"], mass, feats["lever"]), RATIO_FLOOR))
    return {"area_cloud_reached": feats["area_cloud"], "area_mesh_reached": feats["area_mesh"],
            "lever_reached": -feats["lever"], "hold_ratio_reached": np.minimum(torque, np.log(crit.pull_ratio(mu, force, mass))),
            "swing_reached": -feats["swing"], "wedge_reached": -feats["wedge"], "skew_reached": -feats["skew"]}


def within_pose_auc(score, ok, pose_keys) -> tuple[float | None, int]:
    """ROC AUC over the pairs (lifted, failed) of one pose only, and the number of such pairs: what
    a score knows about the hand-pose error that splits a pose (0.5 for any score of the nominal pose)."""
    score, ok, pose_keys = np.asarray(score, float), np.asarray(ok, bool), np.asarray(pose_keys)
    wins, pairs = 0.0, 0
    for key in np.unique(pose_keys):
        m = (pose_keys == key) & ~np.isnan(score)
        a, b = score[m][ok[m]], score[m][~ok[m]]
        wins += float((a[:, None] > b[None]).sum() + 0.5 * (a[:, None] == b[None]).sum())
        pairs += a.size * b.size
    return (wins / pairs if pairs else None), pairs


def analyse_reached(cols: dict, feats: dict, report: dict, cfg, band: list, squeeze: dict | None = None) -> dict:
    """Per band regime: held-out AUC (object-level bootstrap interval) of each predictor at the
    planned and at the reached pose, the models leave-one-object-out and across the two folds, and
    each score's within-pose AUC; `squeeze` (experiments/squeeze.py's rows) adds squeeze_model
    where every trial of the regime was re-run."""
    from opgrasp.experiments import criterion as crit
    from opgrasp.experiments import heldout as ho
    masses = {k: v["mass_kg"] for k, v in report["objects"].items()}
    regimes = {r["name"]: r for r in cfg.regimes()}
    table = {**ho.predictor_table(cols, masses, regimes), "area_mesh": np.asarray(cols["area_mesh"], float),
             **reached_predictors(cols, feats, masses, regimes), **squeeze_columns(squeeze, cols)}
    columns = {"phys_model": ho.MODELS["phys_model"], "reached_model": REACHED_MODEL}
    if squeeze:
        columns["squeeze_model"] = SQUEEZE_MODEL
    outcome, reg, objects = np.asarray(cols["outcome"]), np.asarray(cols["regime"]), np.asarray(cols["object"])
    pose_key = np.char.add(np.char.add(objects.astype(str), "|"), np.asarray(cols["pose"]).astype(str))
    ok_all, reached = outcome == "lifted", ~np.isin(outcome, ("collision", "unstable"))
    rng = np.random.default_rng(cfg.seed)
    out = {}
    for name in band:
        m = (reg == name) & reached
        ok, groups = ok_all[m], objects[m]
        scores = {p: table[p][m] for pair in PAIRS for p in pair if p in table}
        folds = {}
        for model, c in columns.items():
            x = np.column_stack([table[k][m] for k in c])
            if np.isnan(x).any():                 # squeeze states not recorded for this regime
                continue
            scores[model] = crit.leave_one_group_out(x, ok, groups, ho._fit, ho._predict)
            folds[model] = []
            for train, test in ((report["folds"][0], report["folds"][1]), (report["folds"][1], report["folds"][0])):
                tr, te = np.isin(groups, train), np.isin(groups, test)
                fitted = ho._fit(x[tr], ok[tr]) if ok[tr].any() and not ok[tr].all() else None
                folds[model].append(crit.roc_auc(ho._predict(fitted, x[te]), ok[te]) if fitted else None)
        out[name] = {"n": int(m.sum()), "success_rate": float(ok.mean()),
                     "auc": {p: ho._auc_ci(s, ok, groups, cfg, rng) for p, s in scores.items()},
                     "within_pose": {p: within_pose_auc(s, ok, pose_key[m])[0] for p, s in scores.items()},
                     "split_pairs": within_pose_auc(scores["area_mesh_reached"], ok, pose_key[m])[1],
                     "folds": folds}
    goal = [k for k in band if (out[k]["auc"]["reached_model"]["auc"] or 0) >= 0.9]
    sq = [k for k in band if "squeeze_model" in out[k]["auc"]]
    return {"pairs": [list(p) for p in PAIRS], "model_columns": {k: list(v) for k, v in columns.items()},
            "regimes": out, "band": list(band), "goal_regimes": goal, "squeeze_regimes": sq,
            "squeeze_goal_regimes": [k for k in sq if (out[k]["auc"]["squeeze_model"]["auc"] or 0) >= 0.9]}


def _f(v):
    return "n/a" if v is None else f"{v:.2f}"


def _span(vals):
    vals = [v for v in vals if v is not None]
    return f"{min(vals):.2f}-{max(vals):.2f} (median {np.median(vals):.2f})" if vals else "n/a"


def render_reached(a: dict | None, pose_ceiling: dict | None = None) -> list[str]:
    """Markdown of the planned-against-reached section (numbers only from `a`); `pose_ceiling`:
    {regime: leave-one-trial-out pose ceiling} from experiments/heldout.py."""
    if not a or not a["band"]:
        return []
    regs, band = a["regimes"], a["band"]
    order = sorted(band, key=lambda k: regs[k]["success_rate"])
    ci = lambda e: f"{_f(e['auc'])} [{_f(e['low'])}-{_f(e['high'])}]"                    # noqa: E731
    L = ["## The criterion at the pose the hand reached (experiments/reached.py)", "",
         "Every predictor twice: at the **planned** pose (what a planner knows; the columns of the sections above) and "
         "at the **reached** pose, the planned pose composed with the trial's own seeded hand-pose error, with both "
         "pads closed onto the true surface there (the contact the simulation makes; a planner cannot know it). "
         "`reached_model` is `phys_model`'s logistic, the same five columns (" + ", ".join(a["model_columns"]["reached_model"])
         + ") computed at the reached pose, fitted per regime and scored leave-one-object-out; its form was fixed before "
         "the reached features existed. `squeeze_model` adds what MuJoCo's contact is when the squeeze ends (experiments/"
         "squeeze.py re-ran the band's trials): log(1 + the fewer contact points of the two pads) and the object's turn "
         "while the pads closed; known before the lift, but only to a simulation or a sensor. Object-level bootstrap 95 % intervals. 'within pose': the AUC over pairs of "
         "trials of one pose (one lifted, one failed), what a score knows of the hand-pose error (0.50 for any planned-"
         "pose score).", "",
         "| regime | n | success | area_cloud: planned / reached | area_mesh: planned / reached | hold_ratio: planned / "
         "reached | phys_model (planned) | reached_model | squeeze_model | folds A->B, B->A: phys_model / reached_model / "
         "squeeze_model | within pose (split pairs): area_mesh_reached / reached_model / squeeze_model | pose ceiling "
         "(other trials) |",
         "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for k in order:
        e = regs[k]
        u = e["auc"]
        fo = e["folds"]
        sq = "squeeze_model" in u
        L.append(f"| {k} | {e['n']} | {_f(e['success_rate'])} | {ci(u['area_cloud'])} / {ci(u['area_cloud_reached'])} | "
                 f"{ci(u['area_mesh'])} / {ci(u['area_mesh_reached'])} | {_f(u['hold_ratio']['auc'])} / "
                 f"{_f(u['hold_ratio_reached']['auc'])} | {ci(u['phys_model'])} | {ci(u['reached_model'])} | "
                 f"{ci(u['squeeze_model']) if sq else 'n/a'} | "
                 + " / ".join(", ".join(_f(v) for v in fo[p]) for p in fo) + f" | ({e['split_pairs']}) "
                 + " / ".join(_f(e["within_pose"].get(p)) for p in ("area_mesh_reached", "reached_model", "squeeze_model"))
                 + f" | {_f((pose_ceiling or {}).get(k))} |")
    L += [""] + [f"- {x}" for x in reached_findings(a, pose_ceiling)] + [""]
    return L


def reached_findings(a: dict, pose_ceiling: dict | None = None) -> list[str]:
    regs, band = a["regimes"], a["band"]
    col = lambda p: [regs[k]["auc"][p]["auc"] for k in band]                               # noqa: E731
    wp = lambda p: [regs[k]["within_pose"][p] for k in band]                               # noqa: E731
    fold = lambda p: [v for k in band for v in regs[k]["folds"][p]]                        # noqa: E731
    n = len(band)
    goal_pl = [k for k in band if (regs[k]["auc"]["phys_model"]["auc"] or 0) >= 0.9]
    shift = float(np.median([r - p for r, p in zip(col("reached_model"), col("phys_model")) if r is not None and p is not None]))
    out = [f"The paper's criterion, contact area on the cloud: {_span(col('area_cloud'))} at the planned pose, "
           f"{_span(col('area_cloud_reached'))} at the reached pose; on the true mesh {_span(col('area_mesh'))} planned, "
           f"{_span(col('area_mesh_reached'))} reached. Knowing the contact that is made does not make area a good "
           "criterion here." if max(col("area_cloud_reached")) < 0.9 else
           f"The paper's criterion, contact area on the cloud: {_span(col('area_cloud'))} planned, "
           f"{_span(col('area_cloud_reached'))} reached.",
           f"phys_model at the planned pose {_span(col('phys_model'))}, >= 0.9 in {len(goal_pl)} of {n}; reached_model "
           f"{_span(col('reached_model'))}, >= 0.9 in {len(a['goal_regimes'])} of {n} "
           f"({', '.join(a['goal_regimes']) or 'none'}). Goal (AUC >= 0.9 held out in every band regime) with the "
           f"reached pose: **{'met' if len(a['goal_regimes']) == n else 'not met'}**.",
           f"Across the two object folds (fitted on one, scored on the other; {2 * n} scores): phys_model "
           f"{_span(fold('phys_model'))}, reached_model {_span(fold('reached_model'))}.",
           f"Within a pose the reached geometry does see the hand-pose error: over the "
           f"{sum(regs[k]['split_pairs'] for k in band)} split pairs, area_mesh_reached {_span(wp('area_mesh_reached'))}, "
           f"hold_ratio_reached {_span(wp('hold_ratio_reached'))}, reached_model {_span(wp('reached_model'))} (planned-pose "
           "scores: 0.50)" + (". But those pairs are few against the pairs across poses and objects, so the pooled AUC "
                              f"moves by {shift:+.2f} (median): what limits the criterion is ranking the poses of objects "
                              "it never saw, not the error within a pose." if abs(shift) < 0.02 else
                              f"; the pooled AUC moves by {shift:+.2f} (median).")]
    sq = a.get("squeeze_regimes") or []
    if sq:
        out.append(f"With MuJoCo's contact at the end of the squeeze (squeeze_model, {len(sq)} regimes): "
                   f"{_span([regs[k]['auc']['squeeze_model']['auc'] for k in sq])}, >= 0.9 in "
                   f"{len(a['squeeze_goal_regimes'])} of {len(sq)} ({', '.join(a['squeeze_goal_regimes']) or 'none'}); "
                   f"across the folds {_span([v for k in sq for v in regs[k]['folds']['squeeze_model']])}; within a pose "
                   f"{_span([regs[k]['within_pose']['squeeze_model'] for k in sq])}. Goal with it: "
                   f"**{'met' if len(a['squeeze_goal_regimes']) == n else 'not met'}**.")
    if pose_ceiling:
        out.append(f"For scale, the pose ceiling (each trial scored by its pose's other trials) is "
                   f"{_span([pose_ceiling.get(k) for k in band])}; reached_model stays below it in "
                   f"{sum((regs[k]['auc']['reached_model']['auc'] or 0) < (pose_ceiling.get(k) or 0) for k in band)} of {n}.")
    return out
