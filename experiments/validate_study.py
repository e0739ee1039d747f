"""Why do validated grasps fail the evaluation trial? Per object: the planner's first K candidates
(batch settings, seed 0), each run once unperturbed (the evaluation trial of `opgrasp batch`) and
under N seeded perturbations (sim/validate.py's draws), every outcome kept, so ordering rules can be
compared offline on the same trials (`--analyse`).

Run: python -m opgrasp.experiments.validate_study OBJECTS -o OUT.json [-k 60] [-n 16] [--limit M]
     python -m opgrasp.experiments.validate_study --analyse OUT.json [OUT2.json ...]
"""
from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np


def study_object(name, obj, settings, k_max: int, n: int) -> dict:
    from opgrasp.batch import planner_config
    from opgrasp.planner.config import SamplingConfig
    from opgrasp.planner.gripper import load_gripper
    from opgrasp.planner.pipeline import plan
    from opgrasp.sim import resolve
    from opgrasp.sim.batch import perturbed_outcomes
    from opgrasp.sim.rollout import build_rollout_scene, run_trials
    from opgrasp.sim.validate import ValidationConfig

    gripper = load_gripper(settings["gripper"])
    seed = settings["seed"]
    sampling = SamplingConfig(**{**settings["sampling"], "points_count": settings["sampling"]["points_count"]
                                 or obj.points_count or SamplingConfig().points_count})
    config = planner_config("paper", seed=seed, support=settings["support"])
    t0 = time.perf_counter()
    try:
        grasps = plan(obj, gripper=gripper, config=config, sampling=sampling, seed=seed).grasps
    except Exception as exc:   # noqa: BLE001
        return {"name": name, "error": str(exc), "candidates": 0}
    k = min(k_max, len(grasps))
    row = {"name": name, "candidates": len(grasps), "k": k, "scores": np.round(grasps.scores[:k], 6).tolist()}
    if k == 0:
        return row
    physics = resolve(None, gripper)
    scene = build_rollout_scene(obj, gripper, physics, "table")
    head = grasps.subset(np.arange(k))
    row["nominal"] = [r["outcome"] for r in run_trials(scene, np.asarray(head.poses, float), openings=head.openings)]
    # all n perturbed (nominal off): the unperturbed trial is recorded above, on its own
    row["perturbed"] = perturbed_outcomes(scene, head, ValidationConfig(trials=n, seed=seed, nominal="off")).tolist()
    row["seconds"] = round(time.perf_counter() - t0, 2)
    return row


def run(spec: str, out: Path, k_max: int, n: int, limit: int | None, only=None) -> None:
    from opgrasp.batch import _load, batch_settings, resolve_objects
    settings = batch_settings(top=10)
    refs = [r for r in resolve_objects(spec) if not only or r[0] in only.split(",")][:limit]
    done = json.loads(out.read_text())["objects"] if out.exists() else {}
    for name, ref in refs:
        if name in done:
            continue
        done[name] = study_object(name, _load(ref, None), settings, k_max, n)
        print(name, done[name].get("candidates"), done[name].get("seconds"), os.getloadavg()[0], flush=True)
        out.write_text(json.dumps({"k_max": k_max, "n": n, "spec": spec, "objects": done}))


def batch_offline(folder: Path) -> dict:
    """From a validated batch folder (nominal gate): the batch's own top-1/top-10, and offline on
    its validated grasps (the unperturbed trial 0 standing in for the evaluation trial) the
    planner's order and the perturbed-only order (trials 1..N-1, same validated set); plus how
    often the rollout trial 0 and the batch's step-engine evaluation agree."""
    summary = json.loads((folder / "summary.json").read_text())
    rows = {r["name"]: r for r in summary["objects"]}
    est = {"planner": [], "perturbed_only": []}
    agree = [0, 0]
    for name, row in rows.items():
        gpath = folder / f"{name}.grasps.json"
        if not gpath.exists() or not row.get("candidates"):
            for v in est.values():
                v.append(None)
            continue
        grasps = json.loads(gpath.read_text())["grasps"]
        res = json.loads((folder / f"{name}.results.json").read_text())["trials"]
        val = [g for g in grasps if "unperturbed_outcome" in g]
        for t in res:
            g = grasps[t["index"]]
            if "unperturbed_outcome" in g:
                agree[0] += g["unperturbed_outcome"] == t["outcome"]
                agree[1] += 1
        nom = np.array([g["unperturbed_outcome"] == "lifted" for g in val])
        rank = np.array([g["planned_rank"] for g in val])
        pert = np.array([g["outcomes"].get("lifted", 0) for g in val]) - nom
        score = np.array([g["score"] for g in val])
        planner = nom[np.argsort(rank)][:10]
        off = nom[np.lexsort((rank, -score, -pert))][:10]
        est["planner"].append((bool(planner[0]), float(planner.mean())))
        est["perturbed_only"].append((bool(off[0]), float(off.mean())))
    out = {"objects": len(rows), "covered": sum(1 for r in rows.values() if r.get("candidates")),
           "batch_top1": float(np.mean([bool(r.get("top1")) for r in rows.values()])),
           "batch_top10_covered": float(np.mean([r["top10"] for r in rows.values() if r.get("candidates")])),
           "rollout_trial0_vs_evaluation_agree": agree,
           "validated_mean": float(np.mean([r.get("validated", 0) for r in rows.values() if r.get("candidates")])),
           "validate_trials_mean": float(np.mean([r.get("validate_trials", 0) for r in rows.values()
                                                  if r.get("candidates")])),
           "validate_seconds_sum": float(sum(r.get("validate_seconds", 0) for r in rows.values()))}
    for label, v in est.items():
        got = [x for x in v if x is not None]
        out[f"offline_{label}_top1"] = sum(x[0] for x in got) / len(rows)
        out[f"offline_{label}_top10_covered"] = float(np.mean([x[1] for x in got]))
    out["top1_covered"] = out["batch_top1"] * len(rows) / max(out["covered"], 1)
    return out


def main(argv=None) -> None:
    p = argparse.ArgumentParser()
    p.add_argument("objects", nargs="?")
    p.add_argument("-o", "--out", type=Path)
    p.add_argument("-k", type=int, default=60)
    p.add_argument("-n", type=int, default=16)
    p.add_argument("--limit", type=int)
    p.add_argument("--only", help="comma-separated names")
    p.add_argument("--analyse", nargs="+", type=Path)
    p.add_argument("--batch", type=Path, help="a validated batch folder: its numbers and the offline ones")
    args = p.parse_args(argv)
    if args.batch:
        return print(json.dumps(batch_offline(args.batch), indent=1))
    if args.analyse:
        return analyse(args.analyse)
    run(args.objects, args.out, args.k, args.n, args.limit, args.only)



# ----------------------------------------------------------------------------- offline analysis
def wilson_lower(s, n, z=1.0):
    """Wilson score interval's lower bound of a success share s/n (Wilson 1927)."""
    n = np.maximum(n, 1)
    p = s / n
    centre = p + z * z / (2 * n)
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return (centre - half) / (1 + z * z / n)


def order_rule(scores, lifted, rule, nominal=None):
    """The evaluated order of one object under a rule; lifted (K, N) bool of perturbed trials."""
    kind, k, n, bar, cap, extra = (rule.get(x) for x in ("kind", "k", "n", "bar", "cap", "extra"))
    total = len(scores)
    if kind == "planner":
        return np.arange(total), 0
    validated = min(k, total)
    s = lifted[:, :n].sum(axis=1).astype(float)
    nt = np.full(lifted.shape[0], n, float)
    if cap:        # adaptive: further chunks of k until 10 reach the bar
        while validated < min(cap, total, lifted.shape[0]) and (s[:validated] / n >= bar).sum() < 10:
            validated = min(validated + k, cap, total, lifted.shape[0])
    validated = min(validated, lifted.shape[0])
    cost = validated * n
    if extra:      # more trials for the ambiguous ones
        amb = np.flatnonzero((s[:validated] > 0) & (s[:validated] < n))
        nt[amb] = lifted.shape[1]
        s[amb] = lifted[amb].sum(axis=1)
        cost += len(amb) * (lifted.shape[1] - n)
    idx = np.arange(validated)
    if rule.get("nominal"):      # the unperturbed trial counted as one more (1) or required (gate)
        nom = np.asarray(nominal[:validated], float)
        cost += validated
        if rule["nominal"] == "count":
            s, nt = s.copy(), nt.copy()
            s[:validated] += nom
            nt[:validated] += 1
    p = s[:validated] / nt[:validated]
    if rule.get("nominal") == "gate":
        p = p - 2 * (1 - np.asarray(nominal[:validated], float))
    if rule.get("order") == "wilson":
        key = wilson_lower(s[:validated], nt[:validated], rule.get("z", 1.0))
    elif rule.get("order") == "pass":   # planner order among those at the bar, then by success
        key = np.where(p >= bar, 2.0, p)
    else:
        key = p
    head = idx[np.lexsort((idx, -np.asarray(scores[:validated]), -key))]
    return np.concatenate([head, np.arange(validated, total)]), cost


def evaluate(objects, rule):
    top1, top10, cost, fails1 = [], [], [], []
    for name, o in objects.items():
        if not o.get("k"):
            top1.append(0)
            continue
        nom = np.array([x == "lifted" for x in o["nominal"]])
        lifted = np.array(o["perturbed"]) == "lifted"
        order, c = order_rule(np.array(o["scores"]), lifted, rule, nom)
        order = order[order < len(nom)][:10]       # the study's K bounds what can be evaluated
        top1.append(int(nom[order[0]]))
        top10.append(nom[order].mean())
        cost.append(c)
        if not nom[order[0]]:
            fails1.append(name)
    return {"top1": float(np.mean(top1)), "top1_covered": float(np.mean([t for t, (n, o) in zip(top1, objects.items()) if o.get("k")])),
            "top10": float(np.mean(top10)), "trials_mean": float(np.mean(cost)), "fails1": fails1}


def analyse(paths) -> None:
    for path in paths:
        objects = json.loads(Path(path).read_text())["objects"]
        print(f"== {path}: {len(objects)} objects")
        # calibration: P(nominal lifted | perturbed successes of 16)
        rows = []
        for o in objects.values():
            if o.get("k"):
                nom = np.array([x == "lifted" for x in o["nominal"]])
                s = (np.array(o["perturbed"]) == "lifted").sum(axis=1)
                rows += list(zip(s.tolist(), nom.tolist()))
        rows = np.array(rows)
        n = json.loads(Path(path).read_text())["n"]
        for v in range(n + 1):
            sel = rows[rows[:, 0] == v]
            if len(sel):
                print(f"  perturbed {v:2d}/{n}: {len(sel):4d} grasps, nominal lifted {sel[:, 1].mean():.2f}")
        rules = {"planner": dict(kind="planner")}
        for n_ in (8, 16):
            for k in (20, 40, 60):
                rules[f"mean K{k} N{n_}"] = dict(kind="v", k=k, n=n_)
            rules[f"wilson K20 N{n_}"] = dict(kind="v", k=20, n=n_, order="wilson")
            rules[f"pass.875 K20 N{n_}"] = dict(kind="v", k=20, n=n_, order="pass", bar=0.875)
            rules[f"pass1 K20 N{n_}"] = dict(kind="v", k=20, n=n_, order="pass", bar=1.0)
            for bar in (0.75, 0.875, 1.0):
                for order in ("mean", "wilson", "pass"):
                    rules[f"adapt{bar} cap60 {order} K20 N{n_}"] = dict(kind="v", k=20, n=n_, bar=bar, cap=60, order=order)
        rules["mean K20 N8 +8amb"] = dict(kind="v", k=20, n=8, extra=True)
        rules["wilson K20 N8 +8amb"] = dict(kind="v", k=20, n=8, extra=True, order="wilson")
        rules["adapt1 cap60 wilson K20 N8 +8amb"] = dict(kind="v", k=20, n=8, bar=1.0, cap=60, extra=True, order="wilson")
        rules["adapt.875 cap60 wilson K20 N8 +8amb"] = dict(kind="v", k=20, n=8, bar=0.875, cap=60, extra=True, order="wilson")
        for nominal in ("count", "gate"):
            rules[f"{nominal} K20 N8"] = dict(kind="v", k=20, n=8, nominal=nominal)
            rules[f"{nominal} adapt.75 cap60 K20 N8"] = dict(kind="v", k=20, n=8, nominal=nominal, bar=0.75, cap=60)
            rules[f"{nominal} K20 N7+1"] = dict(kind="v", k=20, n=7, nominal=nominal)
            for bar in (0.75, 0.875):
                for cap in (40, 60):
                    rules[f"{nominal} adapt{bar} cap{cap} K20 N7+1"] = dict(kind="v", k=20, n=7, nominal=nominal, bar=bar, cap=cap)
        rules = {k: v for k, v in rules.items() if "pass" not in k and "wilson" not in k or "amb" in k}
        for label, rule in rules.items():
            r = evaluate(objects, rule)
            print(f"  {label:38s} top1 {r['top1']:.3f} ({r['top1_covered']:.3f} covered) top10 {r['top10']:.3f} "
                  f"trials {r['trials_mean']:.0f}  fails {' '.join(r['fails1'])}")


if __name__ == "__main__":
    main()
