"""Speed work's safety net: does a change leave every plan as it was? Digests of the committed HEAD's
plans against revision REV's, each side in a fresh interpreter (`experiments/legacy.py`).

    python -m opgrasp.experiments.plan_digests --baseline REV [-o experiments/results/plan_digests.json]

Plans every builtin object and every everyday mesh with both presets (everyday default, paper),
with and without the table under it, seed 0, twice: keeping the rejected poses (`keep_rejected=True`:
every pose rounded to 1e-9 m, both contact areas and the score of every pose to 1e-12, every pose's
reason) and as `plan` returns them by default (the accepted grasps' poses, scores, areas and hold
margins, bit for bit). The JSON lists both sides' digests, the plans that differ and `identical`
(true when none does). A plan that raises is recorded by its message.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path


def _digest(grasps) -> str:
    import numpy as np
    h = hashlib.sha256(np.round(grasps.poses, 9).tobytes())
    h.update(np.round(grasps.contact_areas, 12).tobytes())
    h.update(np.round(grasps.scores, 12).tobytes())
    h.update("|".join(map(str, grasps.reasons)).encode())
    return h.hexdigest()[:16]


def _exact(result) -> str:
    g = result.grasps
    h = hashlib.sha256(g.poses.tobytes() + g.scores.tobytes() + g.contact_areas.tobytes())
    if result.hold is not None:
        h.update(result.hold.tobytes())
    return h.hexdigest()[:16]


def worker(args: dict) -> dict:
    """{plan name: [pose count, digest] or an error message} with whichever `opgrasp` is imported."""
    import opgrasp
    from opgrasp.planner.config import PlannerConfig
    from opgrasp.planner.objects import builtin_names
    root = Path(args["root"])
    meshes = sorted((root / "assets/objects/everyday").glob("*.stl"))
    inputs = [(name, {"object": name}) for name in builtin_names()] + [(p.stem, {"mesh": str(p)}) for p in meshes]
    out = {}
    for name, source in inputs:
        for preset, config in (("everyday", PlannerConfig()), ("paper", PlannerConfig.paper())):
            for table in (False, True):
                key = f"{name}/{preset}/{'table' if table else 'free'}"
                try:
                    job = opgrasp.plan(**source, config=config, support_below=table, keep_rejected=True, seed=0)
                    out[key] = [len(job.result.grasps), _digest(job.result.grasps)]
                    job = opgrasp.plan(**source, config=config, support_below=table, seed=0)
                    out[key + "/accepted"] = [len(job.result.grasps), _exact(job.result)]
                except Exception as exc:   # noqa: BLE001  (recorded: both sides must fail alike)
                    out[key] = f"{type(exc).__name__}: {exc}"[:200]
    return {"opgrasp_file": opgrasp.__file__, "plans": out}


def main(argv=None) -> dict:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--worker"]:
        print(json.dumps(worker(json.loads(argv[1]))))
        return {}
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", required=True, help="git revision to compare the committed HEAD with")
    ap.add_argument("-o", "--output", type=Path, default=Path("experiments/results/plan_digests.json"))
    args = ap.parse_args(argv)
    from opgrasp.experiments.legacy import ROOT, current_package, git_revision, legacy_package, run_worker
    sides = {side: run_worker(Path(__file__), {"root": str(ROOT)}, package)["plans"]
             for side, package in (("current", current_package()), ("baseline", legacy_package(args.baseline)))}
    cur, base = sides["current"], sides["baseline"]
    differ = sorted(k for k in set(cur) | set(base) if cur.get(k) != base.get(k))
    out = {"format": "opgrasp.plan_digests/1", "revisions": {"current": git_revision("HEAD"), "baseline": args.baseline},
           "plans": len(cur), "identical": not differ, "differ": differ, "current": cur, "baseline": base}
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(out, indent=1) + "\n")
    print(f"{len(cur)} plans, {len(differ)} differ{': ' + ', '.join(differ[:10]) if differ else ''}; wrote {args.output}")
    return out


if __name__ == "__main__":
    main()
