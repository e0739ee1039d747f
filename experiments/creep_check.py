"""How much of the accepted grasps' failure is MuJoCo's friction creep (issue 9, a diagnostic).

MuJoCo's soft friction creeps under any sustained load (/work/shared/MUJOCO_NOTES.md section 1;
a pad on a rounded face holds through one contact's torsion, which creeps the most). This plans
every object as `opgrasp compare` does (both planners, table at z = 0, seed 0) and simulates every
accepted grasp once (table protocol) with the default physics and with `noslip_iterations`,
which enforces the friction constraints without the creep; the planners' grasps are the same.
`--torsional R,R`: also with the pads' torsional friction coefficient R (m; PhysicsConfig.friction's
second entry), the other lever on the same slips: a rigid plate touches a
rounded face at one contact, whose torsional row both caps its torque at mu N R and sets how
soft (how fast creeping) that row is.

    python -m opgrasp.experiments.creep_check everyday -o ROWS.json [--objects a,b] [--noslip 3]
        [--torsional 0.002,0.003]      (--noslip 0: no noslip variant)
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time


def object_outcomes(obj, noslip: int, planners=("paper", "antipodal"), seed: int = 0, torsional=()) -> dict:
    """{planner: {"default": [outcome...], "noslip": [...], "torsional=R": [...]}} for every accepted
    grasp ("noslip" where noslip > 0)."""
    from opgrasp.batch import planner_config
    from opgrasp.planner.antipodal import plan_antipodal
    from opgrasp.planner.cloud import sample_cloud
    from opgrasp.planner.config import SamplingConfig
    from opgrasp.planner.gripper import load_gripper
    from opgrasp.planner.pipeline import plan
    from opgrasp.sim import resolve, simulate
    from opgrasp.sim.config import with_torsional
    gripper = load_gripper("plate")
    sampling = SamplingConfig(points_count=obj.points_count or SamplingConfig().points_count)
    base = resolve(None, gripper)
    out = {}
    for planner in planners:
        config = planner_config(planner, seed=seed, support=True)
        if planner == "paper":
            grasps = plan(obj, gripper=gripper, config=config, sampling=sampling, seed=seed).grasps
        else:
            grasps = plan_antipodal(sample_cloud(obj.mesh, sampling, seed=seed), gripper, config=config, seed=seed)
        variants = [("default", base)]
        if noslip > 0:
            variants.append(("noslip", dataclasses.replace(base, noslip_iterations=noslip)))
        variants += [(f"torsional={r:g}", with_torsional(base, r)) for r in torsional]
        out[planner] = {label: ([t["outcome"] for t in simulate(grasps, obj, gripper, phys, protocol="table")]
                                if len(grasps) else [])
                        for label, phys in variants}
    return out


def main(argv=None) -> int:
    from opgrasp.batch import _load, resolve_objects
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("spec")
    ap.add_argument("-o", "--out", required=True)
    ap.add_argument("--objects", help="comma-separated names (default: all)")
    ap.add_argument("--noslip", type=int, default=3, help="noslip iterations (MUJOCO_NOTES: 2-3 for holds; 0: none)")
    ap.add_argument("--torsional", default="", help="comma-separated torsional coefficients (m) to try as well")
    a = ap.parse_args(argv)
    try:
        torsional = [float(v) for v in a.torsional.split(",") if v.strip()]
    except ValueError:
        raise SystemExit(f"error: --torsional takes numbers in metres like 0.002,0.003, got {a.torsional!r}") from None
    if any(r < 0 for r in torsional) or a.noslip < 0:
        raise SystemExit("error: --torsional and --noslip must be >= 0")
    names = set(a.objects.split(",")) if a.objects else None
    rows, t0, c0 = {}, time.perf_counter(), time.process_time()
    for name, ref in resolve_objects(a.spec):
        if names is not None and name not in names:
            continue
        rows[name] = object_outcomes(_load(ref, None), a.noslip, torsional=torsional)
        share = {p: {k: (sum(o == "lifted" for o in v) / len(v) if v else None) for k, v in d.items()}
                 for p, d in rows[name].items()}
        print(name, json.dumps(share), f"({time.perf_counter() - t0:.0f} s)", flush=True)
    with open(a.out, "w") as fh:
        json.dump({"set": a.spec, "noslip_iterations": a.noslip, "torsional": torsional, "objects": rows,
                   "wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0}, fh)
    return 0


if __name__ == "__main__":
    sys.exit(main())
