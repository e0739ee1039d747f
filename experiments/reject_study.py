"""Which validated grasps to drop (issue 9): the unperturbed outcome against the perturbed trials.

Reads validated batch folders (`opgrasp batch SET --validate 20 -o DIR`): every validated grasp
of every object, its perturbed success p (the share of its N - 1 perturbed trials that lifted; the
unperturbed trial 0 left out) and its unperturbed outcome (trial 0: the planned pose at the
object's own mass and the physics' friction, the simulation `opgrasp compare` scores a grasp by).
Tabulates the share of grasps whose unperturbed trial lifts per value of p, and what a bar on p
(`ValidationConfig.reject_below`) keeps: the validated grasps left, and how many of them lift
unperturbed (mean over objects and pooled), with the last-grasp rule of `sim/validate.py`.

    python -m opgrasp.experiments.reject_study DIR [DIR ...] [-o OUT.json]

The bar is chosen on random_urdfs folders (experiments/results/validate_reject/README.md) and
scored on the everyday set by `opgrasp compare`.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

BARS = (0.0, 1 / 7, 2 / 7, 3 / 7, 4 / 7, 5 / 7)


def folder_rows(folder: Path) -> list[dict]:
    """One row per validated grasp (kept or rejected) of every grasp file in `folder`."""
    rows = []
    for path in sorted(Path(folder).glob("*.grasps.json")):
        data = json.loads(path.read_text())
        val = data.get("validation")
        if not val:
            continue
        nominal = val["config"]["nominal"] != "off"
        grasps = data["grasps"] + val.get("rejected", [])
        for g in grasps:
            if "trials" not in g:
                continue
            lifted = int(g["outcomes"].get("lifted", 0))
            first = g.get("unperturbed_outcome")
            perturbed = g["trials"] - (1 if nominal else 0)
            lifted_p = lifted - (1 if nominal and first == "lifted" else 0)
            rows.append({"set": str(folder), "object": path.name.removesuffix(".grasps.json"),
                         "rank": int(g["planned_rank"]), "p": lifted_p / perturbed if perturbed else float("nan"),
                         "unperturbed": first, "lifted0": first == "lifted"})
    return rows


def by_level(rows: list[dict]) -> list[dict]:
    """Share of grasps whose unperturbed trial lifts, per perturbed success p."""
    p = np.array([r["p"] for r in rows])
    ok = np.array([r["lifted0"] for r in rows])
    out = []
    for level in np.unique(p[np.isfinite(p)]):
        m = np.isclose(p, level)
        out.append({"p": round(float(level), 4), "grasps": int(m.sum()), "lift_unperturbed": float(ok[m].mean())})
    return out


def sweep(rows: list[dict], bars=BARS) -> list[dict]:
    """Per bar: validated grasps kept, and the share of them that lift unperturbed."""
    objects: dict = {}
    for r in rows:
        objects.setdefault((r["set"], r["object"]), []).append(r)
    out = []
    for bar in bars:
        kept_n, lifted_n, rates, dropped = 0, 0, [], 0
        for rs in objects.values():
            p = np.array([r["p"] for r in rs])
            ok = np.array([r["lifted0"] for r in rs])
            keep = ~(np.nan_to_num(p, nan=1.0) < bar - 1e-12)
            if not keep.any():        # the last-grasp rule: the highest p stays (the first of those tied)
                keep[int(np.argmax(np.nan_to_num(p, nan=1.0)))] = True
            dropped += int((~keep).sum())
            kept_n += int(keep.sum())
            lifted_n += int(ok[keep].sum())
            rates.append(float(ok[keep].mean()))
        out.append({"reject_below": round(bar, 4), "kept": kept_n, "dropped": dropped,
                    "lift_unperturbed_mean_over_objects": float(np.mean(rates)),
                    "lift_unperturbed_pooled": lifted_n / max(kept_n, 1)})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("folders", nargs="+", type=Path)
    ap.add_argument("-o", "--output", type=Path)
    args = ap.parse_args(argv)
    rows = [r for f in args.folders for r in folder_rows(f)]
    report = {"folders": [str(f) for f in args.folders], "grasps": len(rows), "by_level": by_level(rows),
              "sweep": sweep(rows)}
    for f in args.folders:
        sub = [r for r in rows if r["set"] == str(f)]
        report[f"by_level:{f.name}"] = by_level(sub)
        report[f"sweep:{f.name}"] = sweep(sub)
    print(json.dumps({k: report[k] for k in ("grasps", "by_level", "sweep")}, indent=1))
    if args.output:
        from opgrasp.planner.grasps import write_json_atomic
        args.output.parent.mkdir(parents=True, exist_ok=True)
        write_json_atomic(args.output, report)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
