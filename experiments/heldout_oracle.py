"""How much better could any order of the validated candidates be? (issue 9)

Over a finished `opgrasp batch ... --validate K` folder: every validated candidate of each object
(the grasp file's first k rows, those with a `robust_success`) runs under M fresh held-out draws
(`sim.batch.heldout_config`, `--noise pose` by default: the hand-pose error alone, at the
simulator's friction and the object's own mass). Per object it reports the held-out top-1 / top-10
of the batch's validated order and of the best order of the same candidates chosen on those very
draws (the "oracle": an upper bound, optimistic because it is selected on the draws it is scored on).
If the oracle is far below a goal, better ranking cannot reach it: the candidates are the limit.

Run: python -m opgrasp.experiments.heldout_oracle FOLDER -o OUT.json [-m 8] [--eval-seed 5] [--noise pose|full]
"""
from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np


def object_rates(folder: Path, grasp_file: Path, m: int, seed: int, noise: str) -> dict | None:
    """Held-out success (M draws) of each validated candidate of one object, in the file's order,
    under the batch's protocol and physics (its results file)."""
    from opgrasp.experiments.heldout_eval import _object
    from opgrasp.planner.config import config_from_dict
    from opgrasp.planner.grasps import read_grasp_file
    from opgrasp.planner.gripper import gripper_from_dict
    from opgrasp.sim import resolve
    from opgrasp.sim.batch import heldout_config, heldout_lifted
    from opgrasp.sim.rollout import build_rollout_scene
    from opgrasp.sim.validate import ValidationConfig

    data, grasps = read_grasp_file(grasp_file)
    k = sum("robust_success" in g for g in data["grasps"])      # validated rows come first
    if k == 0:
        return None
    name = grasp_file.name[: -len(".grasps.json")]
    settings = json.loads((folder / f"{name}.results.json").read_text())["batch"]["settings"]
    gripper = gripper_from_dict(data["gripper"])
    physics = resolve(None, gripper)
    scene = build_rollout_scene(_object(data["object"], name, folder), gripper, physics, settings["protocol"])
    base = config_from_dict(ValidationConfig, data["validation"]["config"])   # its noise distributions
    config = heldout_config(m, seed, base, noise=noise, friction=float(settings["physics"]["friction"][0]))
    rates = heldout_lifted(scene, grasps.subset(np.arange(k)), config).mean(axis=1)
    best = np.sort(rates)[::-1]
    return {"name": name, "validated": k, "heldout": np.round(rates, 6).tolist(),
            "validated_order": {"top1": float(rates[0]), "top10": float(rates[:10].mean())},
            "oracle": {"top1": float(best[0]), "top10": float(best[:10].mean())}}


def run(folder: Path, out: Path, m: int, seed: int, noise: str) -> dict:
    from opgrasp.machine import machine_info
    from opgrasp.planner.grasps import write_json_atomic
    t0 = time.perf_counter()
    rows = []
    for f in sorted(folder.glob("*.grasps.json")):
        row = object_rates(folder, f, m, seed, noise)
        if row:
            rows.append(row)
            print(f"{row['name']}: validated order {row['validated_order']['top1']:.2f} / "
                  f"{row['validated_order']['top10']:.2f}, oracle {row['oracle']['top1']:.2f} / "
                  f"{row['oracle']['top10']:.2f}", flush=True)
    pooled = {order: {t: float(np.mean([r[order][t] for r in rows])) for t in ("top1", "top10")}
              for order in ("validated_order", "oracle")}
    result = {"format": "opgrasp.heldout_oracle/1", "folder": str(folder), "m": int(m), "eval_seed": int(seed),
              "noise": noise, "objects": rows, "pooled": pooled, "wall_seconds": round(time.perf_counter() - t0, 1),
              "load_end": [round(x, 2) for x in os.getloadavg()], "machine": machine_info()}
    write_json_atomic(out, result)
    return result


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("folder", type=Path, help="a batch folder made with --validate (grasp files kept)")
    p.add_argument("-o", "--out", type=Path, required=True)
    p.add_argument("-m", type=int, default=8, help="held-out draws per candidate (default 8)")
    p.add_argument("--eval-seed", type=int, default=5, help="seed of the held-out draws (default 5; "
                   "not the validation's 0 nor the batch evaluation's 1)")
    p.add_argument("--noise", choices=("full", "pose"), default="pose")
    args = p.parse_args(argv)
    r = run(args.folder, args.out, args.m, args.eval_seed, args.noise)["pooled"]
    print(f"pooled over objects: validated order top-1 {r['validated_order']['top1']:.3f} / top-10 "
          f"{r['validated_order']['top10']:.3f}; oracle {r['oracle']['top1']:.3f} / {r['oracle']['top10']:.3f}")


if __name__ == "__main__":
    main()
