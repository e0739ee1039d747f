"""`opgrasp paper`: the paper's four experiments side by side with its numbers, and its contact-area
criterion tested in physics (the paper measured data reduction and candidate counts, never a grasp).

Experiments (paper section 6): box (8,400 points, Table 1), cylinder (10,800 points, Table 2),
box + quadric (fig. 5(1)), stacked cylinders (fig. 5(2)); normal noise up to 10 deg and position
noise up to 5 mm (2 sigma), seeded. The sphere is a control for the criterion study.
"""
from __future__ import annotations

import dataclasses
import json
from collections import Counter
from pathlib import Path

import numpy as np

from opgrasp.errors import OpgraspError
from opgrasp.experiments import criterion as crit
from opgrasp.machine import machine_info
from opgrasp.planner.config import PlannerConfig, SamplingConfig, config_to_dict
from opgrasp.planner.grasps import GraspSet, write_json_atomic
from opgrasp.planner.hough import LABEL_NAMES
from opgrasp.planner.objects import load_builtin
from opgrasp.planner.pipeline import plan
from opgrasp.planner.search import hand_clearance

EXPERIMENTS = ("box", "cylinder", "box-quadric", "stacked-cylinders")
CONTROLS = ("sphere",)
PROTOCOLS = ("table", "float")
AREA_BINS = 8
MIN_RECALL = 0.8       # the criterion's best threshold is the most precise one keeping 80 % recall

# The paper's published numbers (docs/design-notes.md, part 3; the paper's section 6). Timings: Pentium 4, 2.8 GHz.
PAPER = {
    "box": {"points": 8400, "voxels_occupied": 1200, "voxels_pruned": 300, "candidates": 294,
            "seconds": {"hough+voxels": 1.0, "pruning": 0.2, "search": 0.8},
            "table": {"votes": [1698, 186, 889, 2633, 49, 793, 1208], "label": "plane",
                      "sigma": "largest sigma 0.03-0.78 (units not given)"}},
    "cylinder": {"points": 10800,
                 "table": {"votes": [1079, 1635, 1616, 1602, 1619, 1634, 1613], "label": "cylinder",
                           "sigma": "sigma1 2.9-6.9, sigma2 0.7-1.5, sigma3 ~0.22 (units not given)"}},
    "box-quadric": {"candidates": 51, "seconds": {"total": 4.6}, "note": "none on the quadric part"},
    "stacked-cylinders": {"candidates": 42, "seconds": {"total": 2.7}, "note": "none on the lower cylinder"},
}

WHY = {
    "voxels_occupied": "object sizes are not in the paper; ours are chosen to give this order (assets/objects)",
    "voxels_pruned": "depends on the box's proportions and the hand's opening, neither given in the paper",
    "candidates": "we also reject poses whose palm or plates would hit the object (the paper does not check; "
                  "'area-passing' counts poses before that check), and add poses with the hand backed off along "
                  "the approach so the contact sits toward the plate tips",
    "candidates_box-quadric": "sizes are not in the paper; our 7 x 9 x 8 cm box has two face pairs that fit the 10 cm "
                              "hand (7 and 9 cm; the lone box has one), which gives more candidates; as in the "
                              "paper the quadric gets none",
    "candidates_stacked-cylinders": "sizes are not in the paper; only our 5 cm upper cylinder fits the hand, and our "
                                    "clearance check removes the poses whose palm or plates would hit the 13 cm lower "
                                    "one beneath it; as in the paper the lower one gets none",
    "bins": "more bins than faces in the paper come from bin boundaries; our merge step joins split faces, "
            "and our Hough frame puts faces at bin centres",
    "sigma": "our sigmas are in bin widths (45 deg, 45 deg, 30 mm), robust (LMedS); the paper's units are not given",
    "seconds": "a 2026 CPU and vectorised numpy against a 2.8 GHz Pentium 4",
}


def _concat(sets: list[GraspSet]) -> GraspSet:
    return GraspSet(*(np.concatenate([getattr(s, f.name) for s in sets]) for f in dataclasses.fields(GraspSet)))


def _study_sample(job, per_bin: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of searched poses that clear the hand and fit, stratified by contact-area fraction."""
    g = job.grasps
    fits = np.array([r in ("", "area") for r in g.reasons])
    clear = np.zeros(len(g), bool)
    clear[fits] = hand_clearance(g.poses[fits], job.result.voxels.occupied_centers, job.gripper,
                                 job.config.clearance_margin, g.widths[fits]) == 0
    frac = g.contact_area / job.gripper.pad_area
    bins = np.clip((frac * AREA_BINS).astype(int), 0, AREA_BINS - 1)
    picked = []
    for b in range(AREA_BINS):
        pool = np.flatnonzero(clear & (bins == b))
        if len(pool):
            picked.append(np.sort(rng.choice(pool, min(per_bin, len(pool)), replace=False)))
    return np.concatenate(picked) if picked else np.zeros(0, int)


def _com_distance(poses, com) -> np.ndarray:
    """m, distance of the centre of mass from each pose's closing axis."""
    offset = com - poses[:, :3, 3]
    along = np.einsum("ij,ij->i", offset, poses[:, :3, 0])
    return np.sqrt(np.maximum(np.einsum("ij,ij->i", offset, offset) - along ** 2, 0))


def _success_summary(trials: list[dict]) -> dict:
    counts = Counter(t["outcome"] for t in trials)
    n = len(trials)
    top = trials[:10]
    return {"n": n, "success_rate": sum(t["success"] for t in trials) / n if n else None,
            "top10_success_rate": sum(t["success"] for t in top) / len(top) if top else None,
            "outcomes": dict(sorted(counts.items()))}


def _criterion_stats(rows: list[dict], threshold: float) -> dict:
    """Criterion statistics over trials where the hand reached the grasp (collisions set apart:
    contact area speaks to slip, not to reachability; their share is reported)."""
    collided = sum(r["outcome"] == "collision" for r in rows)
    rows = [r for r in rows if r["outcome"] != "collision"]
    if not rows:
        return {"n": 0, "collisions": collided}
    area = np.array([r["area_frac"] for r in rows])
    ok = np.array([r["success"] for r in rows])
    com = np.array([r["com_distance_m"] for r in rows])
    out = {"n": len(rows), "collisions": collided, "success_rate": float(ok.mean()),
           "auc_contact_area": crit.roc_auc(area, ok),
           "auc_com_distance": crit.roc_auc(-com, ok),
           "auc_area_and_com": crit.roc_auc(area * np.exp(-(com / 0.05) ** 2), ok),
           "at_default_threshold": crit.precision_recall(area, ok, threshold),
           "best_threshold": crit.best_precision_threshold(area, ok, MIN_RECALL),
           "bins": crit.binned_success(area, ok, AREA_BINS)}
    return out


def _paper_search(stats: dict) -> int:
    """Candidates the paper's search finds by itself (pads centred on the contact, no back-off)."""
    return int(stats["candidates"] - stats.get("candidates_backed_off", 0))


def paper_cylinder_cloud(seed: int = 0, noise: bool = True):
    """The paper's Table 2 object: the side of the lower cylinder of fig. 5(2), wider than the hand.

    The paper's Table 2 holds 10,798 of its 10,800 points in cylinder bins, so its points are the
    curved side alone (no caps): here the side of our stacked-cylinders' lower part (13 cm across,
    11 cm tall), sampled with the paper's noise.
    """
    import trimesh

    from opgrasp.planner.cloud import sample_cloud
    part = load_builtin("stacked-cylinders").parts[0]
    mesh = trimesh.creation.cylinder(radius=part["radius"], height=part["height"], sections=128)
    side = mesh.submesh([np.flatnonzero(np.abs(mesh.face_normals[:, 2]) < 0.5)], append=True)
    side.apply_translation(part["pos"])
    sampling = SamplingConfig(points_count=PAPER["cylinder"]["points"])
    if not noise:
        sampling = dataclasses.replace(sampling, normal_noise_sigma=0.0, position_noise_sigma=0.0)
    return sample_cloud(side, sampling, seed=seed), part


def voxel_stages(cloud, config, gripper) -> dict:
    """Voxel counts after each stage: occupied -> dense (noise tails dropped) -> coherent (edges
    dropped) -> pruned (an opposing voxel within the opening)."""
    from opgrasp.planner.hough import classify_shapes
    from opgrasp.planner.opposing import find_opposing
    from opgrasp.planner.voxels import voxelize
    hough = classify_shapes(cloud.points, cloud.normals, config)
    args = (cloud.points, cloud.normals, hough.labels, hough.cluster, hough.cluster_axes, hough.centroid)
    dense = voxelize(*args, dataclasses.replace(config, voxel_min_coherence=0.0))
    kept = voxelize(*args, config)
    return {"occupied": len(kept.occupied_centers), "dense": len(dense), "coherent": len(kept),
            "pruned": int(find_opposing(kept, gripper, config).keep.sum())}


SIGMA1_UNIFORM = 1 / np.sqrt(12)   # bin widths: the spread of points spread evenly across one bin


def _paper_cylinder(seed: int, gripper) -> dict:
    """Table 2 on the paper's own object: Hough bins, labels, voxel stages, candidates."""
    from opgrasp.planner.pipeline import plan_cloud
    cloud, part = paper_cylinder_cloud(seed)
    job = plan_cloud(cloud, gripper, dataclasses.replace(_planner_config(), seed=seed))
    table = job.hough.table()
    in_cyl = sum(r["votes"] for r in table if r["label"] == "cylinder")
    sig1 = [r["sigmas"][0] for r in table if r["label"] == "cylinder"]
    return {"radius": part["radius"], "height": part["height"], "points": len(cloud), "bins": table,
            "points_in_cylinder_bins": int(in_cyl), "labels": job.stats["labels"],
            "sigma1_cylinder_bins": [min(sig1), max(sig1)] if sig1 else None,
            "stages": voxel_stages(cloud, dataclasses.replace(_planner_config(), seed=seed), gripper),
            "candidates": job.stats["candidates"], "_labels": job.hough.labels, "_points": cloud.points}


def _planner_config():
    """The paper's search: `PlannerConfig.paper()` once that preset exists, else the default."""
    return PlannerConfig.paper() if hasattr(PlannerConfig, "paper") else PlannerConfig()


def _fmt(v, digits=2):
    if v is None:
        return "n/a"
    if isinstance(v, float):
        return f"{v:.{digits}f}"
    return str(v)


def run_paper(out_dir: Path, *, quick: bool = False, workers: int = 2, seed: int = 0, progress=None) -> dict:
    """Run everything, write DIR/report.md, DIR/report.json and figures; return the report dict."""
    from opgrasp import figures
    from opgrasp.sim import simulate
    from opgrasp.sim.config import physics_dict, resolve

    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise OpgraspError(f"{out_dir} exists and is not a folder; choose another -o")
    out_dir.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    per_bin = 2 if quick else 12
    top_candidates = 8 if quick else None

    # 1. plan every object with the paper's noise (the experiment) and without (the study's control)
    jobs, samples = {}, {}
    for name in EXPERIMENTS + CONTROLS:
        obj = load_builtin(name)
        for noise in (True, False):
            sampling = SamplingConfig(points_count=obj.points_count)
            if not noise:
                sampling = dataclasses.replace(sampling, normal_noise_sigma=0.0, position_noise_sigma=0.0)
            job = plan(name, seed=seed, sampling=sampling, keep_rejected=True, config=_planner_config())
            jobs[name, noise] = job
            samples[name, noise] = _study_sample(job, per_bin, rng)

    # 2. simulate: accepted candidates of the noisy plans and the study samples, one batch per object
    plan_sets, layout = {}, {}
    for name in EXPERIMENTS + CONTROLS:
        parts, spans, start = [], {}, 0
        noisy = jobs[name, True]
        n_acc = int(noisy.grasps.accepted.sum())
        k = n_acc if top_candidates is None else min(top_candidates, n_acc)
        if name in EXPERIMENTS and k:
            parts.append(noisy.grasps.subset(np.arange(k)))
            spans["candidates"] = (start, start + k)
            start += k
        for noise in (True, False):
            idx = samples[name, noise]
            if len(idx):
                parts.append(jobs[name, noise].grasps.subset(idx))
                spans[("study", noise)] = (start, start + len(idx))
                start += len(idx)
        if parts:
            plan_sets[name] = _concat(parts)
            layout[name] = spans
    total = sum(len(g) for g in plan_sets.values()) * len(PROTOCOLS)
    trials = {}
    for name, grasps in plan_sets.items():
        obj = load_builtin(name)
        for protocol in PROTOCOLS:
            trials[name, protocol] = simulate(grasps, obj, jobs[name, True].gripper, protocol=protocol,
                                              workers=workers, progress=progress)

    # 2b. reach (issue 6): the same plans with the table as a support plane, table protocol
    reach = {}
    for name in EXPERIMENTS:
        job = plan(name, seed=seed, support_below=True, config=_planner_config())
        k = len(job.grasps) if top_candidates is None else min(top_candidates, len(job.grasps))
        t = simulate(job.grasps.subset(np.arange(k)), load_builtin(name), job.gripper, protocol="table",
                     workers=workers, progress=progress) if k else []
        reach[name] = {"candidates": job.stats["candidates"], "rejected_support": job.stats["rejected"]["support"],
                       **_success_summary(t), "top1_success": bool(t[0]["success"]) if t else None}

    # 3. assemble
    gripper = jobs["box", True].gripper
    threshold = jobs["box", True].config.min_contact_area_frac
    report = {"format": "opgrasp.paper-report/1", "seed": seed, "quick": quick, "machine": machine_info(),
              "planner": config_to_dict(jobs["box", True].config), "gripper": gripper.to_dict(),
              "physics": physics_dict(resolve(None, gripper)), "paper": PAPER, "experiments": {},
              "criterion": {}, "trials_simulated": total}
    study_rows = {p: [] for p in PROTOCOLS}
    for name in EXPERIMENTS + CONTROLS:
        job = jobs[name, True]
        entry = {"stats": job.stats, "area_passing": int(job.stats["candidates"] + job.stats["rejected"]["palm"]
                                                         + job.stats["rejected"]["finger"]),
                 "bins": job.result.hough.table(), "paper": PAPER.get(name)}
        obj = load_builtin(name)
        spans = layout.get(name, {})
        entry["lift"] = {}
        for protocol in PROTOCOLS:
            t = trials.get((name, protocol), [])
            if "candidates" in spans:
                a, b = spans["candidates"]
                entry["lift"][protocol] = _success_summary(t[a:b])
            for noise in (True, False):
                if ("study", noise) not in spans:
                    continue
                a, b = spans["study", noise]
                g = plan_sets[name].subset(np.arange(a, b))
                com_d = _com_distance(g.poses, obj.center_of_mass)
                for i in range(b - a):
                    study_rows[protocol].append({
                        "object": name, "noise": noise, "shape": str(g.shapes[i]),
                        "area_frac": float(g.contact_area[i] / gripper.pad_area),
                        "accepted": bool(g.accepted[i]), "com_distance_m": float(com_d[i]),
                        "approach_z": float(g.poses[i][2, 2]),
                        "outcome": t[a + i]["outcome"], "success": bool(t[a + i]["success"])})
        entry["voxel_stages"] = voxel_stages(job.result.cloud, job.config, gripper)
        report["experiments"][name] = entry
    for protocol in PROTOCOLS:
        rows = study_rows[protocol]
        c = {"overall": _criterion_stats(rows, threshold),
             "by_shape": {s: _criterion_stats([r for r in rows if r["shape"] == s], threshold) for s in LABEL_NAMES},
             "by_noise": {("paper noise" if n else "noise-free"): _criterion_stats([r for r in rows if r["noise"] == n], threshold)
                          for n in (True, False)},
             "by_object": {o: _criterion_stats([r for r in rows if r["object"] == o], threshold)
                           for o in EXPERIMENTS + CONTROLS}}
        report["criterion"][protocol] = c
    for name in EXPERIMENTS:
        lift = report["experiments"][name]["lift"].get("table", {})
        report["experiments"][name]["reach"] = {
            "without_support": {"collision_share": lift.get("outcomes", {}).get("collision", 0) / lift["n"] if lift.get("n") else None,
                                "success_rate": lift.get("success_rate"), "n": lift.get("n")},
            "with_support": {**reach[name], "collision_share": reach[name]["outcomes"].get("collision", 0) / reach[name]["n"]
                             if reach[name]["n"] else None}}
    pc = _paper_cylinder(seed, gripper)
    report["paper_cylinder"] = {k: v for k, v in pc.items() if not k.startswith("_")}
    report["findings"] = _findings(report, study_rows, threshold)
    report["goals"] = _goals(report)

    # 4. figures
    figs = {}
    for name in EXPERIMENTS:
        job = jobs[name, True]
        figs[f"labels_{name}"] = figures.plot_labels(job.result.cloud.points, job.result.hough.labels,
                                                     out_dir / f"labels_{name}.png", f"{name}: shape labels")
        lift = trials.get((name, "table"), [])
        k = layout.get(name, {}).get("candidates", (0, 0))[1]
        shown = min(k, 40)
        figs[f"grasps_{name}"] = figures.plot_grasps(load_builtin(name).mesh, job.grasps.poses[:k], job.grasps.widths[:k],
                                                     gripper, out_dir / f"grasps_{name}.png",
                                                     [t["outcome"] for t in lift[:k]],
                                                     f"{name}: best {shown} of {k} candidates, table protocol", max_grasps=40)
        if len(job.grasps):     # the best candidate's trial, rendered in MuJoCo (skipped without GL)
            still = figures.render_still(load_builtin(name), gripper, job.grasps.poses[0], out_dir / f"trial_{name}.png",
                                         title=f"{name} #0")
            if still is not None:
                figs[f"trial_{name}"] = still
    figs["labels_paper-cylinder"] = figures.plot_labels(pc["_points"], pc["_labels"], out_dir / "labels_paper-cylinder.png",
                                                        "Table 2 object (side of fig. 5(2)'s lower cylinder): labels")
    for name in ("box", "cylinder"):
        job = jobs[name, True]
        figs[f"hough_{name}"] = figures.plot_hough(job.result.cloud.normals, job.result.cloud.points,
                                                   job.result.hough.labels, job.result.hough,
                                                   out_dir / f"hough_{name}.png", f"{name}: Hough space")
    for protocol in PROTOCOLS:     # collisions set apart, as in the AUCs
        rows = [r for r in study_rows[protocol] if r["outcome"] != "collision"]
        hit = len(study_rows[protocol]) - len(rows)
        figs[f"area_{protocol}"] = figures.plot_success_vs_area(
            [r["area_frac"] * gripper.pad_area for r in rows], [r["success"] for r in rows], gripper.pad_area,
            threshold, out_dir / f"success_vs_area_{protocol}.png",
            f"success vs area ({protocol}): {len(rows)} study poses, {hit} collisions set apart")
    report["figures"] = {k: v.name for k, v in figs.items()}
    write_json_atomic(out_dir / "report.json", report)
    (out_dir / "study_trials.json").write_text(json.dumps(study_rows, indent=0) + "\n")
    (out_dir / "report.md").write_text(render_markdown(report))
    return report


def _findings(report: dict, rows_by_protocol: dict, threshold: float) -> list[str]:
    """Plain sentences generated from the numbers: where the criterion works and where it fails."""
    out = []
    for protocol, all_rows in rows_by_protocol.items():
        c = report["criterion"][protocol]["overall"]
        rows = [r for r in all_rows if r["outcome"] != "collision"]
        if not rows:
            continue
        hits = [r for r in all_rows if r["outcome"] == "collision"]
        if hits:
            line = f"[{protocol}] {len(hits)} of {len(all_rows)} sampled poses hit "
            if protocol == "table":
                upward = sum(r["approach_z"] > -0.1 for r in hits)
                line += (f"the table or the object on the way in ({upward} of them approach level with or from below "
                         "the table top)")
            else:
                line += "the object on the way in (no table in this protocol)"
            out.append(line + "; they are set apart below.")
        auc = c["auc_contact_area"]
        out.append(f"[{protocol}] Over {c['n']} simulated poses, contact area predicts lift success with ROC AUC "
                   f"{_fmt(auc)}" + (" (goal 0.9 met)." if auc is not None and auc >= 0.9 else " (below the 0.9 goal)."))
        alt = c["auc_com_distance"]
        if auc is not None and alt is not None:
            better = "better" if alt > auc else "worse"
            out.append(f"[{protocol}] The distance of the closing axis from the centre of mass alone predicts "
                       f"{better} (AUC {_fmt(alt)}); area and COM distance together: AUC {_fmt(c['auc_area_and_com'])}.")
        accepted = [r for r in rows if r["area_frac"] >= threshold]
        rejected = [r for r in rows if r["area_frac"] < threshold]
        if accepted and rejected:
            sa = np.mean([r["success"] for r in accepted])
            sr = np.mean([r["success"] for r in rejected])
            line = (f"[{protocol}] Poses above the area threshold lift {sa * 100:.0f} % of the time, poses below it "
                    f"{sr * 100:.0f} %")
            if sr >= 0.5:
                line += (": a small contact still lifts these objects at their real masses (friction 1.0, 20 N grip), so the "
                         "criterion rejects many grasps that work")
            out.append(line + ".")
        fails = [r for r in accepted if not r["success"]]
        if 0 < len(fails) < 5:
            out.append(f"[{protocol}] The criterion fails on {len(fails)} of {len(accepted)} accepted poses: too few to "
                       "name a cause.")
        elif fails:
            by = Counter((r["object"], r["shape"], r["outcome"]) for r in fails).most_common(3)
            com_fail = np.median([r["com_distance_m"] for r in fails]) * 1000
            com_ok = np.median([r["com_distance_m"] for r in accepted if r["success"]] or [np.nan]) * 1000
            where = "; ".join(f"{o} ({s} voxels): {k} {oc}" for (o, s, oc), k in by)
            line = (f"[{protocol}] The criterion fails on {len(fails)} of {len(accepted)} accepted poses, mostly "
                    f"{where}. Their closing axes pass {com_fail:.0f} mm from the centre of mass (median) against "
                    f"{com_ok:.0f} mm for accepted poses that lift")
            if com_fail > 1.2 * com_ok:
                line += ": large area does not see gravity's torque about the closing axis"
            out.append(line + ".")
        for shape, s in report["criterion"][protocol]["by_shape"].items():
            if s.get("n", 0) >= 10 and s["auc_contact_area"] is not None and s["auc_contact_area"] < 0.7:
                out.append(f"[{protocol}] On {shape} voxels contact area barely separates success from failure "
                           f"(AUC {_fmt(s['auc_contact_area'])}, n = {s['n']}).")
        noisy = report["criterion"][protocol]["by_noise"]
        a, b = noisy["paper noise"].get("auc_contact_area"), noisy["noise-free"].get("auc_contact_area")
        if a is not None and b is not None:
            out.append(f"[{protocol}] Noise: AUC {_fmt(b)} without noise, {_fmt(a)} with the paper's noise "
                       "(noise spreads points around the pad plane and inflates the area on curved surfaces).")
    sphere = report["experiments"].get("sphere")
    if sphere and sphere["stats"]["candidates"] == 0:
        out.append("The sphere gets no candidate: every antipodal pair closes through its centre, and with the pads "
                   "centred on the contact the 8 cm ball reaches past the 5 cm plates into the palm.")
    return out


def _goals(report: dict) -> dict:
    top10 = {name: {p: e["lift"].get(p, {}).get("top10_success_rate") for p in PROTOCOLS}
             for name, e in report["experiments"].items() if name in EXPERIMENTS}
    vals = [v for d in top10.values() for v in d.values() if v is not None]
    auc = {p: report["criterion"][p]["overall"].get("auc_contact_area") for p in PROTOCOLS}
    return {"top10_lifted_goal": 0.98, "top10_lifted": top10, "top10_goal_met": bool(vals) and min(vals) >= 0.98,
            "auc_goal": 0.9, "auc": auc, "auc_goal_met": all(v is not None and v >= 0.9 for v in auc.values())}


def render_markdown(r: dict) -> str:
    m = r["machine"]
    L = ["# opgrasp: the paper reproduced, and its criterion tested in physics", "",
         f"Seed {r['seed']}{', quick mode (small samples)' if r['quick'] else ''}. CPU: {m.get('cpu')} "
         f"({m.get('cores')} cores), MuJoCo {m.get('mujoco')}. Noise: normal up to 10 deg, position up to 5 mm "
         f"(2 sigma). Gripper: opening {r['gripper']['max_opening'] * 1000:.0f} mm, pad "
         f"{r['gripper']['finger_width'] * 1000:.0f} x {r['gripper']['finger_length'] * 1000:.0f} mm, grip "
         f"{r['physics']['grip_force']:.0f} N per pad, friction {r['physics']['friction'][0]}.", ""]
    for name, label in (("box", "Table 1 (box)"), ("cylinder", "Table 2 (cylinder)")):
        e = r["experiments"][name]
        paper = PAPER[name]["table"]
        ours = e["bins"]
        L += [f"## {label}: per-bin votes, sigmas, label", "",
              f"Paper: {len(paper['votes'])} bins, {paper['sigma']}, all {paper['label']}. "
              f"Ours: {len(ours)} bins. Why different: {WHY['bins']}; {WHY['sigma']}.", "",
              "| # | paper votes | our votes | our sigmas (bin widths) | our label |", "|---|---|---|---|---|"]
        pv = sorted(paper["votes"], reverse=True)
        for i in range(max(len(pv), len(ours))):
            row = ours[i] if i < len(ours) else None
            L.append(f"| {i + 1} | {pv[i] if i < len(pv) else ''} | {row['votes'] if row else ''} | "
                     f"{', '.join(f'{s:.2f}' for s in row['sigmas']) if row else ''} | {row['label'] if row else ''} |")
        L.append("")
    pc = r["paper_cylinder"]
    paper = PAPER["cylinder"]["table"]
    L += ["## Table 2 on the paper's own object: the side of fig. 5(2)'s lower cylinder", "",
          f"The paper's Table 2 holds {sum(paper['votes']):,} of its {PAPER['cylinder']['points']:,} points in its 7 bins, all "
          f"cylinder: its points are a curved side with no caps. Ours: the side of our stacked-cylinders' lower part, "
          f"{pc['radius'] * 2000:.0f} mm across (wider than the {r['gripper']['max_opening'] * 1000:.0f} mm opening) and "
          f"{pc['height'] * 1000:.0f} mm tall, {pc['points']:,} points with the paper's noise: {len(pc['bins'])} bins, "
          f"{pc['points_in_cylinder_bins']:,} points in cylinder-labelled bins; labels {pc['labels']}. Our 45 deg phi bins "
          "cut the side's circle into 8 equal bins; the paper's 7 (six of ~1,620 votes and one of 1,079, two thirds of a bin) fit "
          "bins of about 54 deg (360 = 6.67 x 54), a size it does not give. The table above "
          "(the capped 7 x 12 cm can) is our own object, kept because it fits the hand.", "",
          "| # | paper votes | our votes | our sigmas (bin widths) | our label |", "|---|---|---|---|---|"]
    pv = sorted(paper["votes"], reverse=True)
    for i in range(max(len(pv), len(pc["bins"]))):
        row = pc["bins"][i] if i < len(pc["bins"]) else None
        L.append(f"| {i + 1} | {pv[i] if i < len(pv) else ''} | {row['votes'] if row else ''} | "
                 f"{', '.join(f'{x:.2f}' for x in row['sigmas']) if row else ''} | {row['label'] if row else ''} |")
    st = pc["stages"]
    lo_hi = pc["sigma1_cylinder_bins"]
    L += ["", f"**What sets sigma1.** Our sigma1 of the cylinder bins is {lo_hi[0]:.2f}-{lo_hi[1]:.2f} bin widths, close to "
          f"1/sqrt(12) = {SIGMA1_UNIFORM:.3f}: the standard deviation of points spread evenly across one bin. The side's "
          "curve crosses each 45 deg bin from edge to edge, so its spread along the curve is the bin's own width whatever the "
          "radius: the plane/cylinder separation (a plane's sigma1 is its normal noise, 5 deg / 45 deg ~ 0.1-0.15) is set by "
          "the bin size, not by the object. The paper's 2.9-6.9 are in units it does not give.", "",
          f"Voxel stages on this object: {st['occupied']} occupied -> {st['dense']} dense -> {st['coherent']} coherent -> "
          f"{st['pruned']} pruned (no opposing pair fits the opening) -> {pc['candidates']} candidates, as the paper finds "
          "no candidate on the lower cylinder.", ""]
    b = r["experiments"]["box"]["stats"]
    pb = PAPER["box"]
    L += ["## Voxel stages (10 mm voxels)", "",
          "Occupied: voxels holding a point; dense: after dropping voxels sparser than a quarter of a typical point's voxel "
          "(noise tails); coherent: after dropping voxels whose normals disagree (edges, |sum of normals| / count < 0.9); "
          "pruned: voxels with an opposing voxel within the opening (paper 5.1.3).", "",
          "| object | occupied | dense | coherent | pruned | candidates |", "|---|---|---|---|---|---|"]
    for name in EXPERIMENTS:
        vs, stt = r["experiments"][name]["voxel_stages"], r["experiments"][name]["stats"]
        L.append(f"| {name} | {vs['occupied']} | {vs['dense']} | {vs['coherent']} | {vs['pruned']} | {stt['candidates']} |")
    L.append(f"| paper's cylinder (side) | {st['occupied']} | {st['dense']} | {st['coherent']} | {st['pruned']} | {pc['candidates']} |")
    L += ["", "Paper (box): ~1,200 occupied -> ~300 pruned -> 294 candidates; it names no dense or coherent stage.", ""]
    L += ["## Data reduction and candidates", "", "| quantity | paper | ours | why different |", "|---|---|---|---|",
          f"| box: oriented points | {pb['points']} | {b['points']} | same |",
          f"| box: occupied 10 mm voxels | ~{pb['voxels_occupied']} | {b['voxels_occupied']} | {WHY['voxels_occupied']} |",
          f"| box: voxels after pruning | ~{pb['voxels_pruned']} | {b['voxels_pruned']} | {WHY['voxels_pruned']} |",
          f"| box: candidates | {pb['candidates']} | {_paper_search(b)} by the paper's search, +{b.get('candidates_backed_off', 0)} "
          f"backed off (area-passing {r['experiments']['box']['area_passing']}) | {WHY['candidates']} |"]
    for name in ("box-quadric", "stacked-cylinders"):
        e = r["experiments"][name]
        st = e["stats"]
        L.append(f"| {name}: candidates | {PAPER[name]['candidates']} ({PAPER[name]['note']}) | {_paper_search(st)} by the "
                 f"paper's search, +{st.get('candidates_backed_off', 0)} backed off ({PAPER[name]['note']}: checked by tests) | "
                 f"{WHY['candidates_' + name]} |")
    L += ["", "## Stage timings", "", f"Paper: Pentium 4 2.8 GHz. Ours: {m.get('cpu')}, one process. {WHY['seconds']}.", "",
          "| stage | paper | ours |", "|---|---|---|"]
    s = b["seconds"]
    L += [f"| box: Hough + voxels | ~1 s | {(s['hough'] + s['voxels']) * 1000:.0f} ms |",
          f"| box: pruning | ~200 ms | {s['pruning'] * 1000:.0f} ms |",
          f"| box: candidate search | ~800 ms | {s['search'] * 1000:.0f} ms |"]
    for name in ("box-quadric", "stacked-cylinders"):
        L.append(f"| {name}: all | {PAPER[name]['seconds']['total']} s | "
                 f"{r['experiments'][name]['stats']['seconds']['total'] * 1000:.0f} ms |")
    L += ["", "## Lift success of the candidates (the paper never executed a grasp)", "",
          "| experiment | simulated | table: success | table: top 10 | float: success | float: top 10 | outcomes (table / float) |",
          "|---|---|---|---|---|---|---|"]
    for name in EXPERIMENTS:
        lift = r["experiments"][name]["lift"]
        t, f = lift.get("table", {}), lift.get("float", {})
        L.append(f"| {name} | {t.get('n', 0)} | {_fmt(t.get('success_rate'))} | {_fmt(t.get('top10_success_rate'))} | "
                 f"{_fmt(f.get('success_rate'))} | {_fmt(f.get('top10_success_rate'))} | {t.get('outcomes')} / {f.get('outcomes')} |")
    L += ["", "### With the table as a support plane (`--support-plane`: the hand may not pass below it)", "",
          "| experiment | candidates | collision share before -> after | table success before -> after | top-1 after |",
          "|---|---|---|---|---|"]
    for name in EXPERIMENTS:
        rc = r["experiments"][name]["reach"]
        a, b = rc["without_support"], rc["with_support"]
        L.append(f"| {name} | {a['n']} -> {b['candidates']} | {_fmt(a['collision_share'])} -> {_fmt(b['collision_share'])} | "
                 f"{_fmt(a['success_rate'])} -> {_fmt(b['success_rate'])} | {b['top1_success']} |")
    g = r["goals"]
    L += ["", f"Goal: top-10 >= 98 % lifted on each paper object: **{'met' if g['top10_goal_met'] else 'not met'}**.", ""]
    L += ["## The criterion study", "",
          "This study runs where most grasps hold (friction 1.0, 20 N, objects of 0.1-0.4 kg), with noise-free poses pooled "
          "in, so it cannot tell a good criterion from a bad one; `opgrasp study` (experiments/results/study/study.md) "
          "tests the criterion where grasps fail, with held-out objects. The split 'paper noise' below is the noisy poses alone.", "",
          f"Poses: for each object, with and without noise, every searched pose (all kept voxels x all rotations) "
          f"that clears the hand and fits, sampled stratified by contact-area fraction (up to "
          f"{2 if r['quick'] else 12} per 1/{AREA_BINS} of the pad), accepted and rejected alike. "
          f"Predictor: the smaller pad's contact area; alternative: distance of the closing axis from the centre of mass. "
          f"Best threshold: the most precise one that keeps recall >= {MIN_RECALL}. Trials whose hand hit the table or "
          "the object on the way in (`collision`) are set apart (column 'hit'): the criterion speaks to slip, not reach.", "",
          "| protocol | split | n | hit | success | AUC area | AUC COM distance | AUC area x COM | precision / recall at default | best threshold (precision / recall) |",
          "|---|---|---|---|---|---|---|---|---|---|"]
    for protocol in PROTOCOLS:
        c = r["criterion"][protocol]
        splits = [("all", c["overall"])] + [(f"shape {k}", v) for k, v in c["by_shape"].items()] + \
                 [(k, v) for k, v in c["by_noise"].items()] + [(f"object {k}", v) for k, v in c["by_object"].items()]
        for split, st in splits:
            if not st.get("n"):
                continue
            d, bt = st["at_default_threshold"], st["best_threshold"]
            L.append(f"| {protocol} | {split} | {st['n']} | {st['collisions']} | {_fmt(st['success_rate'])} | {_fmt(st['auc_contact_area'])} | "
                     f"{_fmt(st['auc_com_distance'])} | {_fmt(st['auc_area_and_com'])} | {_fmt(d['precision'])} / {_fmt(d['recall'])} | "
                     + (f"{bt['threshold']:.2f} ({_fmt(bt['precision'])} / {_fmt(bt['recall'])})" if bt else "n/a") + " |")
    L += ["", f"Goal: ROC AUC >= 0.9: **{'met' if g['auc_goal_met'] else 'not met'}** ({g['auc']}).", "",
          "### Where the criterion holds and where it fails (generated from the numbers)", ""]
    L += [f"- {line}" for line in r["findings"]]
    L += ["", "## Figures", ""]
    L += [f"![{k}]({v})" for k, v in r["figures"].items()]
    return "\n".join(L) + "\n"
