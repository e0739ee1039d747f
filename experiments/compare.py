"""The paper planner against the antipodal baseline (issue 5): same gripper, simulator, objects.

Both planners run through `run_batch` (table protocol, the table known to both) on the same
objects with the same seed, into DIR/paper and DIR/antipodal, so a killed comparison resumes.
This module only joins the two summaries: per object and overall top-1, top-10 and all-grasps
success, candidates and planning time side by side, the objects where the baseline wins, and the
issue's two goals; written as DIR/compare.json, DIR/compare.md and DIR/compare.png.
`opgrasp compare` (flags in `opgrasp/cli.py`) calls `run_compare`.
"""
from __future__ import annotations

from pathlib import Path

from opgrasp.errors import OpgraspError
from opgrasp.batch import PLANNERS, resolve_objects, run_batch

COMPARE_FORMAT = "opgrasp.compare/1"
QUICK_OBJECTS = ("tea_box", "soda_can", "mug", "hammer", "pebble_1")
QUICK_SAMPLE = 20
GOAL_POINTS = 25.0     # the paper planner's grasps succeed >= 25 points more often than the baseline's
GOAL_TOP1 = 0.95       # the paper planner's top-1 on the set
METRICS = ("top1", "top10", "success_all")
LABELS = {"top1": "top-1", "top10": "top-10", "success_all": "all grasps"}


def compare_objects(objects: str = "everyday", *, quick: bool = False) -> list[tuple[str, str]]:
    """The (name, ref) list: a set or folder as `opgrasp batch` reads it; `quick` keeps a few."""
    if quick and objects == "everyday":
        return resolve_objects("everyday:" + ",".join(QUICK_OBJECTS))
    refs = resolve_objects(objects)
    return refs[:len(QUICK_OBJECTS)] if quick else refs


def run_compare(objects="everyday", out_dir="compare", *, top: int = 10, sample: int | None = None,
                quick: bool = False, workers: int = 1, seed: int = 0, support: bool = True, use_ray=None,
                progress=None, gripper: str = "plate", validate: int | None = None,
                validate_trials: int = 8, validate_max: int | None = None, validate_nominal: str = "gate",
                eval_perturbations: int | None = None, eval_seed: int | None = None,
                eval_noise: str = "full", preset: str = "everyday", baseline=None,
                validate_reject: float | None = None, friction: float | None = None,
                grip_force: float | None = None) -> dict:
    """Run both planners on the same objects and write compare.json, compare.md and compare.png.

    Simulated per object and planner: every grasp when `sample` is None (quick: the best `top`
    plus a seeded sample of QUICK_SAMPLE of the rest); else the best `top` plus `sample` of the rest.
    support : both planners know the table at z = 0 (False: neither does).
    preset : the paper planner's settings (everyday or paper, as `batch --preset`); the baseline has
        none but its pre-grasp opening rule (everyday: width + 20 mm where it clears; paper: open).
    validate_max, validate_nominal, validate_reject, eval_perturbations, eval_seed, eval_noise, friction,
        grip_force : as `run_batch`, for both planners (the baseline plans with its own friction cone
        whatever the pads' friction; its trials run at it).
    baseline : an earlier compare's antipodal `summary.json` to join instead of rerunning the
        baseline (it does not depend on the paper planner); refused unless it was run with these
        settings, on these objects and with the MuJoCo version installed now (`check_baseline`).
    """
    refs = objects if isinstance(objects, list) else compare_objects(str(objects), quick=quick)
    if quick and sample is None:
        sample = QUICK_SAMPLE
    out_dir = Path(out_dir)
    kw = dict(protocol="table", top=None if sample is None else top, sample=sample, seed=seed, support=support,
              gripper=gripper, validate=validate, validate_trials=validate_trials, validate_max=validate_max,
              validate_nominal=validate_nominal, eval_perturbations=eval_perturbations, eval_seed=eval_seed,
              eval_noise=eval_noise, preset=preset, validate_reject=validate_reject, friction=friction,
              grip_force=grip_force)
    reused = None if baseline is None else check_baseline(baseline, refs, kw)
    summaries = {p: run_batch(refs, out_dir / p, planner=p, workers=workers, use_ray=use_ray, progress=progress, **kw)
                 for p in PLANNERS if not (p == "antipodal" and reused is not None)}
    if reused is not None:
        summaries["antipodal"] = reused
        write_summary_copy(out_dir / "antipodal" / "summary.json", reused)
    result = join(summaries)
    write_compare(out_dir, result)
    return result


def check_baseline(path, refs, kw: dict) -> dict:
    """The stored baseline summary at `path`, if it is what `run_batch` would compute now: the same
    settings, the same objects in order and the installed MuJoCo; else one OpgraspError."""
    import json

    from opgrasp.batch import batch_settings
    try:
        summary = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise OpgraspError(f"cannot read the baseline summary {path} ({exc}); give an antipodal summary.json") from None
    want = json.loads(json.dumps(batch_settings(planner="antipodal", **kw)))
    have = summary.get("settings", {})
    diff = sorted(k for k in set(want) | set(have) if want.get(k) != have.get(k))
    if diff:
        raise OpgraspError(f"the baseline summary {path} was run with other settings ({', '.join(diff)}); "
                           "rerun the baseline (drop --baseline)")
    names = [n for n, _ in refs]
    if [r["name"] for r in summary.get("objects", [])] != names:
        raise OpgraspError(f"the baseline summary {path} holds other objects; rerun the baseline (drop --baseline)")
    import mujoco
    ran = summary.get("machine", {}).get("mujoco")
    if ran != mujoco.__version__:
        raise OpgraspError(f"the baseline summary {path} was simulated with MuJoCo {ran}, this is "
                           f"{mujoco.__version__}; rerun the baseline (drop --baseline) or install MuJoCo {ran}")
    return summary


def write_summary_copy(path: Path, data: dict) -> None:
    """The reused baseline summary into this compare's folder, as it was (machine included)."""
    from opgrasp.planner.grasps import write_json_atomic
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(path, data)


def _delta(a, b):
    return None if a is None or b is None else a - b


def join(summaries: dict) -> dict:
    """Side-by-side rows, overall rows, where the baseline wins, and the goals, from two batch summaries."""
    paper, base = summaries["paper"], summaries["antipodal"]
    names = [r["name"] for r in paper["objects"]]
    if names != [r["name"] for r in base["objects"]]:
        raise OpgraspError("the two batches hold different objects; rerun the comparison into an empty folder")
    rows = []
    wins = []
    for rp, rb in zip(paper["objects"], base["objects"]):
        row = {"name": rp["name"], "paper": rp, "antipodal": rb}
        for m in METRICS:
            a, b = rp[m], rb[m]
            a = float(a) if a is not None else (0.0 if m == "top1" or rp["candidates"] == 0 else None)
            b = float(b) if b is not None else (0.0 if m == "top1" or rb["candidates"] == 0 else None)
            if a is not None and b is not None and b > a:
                wins.append({"name": rp["name"], "metric": m, "paper": a, "antipodal": b})
        rows.append(row)
    po, bo = paper["overall"], base["overall"]
    # all grasps is known only where every grasp (or a sample of the rest) was simulated; with the
    # best K alone the batch's mean would cover only the objects with <= K grasps
    partial = any(r["candidates"] > 0 and r["success_all"] is None
                  for s in (paper, base) for r in s["objects"])
    gap_mean = None if partial else _delta(po["success_all"], bo["success_all"])
    gap_pooled = None if partial else _delta(po["success_all_pooled"], bo["success_all_pooled"])
    goals = {
        "all_grasps_points_mean": None if gap_mean is None else round(100 * gap_mean, 1),
        "all_grasps_points_pooled": None if gap_pooled is None else round(100 * gap_pooled, 1),
        "all_grasps_goal_points": GOAL_POINTS,
        "all_grasps_met": gap_mean is not None and gap_pooled is not None
        and 100 * min(gap_mean, gap_pooled) >= GOAL_POINTS,
        "top1_points": None if _delta(po["top1"], bo["top1"]) is None else round(100 * _delta(po["top1"], bo["top1"]), 1),
        "top10_points": None if _delta(po["top10"], bo["top10"]) is None else round(100 * _delta(po["top10"], bo["top10"]), 1),
        "paper_top1": po["top1"], "top1_goal": GOAL_TOP1,
        "top1_met": po["top1"] is not None and po["top1"] >= GOAL_TOP1,
    }
    settings = {k: v for k, v in paper["settings"].items() if k not in ("planner", "planner_config")}
    return {"format": COMPARE_FORMAT, "settings": settings,
            "planner_configs": {p: summaries[p]["settings"]["planner_config"] for p in PLANNERS},
            "overall": {p: summaries[p]["overall"] for p in PLANNERS},
            "outcomes": {p: _outcomes(summaries[p]) for p in PLANNERS},
            "goals": goals, "baseline_wins": wins, "objects": rows}


def _outcomes(summary: dict) -> dict:
    total: dict = {}
    for r in summary["objects"]:
        for k, v in r["outcomes"].items():
            total[k] = total.get(k, 0) + v
    return total


def _pct(v) -> str:
    return "–" if v is None else f"{100 * v:.0f} %"


def _pct1(v) -> str:
    return f"{100 * v:.1f} %"


def _top1(v) -> str:
    return "–" if v is None else ("yes" if v else "no")


def compare_markdown(result: dict, figure: str | None = "compare.png") -> str:
    s, o, g = result["settings"], result["overall"], result["goals"]
    sampled = ("every accepted grasp" if s["top"] is None else
               f"the best {s['top']} plus a seeded uniform sample of {s['sample']} of the other accepted grasps")
    told = [text for key, text in (("friction", "pads' friction {:g}"), ("grip_force", "{:g} N per pad"))
            if s.get(key) is not None for text in [text.format(s[key])]]
    pads = "; both planners' trials at " + " and ".join(told) if told else ""
    lines = ["# Paper planner vs antipodal baseline", "",
             f"Same {s.get('gripper', 'plate')} gripper, same MuJoCo `{s['protocol']}` protocol, same {o['paper']['objects']} objects, "
             f"seed {s['seed']}; {'both planners know' if s['support'] else 'neither planner knows'} the table "
             f"(z = 0){pads}. Simulated per object and planner: {sampled}.",
             "The baseline samples 500 anchor points, pairs inside a friction cone (mu 0.5), 8 approaches per pair, "
             "GPD-style open-hand clearance (`planner/antipodal.py`); the paper planner is `planner/pipeline.py`. "
             + _opening_line(result.get("planner_configs", {})), "",
             "## Overall", "",
             "| planner | objects with grasps | candidates | simulated | top-1 | top-10 | all grasps (mean over objects) "
             "| all grasps (pooled) | planning s (total) |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    known = g["all_grasps_points_mean"] is not None    # else only some objects' grasps were all simulated
    for p in PLANNERS:
        r = o[p]
        lines.append(f"| {p} | {r['objects_with_grasps']}/{r['objects']} | {r['candidates']} | {r['simulated']} | "
                     f"{_pct(r['top1'])} | {_pct(r['top10'])} | {_pct(r['success_all'] if known else None)} | "
                     f"{_pct(r['success_all_pooled'] if known else None)} | {r['plan_seconds']:.1f} |")
    outs = sorted(set(result["outcomes"]["paper"]) | set(result["outcomes"]["antipodal"]))
    lines += ["", "Outcomes of all simulated trials: " + "; ".join(
        f"{p}: " + ", ".join(f"{k} {result['outcomes'][p].get(k, 0)}" for k in outs) for p in PLANNERS), "",
        "top-1: the best-ranked grasp lifted (an object without any grasp counts as a failure). top-10: share of "
        "the first 10 grasps that lifted, mean over objects with grasps. all grasps: share of all the planner's "
        "accepted grasps that lift" + (" (estimated per object from the best ones and the sample)" if s["top"] else "")
        + ", as a mean over objects with grasps and pooled over every grasp of every object.", "",
        "## Goals", "",
        (f"- Accepted grasps succeed >= {g['all_grasps_goal_points']:.0f} points more often than the baseline's: "
         f"measured {g['all_grasps_points_mean']} points (mean over objects), {g['all_grasps_points_pooled']} points "
         f"(pooled): **{'met' if g['all_grasps_met'] else 'not met'}**."
         if g["all_grasps_points_mean"] is not None else
         f"- Accepted grasps succeed >= {g['all_grasps_goal_points']:.0f} points more often than the baseline's: "
         "**not measured** here (only the best grasps were simulated; run without --sample, or with one).")
        + (f" On the ranked head: top-1 {g['top1_points']:+.1f} points, top-10 {g['top10_points']:+.1f} points."
           if g.get("top1_points") is not None and g.get("top10_points") is not None else ""),
        f"- Paper planner top-1 >= {100 * g['top1_goal']:.0f} %: measured {_pct(g['paper_top1'])}: "
        f"**{'met' if g['top1_met'] else 'not met'}**.", "",
        "## Where the baseline wins", "",
        "Objects where the baseline's rate is higher (baseline vs paper planner; no grasp counts as 0 %).", ""]
    wins = result["baseline_wins"]
    if wins:
        for m in METRICS:
            these = [w for w in wins if w["metric"] == m]
            if these:
                lines.append(f"- {LABELS[m]}: " + ", ".join(
                    f"{w['name']} ({_pct1(w['antipodal'])} vs {_pct1(w['paper'])})" for w in these))
    else:
        lines.append("- nowhere: on every object the paper planner is at least as good on every metric")
    lines += ["", "## Per object", "",
              "| object | candidates P / A | top-1 P / A | top-10 P / A | all grasps P / A | planning s P / A |",
              "| --- | ---: | :---: | ---: | ---: | ---: |"]
    for row in result["objects"]:
        a, b = row["paper"], row["antipodal"]
        lines.append(f"| {row['name']} | {a['candidates']} / {b['candidates']} | {_top1(a['top1'])} / {_top1(b['top1'])} "
                     f"| {_pct(a['top10'])} / {_pct(b['top10'])} | {_pct(a['success_all'])} / {_pct(b['success_all'])} "
                     f"| {a['plan_seconds']:.2f} / {b['plan_seconds']:.2f} |")
    lines += ["", "P: paper planner, A: antipodal baseline; – where a planner found no grasp."]
    if figure:
        lines += ["", f"![per-object success]({figure})"]
    return "\n".join(lines) + "\n"


def _opening_line(configs: dict) -> str:
    """How each planner's hand comes in: the pre-grasp margin of its config (issue 9)."""
    def one(c):
        m = (c or {}).get("pregrasp_margin")
        return "fully open" if m is None else f"at width + {1000 * m:g} mm where that opening clears, else fully open"
    if not configs:
        return ""
    return ("Pre-grasp opening: paper planner " + one(configs.get("paper")) + "; baseline "
            + one(configs.get("antipodal")) + ".")


def compare_figure(result: dict, path) -> None:
    """Per-object bars (paper vs baseline) of all-grasps and top-10 success; × where none was found."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    names = [r["name"] for r in result["objects"]]
    x = np.arange(len(names))
    fig, axes = plt.subplots(2, 1, figsize=(max(8.0, 0.42 * len(names) + 2), 7), sharex=True)
    colours = {"paper": "tab:blue", "antipodal": "tab:orange"}
    for ax, metric in zip(axes, ("success_all", "top10")):
        for k, p in enumerate(PLANNERS):
            vals = np.array([np.nan if r[p][metric] is None else 100 * r[p][metric] for r in result["objects"]])
            off = (k - 0.5) * 0.4
            ax.bar(x + off, np.nan_to_num(vals), width=0.4, color=colours[p], label=p)
            none = np.isnan(vals)
            ax.plot(x[none] + off, np.full(none.sum(), 3.0), "x", color=colours[p], markersize=6)
        ax.set_ylabel(f"{LABELS[metric]} success, %")
        ax.set_ylim(0, 105)
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend(loc="lower right", bbox_to_anchor=(1.0, 1.0), ncol=2, fontsize=8, frameon=False)
    axes[0].set_title("Lift success per object, table protocol (× : no grasp found)", loc="left", fontsize=10)
    axes[1].set_xticks(x)
    axes[1].set_xticklabels(names, rotation=60, ha="right", fontsize=8)
    fig.tight_layout()
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=90)
    plt.close(fig)
    tmp.replace(path)


def write_compare(out_dir: Path, result: dict) -> None:
    from opgrasp.machine import machine_info
    from opgrasp.planner.grasps import write_json_atomic
    out_dir.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out_dir / "compare.json", {**result, "machine": machine_info()})
    tmp = out_dir / ".compare.md.tmp"
    tmp.write_text(compare_markdown(result))
    tmp.replace(out_dir / "compare.md")
    compare_figure(result, out_dir / "compare.png")
