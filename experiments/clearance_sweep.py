"""Does more clearance make low grasps survive the hand-pose error? (issue 9, held out)

On the everyday objects that lie low (thin, flat or small), the validated heads fail out of sample
mostly by a plate touching the table (11-12 of 32 fresh pose draws on the phone and the wrench).
This sweeps one planner setting at a time, `support_margin` (the hand's clearance above the table
after a back-off) and `pregrasp_margin` (the plates' opening beyond the object's width), through
`run_batch(planner_set=...)`, validated as `opgrasp batch` validates, and scores each object's
simulated head under fresh draws of the hand-pose error alone (`--eval-noise pose`).

Run: python -m opgrasp.experiments.clearance_sweep [--objects everyday:phone,...] [--draws 16]
     [--workers 2] [-o experiments/results/everyday/clearance_sweep]
Writes OUT/sweep.json (per setting and object: candidates, held-out top-1 and top-10) and
OUT/sweep.md; each batch's folder stays under OUT/runs/ (summaries only are worth keeping).
"""
from __future__ import annotations

import argparse
from pathlib import Path

LOW = ("phone,wrench,hammer,hex_bar,pebble_4,soap_bar,remote,tuna_can,rock_cluster,toothpaste,donut,"
       "screwdriver,dumbbell")
SWEEPS = {"support_margin": (0.002, 0.004, 0.006), "pregrasp_margin": (0.020, 0.012, 0.008)}


def run(objects: str, draws: int, workers: int, out: Path) -> dict:
    from opgrasp.batch import resolve_objects, run_batch
    refs = resolve_objects(objects)
    rows: dict = {}
    for field, values in SWEEPS.items():
        for value in values:
            summary = run_batch(refs, out / "runs" / f"{field}={value:g}", top=10, validate=20, workers=workers,
                                eval_perturbations=draws, eval_seed=1, eval_noise="pose",
                                planner_set={field: value})
            rows.setdefault(field, {})[f"{value:g}"] = {
                "overall": {k: summary["overall"].get(k) for k in ("heldout_top1", "heldout_top10", "candidates")},
                "objects": {r["name"]: {"candidates": r["candidates"], "heldout_top1": r.get("heldout_top1"),
                                        "heldout_top10": r.get("heldout_top10")} for r in summary["objects"]}}
    return rows


def markdown(rows: dict, draws: int) -> str:
    lines = [f"Held-out top-1 / top-10 under {draws} fresh hand-pose draws (seed 1), validated heads; "
             "c = candidates after validation.", ""]
    for field, by_value in rows.items():
        values = list(by_value)
        lines += [f"## {field} (m)", "", "| object | " + " | ".join(values) + " |", "|---|" + "---|" * len(values)]
        names = list(next(iter(by_value.values()))["objects"])
        for name in names + ["**mean**"]:
            cells = []
            for v in values:
                r = by_value[v]["overall"] if name == "**mean**" else by_value[v]["objects"][name]
                t1, t10 = r.get("heldout_top1") or 0.0, r.get("heldout_top10") or 0.0
                cells.append(f"{t1:.2f} / {t10:.2f}" + ("" if name == "**mean**" else f" (c {r['candidates']})"))
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", default=f"everyday:{LOW}")
    ap.add_argument("--draws", type=int, default=16)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("-o", "--out", default="experiments/results/everyday/clearance_sweep")
    a = ap.parse_args(argv)
    if a.draws < 1:
        raise SystemExit("error: --draws must be >= 1")
    from opgrasp.machine import machine_info
    from opgrasp.planner.grasps import write_json_atomic, write_text_atomic
    out = Path(a.out)
    rows = run(a.objects, a.draws, a.workers, out)
    write_json_atomic(out / "sweep.json", {"objects": a.objects, "draws": a.draws, "sweeps": rows,
                                           "machine": machine_info()})
    write_text_atomic(out / "sweep.md", markdown(rows, a.draws))
    print(markdown(rows, a.draws))
    return rows


if __name__ == "__main__":
    main()
