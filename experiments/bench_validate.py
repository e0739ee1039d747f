"""Validation benchmark: K x N perturbed trials per object, rollout engine vs the per-step reference.

Per object (planned with seed 0; its K best candidates under the N perturbations of seed 0):
- `step`: the previous implementation, `trial.run_trial` per trial on one compiled scene;
- `rollout_1`, `rollout_2`: sim/rollout.py with 1 and 2 threads, wall time from the call
  (scene build, model copies and thread pool start included), run back to back in the same
  round, in alternating order (1, 2 then 2, 1), so both see the same load; issue 12's goals
  (`goals`, `goals_met`): 2 threads >= 1.8x one thread counting start-up, and K x N trials in
  <= 1.5 s per object on 2 threads (medians over rounds);
- `limit`: the same trials with one `mj_step(nstep=...)` call per phase and no sampling (the
  engine's own speed), measured right before and after the engines in each round, in the same
  process, so that `fraction_of_limit` cancels most of the machine's load; the medians over
  rounds are reported; `hardware_2proc_scaling`: two processes stepping at once against one
  (what the machine gives to a second core at that moment);
- agreement: outcomes of `rollout` and `step` on the same seeded trials.
Process CPU time is recorded beside wall time: under load it is the steadier measure of one
core's work (`cpu_fraction_of_limit`, `cpu_seconds_per_object`).
`os.getloadavg()` is recorded with every number: the machine is shared, numbers are under load.

Run: python -m opgrasp.experiments.bench_validate [--objects box,cylinder,MESH.stl] [-k 20] [-n 8] [-o PATH]
     [--baseline REV [--baseline-only] [--baseline-python PY]]   (HEAD's rollout engines against
     revision REV's, each in a fresh interpreter, rounds alternating; outcomes compared trial by
     trial: `against_baseline`; PY runs the baseline side, e.g. another MuJoCo release's venv)
     [--warp | --warp-only] [--warp-worlds 160,1024,8192] [--warp-device cuda:0]   (the [gpu] extra)
     python -m opgrasp.experiments.bench_validate --adaptive assets/objects/everyday   (the adaptive rule's
     cost against the fixed 20 x 8 per object: bench_validate_adaptive.json)
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from opgrasp.machine import machine_info


GOALS = {"speedup_2_threads_incl_startup": 1.8, "seconds_per_object_2_threads": 1.5}


def _load(ref: str):
    from opgrasp.planner.objects import resolve_object
    return resolve_object(ref)


def _trials(ref: str, k: int, n: int):
    """The object, gripper and flattened (K*N) perturbed poses, friction and mass factors."""
    from opgrasp.planner.cloud import sample_cloud
    from opgrasp.planner.config import SamplingConfig
    from opgrasp.planner.gripper import load_gripper
    from opgrasp.planner.pipeline import plan_cloud
    from opgrasp.sim.validate import ValidationConfig, draw_perturbations, perturbed_poses
    obj, gripper = _load(ref), load_gripper()
    sampling = SamplingConfig(points_count=obj.points_count or SamplingConfig().points_count)
    grasps = plan_cloud(sample_cloud(obj.mesh, sampling, seed=0), gripper).grasps
    k = min(k, len(grasps))
    pert = draw_perturbations(ValidationConfig(trials=n, seed=0))
    poses = perturbed_poses(grasps.poses[:k], pert).reshape(k * n, 4, 4)
    return obj, gripper, poses, np.tile(pert.friction, k), np.tile(pert.mass_scale, k)


def _limit(ref: str, k: int, n: int) -> dict:
    """The engine's own speed on these trials: one mj_step call per phase, no sampling."""
    from opgrasp.sim import PhysicsConfig, build_scene, run_trial
    from opgrasp.sim.trial import perturbed, settle
    obj, gripper, poses, mu, mass = _trials(ref, k, n)
    raw = dataclasses.replace(PhysicsConfig(), record_every=10**9, record_every_held=10**9)
    scene = build_scene(obj, gripper, raw, "table")
    settle(scene)
    steps, t0, c0 = 0, time.perf_counter(), time.process_time()
    for p, f, s in zip(poses, mu, mass):
        with perturbed(scene, float(f), float(s)):
            steps += int(round(run_trial(scene, p).sim_seconds / raw.timestep))
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {"seconds": wall, "cpu_seconds": cpu, "trials_per_second": len(poses) / wall,
            "steps_per_second": steps / wall, "steps_per_cpu_second": steps / cpu,
            "steps_per_trial": steps / len(poses), "load": os.getloadavg()}


def _limit_worker(args):
    return _limit(*args)


def _validation_scene(build) -> dict:
    """The rollout scene's options as validation sets them (sim/validate.py): no frame sensors, the
    sensors computed at the samples only, where the revision being timed (a --baseline worker's)
    has the option."""
    import inspect
    params = inspect.signature(build).parameters
    return {name: value for name, value in (("frame_sensors", False), ("sample_sensors", True)) if name in params}


def _validation_run(run) -> dict:
    """`run_trials` options as validation sets them: trials fixed at the squeeze's end stop there,
    where the revision being timed has the option (issue 12, round 5)."""
    import inspect
    return {"early_stop": True} if "early_stop" in inspect.signature(run).parameters else {}


def _engine(name: str, obj, gripper, poses, mu, mass) -> tuple[list[str], dict]:
    from opgrasp.sim.batch import trial_result
    from opgrasp.sim.rollout import build_rollout_scene, run_trials
    from opgrasp.sim.scene import build_scene
    from opgrasp.sim.trial import perturbed, settle
    import resource
    load0 = os.getloadavg()
    faults0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    t0, c0, m0 = time.perf_counter(), time.process_time(), time.thread_time()
    if name == "step":
        scene = build_scene(obj, gripper, None, "table")
        settle(scene)
        out = []
        for p, f, s in zip(poses, mu, mass):
            with perturbed(scene, float(f), float(s)):
                out.append(trial_result(scene, p)["outcome"])
    else:
        scene = build_rollout_scene(obj, gripper, None, "table", **_validation_scene(build_rollout_scene))
        out = [r["outcome"] for r in run_trials(scene, poses, friction=mu, mass_scale=mass,
                                                threads=int(name.split("_")[1]), **_validation_run(run_trials))]
    wall, cpu, main_cpu = time.perf_counter() - t0, time.process_time() - c0, time.thread_time() - m0
    # Load-independent measures of what runs beside the stepping: this thread's CPU (scene
    # build, preparing and judging trials) and the page faults of fresh memory.
    return out, {"seconds": wall, "cpu_seconds": cpu, "main_thread_cpu_seconds": main_cpu,
                 "minor_page_faults": resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults0,
                 "trials_per_second": len(poses) / wall, "load_before": load0, "load_after": os.getloadavg()}


def bench_object(ref: str, k: int, n: int, rounds: int) -> dict:
    """`rounds` x (limit, step, rollout_1, rollout_2, limit); ratios per round, then the median."""
    obj, gripper, poses, mu, mass = _trials(ref, k, n)
    _engine("rollout_1", obj, gripper, poses[:4], mu[:4], mass[:4])      # warm caches (coacd, imports)
    outcomes, runs = {}, []
    for _ in range(rounds):
        run = {"limit_before": _limit(ref, k, n)}
        pair = ("rollout_1", "rollout_2") if len(runs) % 2 == 0 else ("rollout_2", "rollout_1")
        run["order"] = ["step", *pair]
        for name in run["order"]:
            outcomes[name], run[name] = _engine(name, obj, gripper, poses, mu, mass)
        run["limit_after"] = _limit(ref, k, n)
        limit = 0.5 * (run["limit_before"]["trials_per_second"] + run["limit_after"]["trials_per_second"])
        r1, r2, st = (run[x]["trials_per_second"] for x in ("rollout_1", "rollout_2", "step"))
        climit = 0.5 * (run["limit_before"]["cpu_seconds"] + run["limit_after"]["cpu_seconds"])
        run.update(fraction_of_limit_rollout_1=r1 / limit, fraction_of_limit_step=st / limit,
                   speedup_rollout_1_vs_step=r1 / st, speedup_2_threads_incl_startup=r2 / r1,
                   cpu_fraction_of_limit_rollout_1=climit / run["rollout_1"]["cpu_seconds"],
                   cpu_fraction_of_limit_step=climit / run["step"]["cpu_seconds"],
                   cpu_ratio_2_threads_to_1=run["rollout_2"]["cpu_seconds"] / run["rollout_1"]["cpu_seconds"])
        runs.append(run)
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(2, mp_context=ctx) as pool:
        pair = list(pool.map(_limit_worker, [(ref, k, n), (ref, k, n)]))
    single = _limit(ref, k, n)
    limit2 = sum(p["trials_per_second"] for p in pair)
    agree = sum(a == b for a, b in zip(outcomes["step"], outcomes["rollout_1"]))
    same_threads = sum(a == b for a, b in zip(outcomes["rollout_1"], outcomes["rollout_2"]))
    med = (lambda key: float(np.median([r[key] for r in runs])))
    secs = (lambda name: float(np.median([r[name]["seconds"] for r in runs])))
    return {"trials": len(poses), "k": len(poses) // n, "n": n, "rounds": runs,
            "outcomes_step": {o: outcomes["step"].count(o) for o in sorted(set(outcomes["step"]))},
            "agree_rollout_vs_step": agree, "agree_1_vs_2_threads": same_threads,
            "median_fraction_of_limit_rollout_1": med("fraction_of_limit_rollout_1"),
            "median_fraction_of_limit_step": med("fraction_of_limit_step"),
            "median_speedup_rollout_1_vs_step": med("speedup_rollout_1_vs_step"),
            "median_speedup_2_threads_incl_startup": med("speedup_2_threads_incl_startup"),
            "median_cpu_fraction_of_limit_rollout_1": med("cpu_fraction_of_limit_rollout_1"),
            "median_cpu_fraction_of_limit_step": med("cpu_fraction_of_limit_step"),
            "median_cpu_ratio_2_threads_to_1": med("cpu_ratio_2_threads_to_1"),
            "median_cpu_seconds_per_object": {n: float(np.median([r[n]["cpu_seconds"] for r in runs]))
                                              for n in ("step", "rollout_1", "rollout_2")},
            "hardware_2proc_scaling": {"two_processes_trials_per_second": limit2,
                                       "one_process_trials_per_second": single["trials_per_second"],
                                       "ratio": limit2 / single["trials_per_second"], "runs": pair + [single]},
            "median_seconds_per_object": {"step_1core": secs("step"), "rollout_1core": secs("rollout_1"),
                                          "rollout_2threads": secs("rollout_2")},
            "goals_met": {"speedup_2_threads_incl_startup": med("speedup_2_threads_incl_startup") >= GOALS["speedup_2_threads_incl_startup"],
                          "seconds_per_object_2_threads": secs("rollout_2") <= GOALS["seconds_per_object_2_threads"]}}


def worker(args: dict) -> dict:
    """`--worker` mode: the rollout engines of whichever `opgrasp` this interpreter imports (the
    current tree or a baseline revision, experiments/legacy.py) on one object's trials."""
    obj, gripper, poses, mu, mass = _trials(args["ref"], args["k"], args["n"])
    _engine("rollout_1", obj, gripper, poses[:4], mu[:4], mass[:4])      # warm caches (coacd, imports)
    out = {"opgrasp_file": __import__("opgrasp").__file__, "mujoco": __import__("mujoco").__version__}
    for name in args["engines"]:
        outcomes, out[name] = _engine(name, obj, gripper, poses, mu, mass)
        out[name]["outcomes"] = outcomes
    return out


def against_baseline(ref: str, k: int, n: int, rounds: int, baseline: str, baseline_python: str | None = None) -> dict:
    """The rollout engines of the committed HEAD and of revision `baseline`, each in a fresh
    interpreter (experiments/legacy.py), rounds alternating which side goes first so both see the
    same load; medians over rounds, and whether every trial's outcome is the same on both sides.
    `baseline_python`: the baseline side's interpreter (e.g. a venv with another MuJoCo release)."""
    from opgrasp.experiments.legacy import git_revision, legacy_package, run_worker
    head = git_revision("HEAD")        # named now: a commit made while the rounds run is not this side
    sides = {"current": legacy_package(head), "baseline": legacy_package(baseline)}
    python = {"current": None, "baseline": baseline_python}
    args = {"ref": ref, "k": k, "n": n, "engines": ["rollout_1", "rollout_2"]}
    runs = {side: [] for side in sides}
    for r in range(rounds):
        for side in (("current", "baseline") if r % 2 == 0 else ("baseline", "current")):
            runs[side].append(run_worker(Path(__file__), args, sides[side], python=python[side]))
    med = (lambda side, engine, key: float(np.median([row[engine][key] for row in runs[side]])))
    out = {"revisions": {"current": head, "baseline": git_revision(baseline)},
           "mujoco": {side: rows[0].get("mujoco") for side, rows in runs.items()},
           "opgrasp_files": {side: rows[0]["opgrasp_file"] for side, rows in runs.items()}}
    for side in sides:
        out[side] = {engine: {"median_seconds": med(side, engine, "seconds"),
                              "median_cpu_seconds": med(side, engine, "cpu_seconds"),
                              "median_main_thread_cpu_seconds": med(side, engine, "main_thread_cpu_seconds"),
                              "median_minor_page_faults": med(side, engine, "minor_page_faults"),
                              "seconds": [row[engine]["seconds"] for row in runs[side]],
                              "load_before": [row[engine]["load_before"] for row in runs[side]]}
                     for engine in args["engines"]}
        out[side]["speedup_2_threads_incl_startup"] = (out[side]["rollout_1"]["median_seconds"]
                                                       / out[side]["rollout_2"]["median_seconds"])
    out["speedup_vs_baseline"] = {engine: out["baseline"][engine]["median_seconds"] / out["current"][engine]["median_seconds"]
                                  for engine in args["engines"]}
    first = {side: rows[0] for side, rows in runs.items()}
    out["same_outcomes"] = {engine: sum(a == b for a, b in zip(first["current"][engine]["outcomes"],
                                                               first["baseline"][engine]["outcomes"]))
                            for engine in args["engines"]}
    out["trials"] = len(first["current"]["rollout_1"]["outcomes"])
    out["goals_met_current"] = {
        "speedup_2_threads_incl_startup": out["current"]["speedup_2_threads_incl_startup"] >= GOALS["speedup_2_threads_incl_startup"],
        "seconds_per_object_2_threads": out["current"]["rollout_2"]["median_seconds"] <= GOALS["seconds_per_object_2_threads"]}
    return out


def agreement(refs: list[str], k: int, n: int) -> dict:
    """Outcomes of rollout vs the per-step reference on seeded perturbed trials, both protocols."""
    from opgrasp.sim.rollout import build_rollout_scene, run_trials
    from opgrasp.sim.batch import trial_result
    from opgrasp.sim.trial import perturbed, settle
    out = {}
    for ref in refs:
        obj, gripper, poses, mu, mass = _trials(ref, k, n)
        for protocol in ("table", "float"):
            scene = build_rollout_scene(obj, gripper, None, protocol)
            fast = [r["outcome"] for r in run_trials(scene, poses, friction=mu, mass_scale=mass)]
            if protocol == "table":
                settle(scene)
            slow = []
            for p, f, s in zip(poses, mu, mass):
                with perturbed(scene, float(f), float(s)):
                    slow.append(trial_result(scene, p)["outcome"])
            pairs = {}
            for a, b in zip(slow, fast):
                pairs[f"{a}->{b}"] = pairs.get(f"{a}->{b}", 0) + 1
            out[f"{ref}/{protocol}"] = {"trials": len(poses), "agree": sum(a == b for a, b in zip(slow, fast)),
                                        "reference_to_rollout": pairs}
            print(ref, protocol, out[f"{ref}/{protocol}"], flush=True)
    return out


def bench_warp(ref: str, k: int, n: int, worlds: list[int], device: str | None) -> dict:
    """The Warp engine (sim/warp_batch.py) on the same trials: agreement with rollout, and
    throughput with the trials tiled to `worlds` worlds (first call includes kernel compilation)."""
    import warp as wp
    from opgrasp.sim.rollout import build_rollout_scene, run_trials
    from opgrasp.sim.warp_batch import run_trials_warp
    obj, gripper, poses, mu, mass = _trials(ref, k, n)
    scene = build_rollout_scene(obj, gripper, None, "table")
    ref_out = [r["outcome"] for r in run_trials(scene, poses, friction=mu, mass_scale=mass)]
    t0 = time.perf_counter()
    warp_out = [r["outcome"] for r in run_trials_warp(scene, poses, friction=mu, mass_scale=mass, device=device)]
    first = time.perf_counter() - t0
    row = {"device": str(wp.get_device(device)), "trials": len(poses), "first_call_seconds": first,
           "agree_warp_vs_rollout": sum(a == b for a, b in zip(ref_out, warp_out)),
           "outcomes_warp": {o: warp_out.count(o) for o in sorted(set(warp_out))},
           "outcomes_rollout": {o: ref_out.count(o) for o in sorted(set(ref_out))}, "worlds": {}}
    for w in worlds:
        reps = -(-w // len(poses))
        tile = (lambda a: np.concatenate([a] * reps)[:w])
        load0 = os.getloadavg()
        t0 = time.perf_counter()
        run_trials_warp(scene, tile(poses), friction=tile(mu), mass_scale=tile(mass), device=device)
        wall = time.perf_counter() - t0
        row["worlds"][str(w)] = {"seconds": wall, "trials_per_second": w / wall, "load_before": load0,
                                 "load_after": os.getloadavg()}
    return row


def bench_adaptive(spec: str, seed: int = 0) -> dict:
    """What the adaptive rule costs (sim/validate.py, ValidationConfig's defaults) against the fixed
    K = 20 x N = 8, per object of a batch spec planned as `opgrasp batch` plans it (table, seed):
    candidates and trials run, wall and process CPU seconds, both in the same process one after
    the other (the machine's load at each is recorded)."""
    from opgrasp.batch import _load, batch_settings, planner_config, resolve_objects
    from opgrasp.planner.config import SamplingConfig
    from opgrasp.planner.gripper import load_gripper
    from opgrasp.planner.pipeline import plan
    from opgrasp.sim.validate import ValidationConfig, validate
    settings, gripper = batch_settings(seed=seed), load_gripper()
    rows = {}
    for name, ref in resolve_objects(spec):
        obj = _load(ref, None)
        sampling = SamplingConfig(points_count=obj.points_count or SamplingConfig().points_count)
        try:
            grasps = plan(obj, gripper=gripper, config=planner_config("paper", seed=seed, support=True),
                          sampling=sampling, seed=seed).grasps
        except Exception:   # noqa: BLE001  (an object the planner refuses costs nothing to validate)
            continue
        if not len(grasps):
            continue
        row = {"candidates": len(grasps)}
        for label, cfg in (("fixed_20x8", ValidationConfig(seed=seed, max_candidates=20)),
                           ("adaptive", ValidationConfig(seed=seed))):
            load0, t0, c0 = os.getloadavg()[0], time.perf_counter(), time.process_time()
            v = validate(grasps, obj, gripper, cfg, protocol=settings["protocol"])
            row[label] = {"validated": len(v.trials), "trials": int(v.trials.sum()),
                          "seconds": time.perf_counter() - t0, "cpu_seconds": time.process_time() - c0,
                          "load_before": load0, "load_after": os.getloadavg()[0]}
        rows[name] = row
        print(name, json.dumps(row), flush=True)
    mean = (lambda label, key: float(np.mean([r[label][key] for r in rows.values()])))
    return {"objects": rows, "config": dataclasses.asdict(ValidationConfig(seed=seed)),
            "mean": {label: {key: mean(label, key) for key in ("validated", "trials", "seconds", "cpu_seconds")}
                     for label in ("fixed_20x8", "adaptive")},
            "objects_with_grasps": len(rows)}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--objects", default="box,cylinder,assets/objects/everyday/l_bracket.stl")
    ap.add_argument("-k", type=int, default=20)
    ap.add_argument("-n", type=int, default=8)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--agreement", default="", help="objects for the rollout/reference agreement run "
                    "(K=40 x N=4, both protocols), e.g. box,cylinder,box-quadric,stacked-cylinders")
    ap.add_argument("--warp", action="store_true", help="also the Warp engine (needs the [gpu] extra)")
    ap.add_argument("--warp-only", action="store_true", help="only the Warp engine (skip the CPU engines)")
    ap.add_argument("--warp-worlds", default="160,1024,8192", help="worlds per Warp batch to time")
    ap.add_argument("--warp-device", default=None, help="Warp device (default: Warp's, a GPU when present)")
    ap.add_argument("--adaptive", default="", help="a batch spec (e.g. assets/objects/everyday): only the "
                    "adaptive rule's cost against the fixed 20 x 8, written to bench_validate_adaptive.json")
    ap.add_argument("--baseline", default="", help="git revision whose rollout engine to time against the "
                    "committed HEAD's, each in a fresh interpreter, rounds alternating (written under 'against_baseline')")
    ap.add_argument("--baseline-only", action="store_true", help="only the comparison with --baseline")
    ap.add_argument("--baseline-python", default=None, help="the baseline side's interpreter (e.g. a venv "
                    "with mujoco==4.0.1, to time MuJoCo releases on the same trials; --baseline HEAD)")
    ap.add_argument("-o", "--out", default="experiments/results/bench_validate.json")
    argv = __import__("sys").argv[1:] if argv is None else argv
    if argv[:1] == ["--worker"]:
        print(json.dumps(worker(json.loads(argv[1]))))
        return {}
    args = ap.parse_args(argv)
    if args.adaptive:
        res = {"machine": machine_info(), "cores_available": len(os.sched_getaffinity(0)), "spec": args.adaptive,
               "note": "shared machine: every number is under load (load_before/after per run)",
               **bench_adaptive(args.adaptive)}
        apath = Path(args.out).with_name(Path(args.out).stem + "_adaptive.json")
        apath.parent.mkdir(parents=True, exist_ok=True)
        apath.write_text(json.dumps(res, indent=1) + "\n")
        print(json.dumps(res["mean"]))
        return res
    out = {"machine": machine_info(), "cores_available": len(os.sched_getaffinity(0)),
           "note": "shared machine (8 engineers on 2 cores): every number is under load; compare within a row",
           "protocol": "table", "k": args.k, "n": args.n, "goals": GOALS, "load_before": os.getloadavg(), "objects": {}}
    for ref in args.objects.split(","):
        if args.baseline:
            out.setdefault("against_baseline", {})[ref] = row = against_baseline(ref, args.k, args.n, args.rounds,
                                                                                args.baseline, args.baseline_python)
            print(ref, "against", args.baseline, json.dumps({k: v for k, v in row.items() if k not in ("current", "baseline")}),
                  {side: {e: {k: round(row[side][e][f"median_{k}"], 3) for k in
                              ("seconds", "cpu_seconds", "main_thread_cpu_seconds", "minor_page_faults")}
                          for e in ("rollout_1", "rollout_2")} for side in ("current", "baseline")}, flush=True)
        if not args.warp_only and not args.baseline_only:
            out["objects"][ref] = bench_object(ref, args.k, args.n, args.rounds)
            print(ref, json.dumps({k: v for k, v in out["objects"][ref].items()
                                   if k not in ("rounds", "hardware_2proc_scaling")}), flush=True)
        if args.warp or args.warp_only:
            worlds = [int(w) for w in args.warp_worlds.split(",") if w]
            out.setdefault("warp", {})[ref] = bench_warp(ref, args.k, args.n, worlds, args.warp_device)
            print(ref, "warp", json.dumps(out["warp"][ref]), flush=True)
    if args.agreement:     # its own file, so a timing rerun keeps it
        agree = {"machine": out["machine"], "k": 40, "n": 4, "load_before": os.getloadavg(),
                 "objects": agreement(args.agreement.split(","), 40, 4), "load_after": os.getloadavg()}
        agree["agree"] = sum(v["agree"] for v in agree["objects"].values())
        agree["trials"] = sum(v["trials"] for v in agree["objects"].values())
        apath = Path(args.out).with_name(Path(args.out).stem + "_agreement.json")
        apath.write_text(json.dumps(agree, indent=1) + "\n")
    out["load_after"] = os.getloadavg()
    path = Path(args.out)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=1) + "\n")
    for ref, row in out["objects"].items():
        print(f"{ref}: 1 thread {row['median_seconds_per_object']['rollout_1core']:.2f} s, 2 threads "
              f"{row['median_seconds_per_object']['rollout_2threads']:.2f} s (x{row['median_speedup_2_threads_incl_startup']:.2f}"
              f" counting start-up; the machine gave x{row['hardware_2proc_scaling']['ratio']:.2f} to two processes); "
              f"goals met {row['goals_met']}")
    return out


if __name__ == "__main__":
    main()
