"""Out-of-sample evaluation of validated grasps (issue 9): the batch's evaluation trial is the
validation's unperturbed trial 0 (deterministic simulator), so validated top-1 / top-10 is partly
in-sample. Here every evaluated grasp runs under M fresh perturbations drawn with a seed other
than the validation's (same distributions as `ValidationConfig`, all M perturbed), and three
orders of the same candidates are scored on those held-out trials:

- planner : the planner's order (no validation), from each grasp's `planned_rank`;
- gate    : the batch's validated order (the grasp file as written, `nominal="gate"`);
- off     : validation re-run on the planner's order with `nominal="off"` (all N perturbed, drawn
            from the validation's seed: the rule before the gate).

Over a finished batch folder made with `opgrasp batch ... --validate K` (default gate). Per object
the union of the three top-10s runs as one `mujoco.rollout` batch (M trials each, the same M draws
for every grasp), plus one unperturbed trial each (the in-sample evaluation, for comparison).
Top-1: the share of its M held-out trials the first grasp lifted; top-10: the share over the first
min(10, n) grasps x M. Pooled: top-1 over all objects (no grasp: 0) and over those with grasps,
top-10 over those with grasps.

Run: python -m opgrasp.experiments.heldout_eval FOLDER -o OUT.json [-m 8] [--eval-seed S] [--noise full|pose]
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from pathlib import Path

import numpy as np

from opgrasp.errors import OpgraspError
from opgrasp.planner.config import config_from_dict, config_to_dict

ORDERS = ("planner", "gate", "off")


def heldout_config(validation: dict, m: int, eval_seed: int | None, noise: str = "full", friction: float = 1.0):
    """The held-out draws' ValidationConfig (`sim.batch.heldout_config`, `noise` full or pose, pose
    at sliding `friction`: the batch's) for a batch's validation settings; `eval_seed` None: the
    validation's seed + 1."""
    from opgrasp.sim.batch import heldout_config as config
    from opgrasp.sim.validate import ValidationConfig
    base = config_from_dict(ValidationConfig, validation)
    return config(m, int(base.seed) + 1 if eval_seed is None else int(eval_seed), base, noise=noise,
                  friction=friction)


def _friction(settings: dict) -> float:
    """The batch's sliding friction (its results files' `physics`), at which pose-only draws run."""
    return float(settings["physics"]["friction"][0])


def order_scores(lifted: np.ndarray, order: np.ndarray, top: int = 10) -> dict:
    """top-1 and top-`top` success of `order` (indices into the rows of `lifted`, (k, M) bool)."""
    head = np.asarray(order, int)[:top]
    if len(head) == 0:
        return {"top1": None, "top10": None}
    return {"top1": float(lifted[head[0]].mean()), "top10": float(lifted[head].mean())}


def _object(info: dict, name: str, folder: Path):
    """The object as the batch loaded it: through its folder's objects.json index where it has one
    (scale, density and the convex collision hulls: random_urdfs), else by the grasp file's entry."""
    from opgrasp.batch import INDEX_FILE, _index_entries, load_indexed
    from opgrasp.planner.objects import resolve_object
    index = Path(info.get("source", "")).parent / INDEX_FILE
    if index.is_file() and name in _index_entries(index):
        return load_indexed(index, name)
    return resolve_object(info, base=folder)


def eval_object(folder: Path, name: str, m: int, eval_seed: int | None, noise: str = "full") -> dict:
    """One object of a validated batch folder: its three top-10 orders scored on held-out trials."""
    from opgrasp.planner.grasps import read_grasp_file
    from opgrasp.planner.gripper import gripper_from_dict
    from opgrasp.sim import resolve
    from opgrasp.sim.batch import heldout_lifted
    from opgrasp.sim.rollout import build_rollout_scene, run_trials
    from opgrasp.sim.validate import ValidationConfig, validate

    data, grasps = read_grasp_file(folder / f"{name}.grasps.json")
    settings = json.loads((folder / f"{name}.results.json").read_text())["batch"]["settings"]
    if not settings.get("validate"):
        raise OpgraspError(f"{folder} was run without validation; run 'opgrasp batch ... --validate 20'")
    if settings["validate"]["nominal"] != "gate":
        raise OpgraspError(f"{folder} was validated with nominal '{settings['validate']['nominal']}'; "
                           "this evaluation reads the gate's order from the files (run with the default)")
    config = heldout_config(settings["validate"], m, eval_seed, noise, _friction(settings))
    row = {"name": name, "candidates": len(grasps), "error": data.get("error")}
    if len(grasps) == 0 or data.get("error"):
        return row
    t0 = time.perf_counter()
    top = int(settings["top"] or 10)
    planned_rank = np.array([g["planned_rank"] for g in data["grasps"]], int)
    planned = grasps.subset(np.argsort(planned_rank))                # the planner's order
    obj = _object(data["object"], name, folder)
    gripper = gripper_from_dict(data["gripper"])
    physics = resolve(None, gripper)
    vcfg = config_from_dict(ValidationConfig, settings["validate"])
    off = validate(planned, obj, gripper, dataclasses.replace(vcfg, nominal="off"), physics=physics,
                   protocol=settings["protocol"])
    orders = {"planner": np.arange(len(planned)), "gate": planned_rank, "off": off.order}
    union = np.unique(np.concatenate([o[:top] for o in orders.values()]))   # planned ranks, each run once
    scene = build_rollout_scene(obj, gripper, physics, settings["protocol"])
    lifted = heldout_lifted(scene, planned.subset(union), config)
    nominal = np.array([r["outcome"] == "lifted" for r in run_trials(scene, np.asarray(planned.poses[union], float),
                                                                     openings=planned.openings[union])])
    at = {int(r): j for j, r in enumerate(union)}                    # planned rank -> row of `lifted`
    for label, order in orders.items():
        rows = np.array([at[int(r)] for r in order[:top]])
        row[label] = {**order_scores(lifted, rows, top),
                      "unperturbed": order_scores(nominal[:, None], rows, top),
                      "planned_ranks": [int(r) for r in order[:top]]}
    row.update(evaluated=len(union), heldout_trials=int(lifted.size), off_validated=int(len(off.trials)),
               seconds=round(time.perf_counter() - t0, 2))
    return row


def pooled(rows: list[dict]) -> dict:
    covered = [r for r in rows if r.get("gate")]
    out = {"objects": len(rows), "covered": len(covered)}
    for label in ORDERS:
        for key, src in (("heldout", lambda r: r[label]), ("unperturbed", lambda r: r[label]["unperturbed"])):
            t1 = [src(r)["top1"] for r in covered]
            out[f"{label}_{key}"] = {"top1_all": float(sum(t1) / max(len(rows), 1)),
                                     "top1_covered": float(np.mean(t1)) if t1 else None,
                                     "top10_covered": float(np.mean([src(r)["top10"] for r in covered]))
                                     if covered else None}
    return out


def run(folder: Path, out: Path, m: int, eval_seed: int | None, only=None, noise: str = "full") -> dict:
    from opgrasp.machine import machine_info
    from opgrasp.planner.grasps import write_json_atomic
    names = [r["name"] for r in json.loads((folder / "summary.json").read_text())["objects"]]
    names = [n for n in names if not only or n in only]
    t0, load0 = time.perf_counter(), os.getloadavg()
    rows = []
    for name in names:
        if not (folder / f"{name}.grasps.json").exists():
            rows.append({"name": name, "candidates": 0, "error": "no grasp file"})
            continue
        rows.append(eval_object(folder, name, m, eval_seed, noise))
        print(name, rows[-1].get("seconds"), round(os.getloadavg()[0], 2), flush=True)
    first = next((folder / f"{n}.results.json" for n in names if (folder / f"{n}.results.json").exists()), None)
    settings = json.loads(first.read_text())["batch"]["settings"] if first else {}
    validation = settings.get("validate") or {}
    config = heldout_config(validation, m, eval_seed, noise, _friction(settings)) if validation else None
    result = {"format": "opgrasp.heldout_eval/1", "folder": str(folder), "m": int(m), "noise": noise,
              "eval_seed": None if config is None else int(config.seed),
              "validation_seed": validation.get("seed"),
              "heldout_config": None if config is None else
              config_to_dict(config),
              "pooled": pooled(rows), "objects": rows,
              "wall_seconds": round(time.perf_counter() - t0, 1),
              "load_start": [round(x, 2) for x in load0], "load_end": [round(x, 2) for x in os.getloadavg()],
              "machine": machine_info()}
    write_json_atomic(out, result)
    return result


def table(result: dict) -> str:
    p = result["pooled"]
    lines = [f"| order | top-1 (of {p['objects']}) | top-1 (of the {p['covered']} with grasps) | top-10 (mean over "
             f"the {p['covered']}) | unperturbed top-1 / top-10 (covered) |", "| --- | ---: | ---: | ---: | ---: |"]
    for label in ORDERS:
        h, u = p[f"{label}_heldout"], p[f"{label}_unperturbed"]
        lines.append(f"| {label} | {100 * h['top1_all']:.1f} % | {100 * h['top1_covered']:.1f} % | "
                     f"{100 * h['top10_covered']:.1f} % | {100 * u['top1_covered']:.1f} % / "
                     f"{100 * u['top10_covered']:.1f} % |")
    return "\n".join(lines)


def object_table(result: dict) -> str:
    """Per object: held-out top-1 / top-10 of each order (and the unperturbed top-10 of each)."""
    def cell(r, label):
        h = r[label]
        return f"{100 * h['top1']:.0f} / {100 * h['top10']:.0f} % ({100 * h['unperturbed']['top10']:.0f} %)"
    lines = ["| object | candidates | planner | gate | off |", "| --- | ---: | ---: | ---: | ---: |"]
    for r in result["objects"]:
        cells = [cell(r, x) if r.get(x) else "–" for x in ORDERS]
        lines.append(f"| {r['name']} | {r['candidates']} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("folder", type=Path, nargs="?", help="a batch folder made with --validate")
    p.add_argument("-o", "--out", type=Path)
    p.add_argument("--table", type=Path, help="print the tables of a finished OUT.json and stop")
    p.add_argument("-m", type=int, default=8, help="held-out perturbations per evaluated grasp")
    p.add_argument("--eval-seed", type=int, help="seed of the held-out draws (default: validation seed + 1)")
    p.add_argument("--only", help="comma-separated object names")
    p.add_argument("--noise", choices=("full", "pose"), default="full",
                   help="full: pose, friction and mass as validation draws them; pose: the hand-pose error "
                        "alone, at the simulator's friction and the object's mass")
    args = p.parse_args(argv)
    if args.table:
        result = json.loads(args.table.read_text())
        return print(table(result) + "\n\n" + object_table(result))
    if args.folder is None or args.out is None:
        p.error("FOLDER and -o OUT are needed (or --table OUT.json)")
    result = run(args.folder, args.out, args.m, args.eval_seed, args.only.split(",") if args.only else None,
                 args.noise)
    print(table(result))


if __name__ == "__main__":
    main()
