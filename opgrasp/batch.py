"""Batches of objects (issue 6): plan and simulate every object, one results file each, resumable.

`run_batch(objects, out_dir, ...)` plans every object (the paper planner or the antipodal
baseline), simulates its grasps in MuJoCo and writes, per object, `NAME.grasps.json` and then
`NAME.results.json`, both atomically. The results file is the completion mark: it carries the
batch settings and the object's summary row, so a rerun after a kill reads finished objects back
(when their settings match and both files are intact) and computes only the rest.

Per object the work is one pure function, `compute_object`, that returns the two files' contents
and the row; the driver alone writes files. The same function runs in-process (one worker), in a
`spawn` process pool (default, over objects) or as a Ray task (`use_ray`), so a Ray cluster needs
no shared file system: objects travel to the workers as `ObjectModel`s, results travel back.

Which grasps are simulated: the first `top` (all when None) and, when `sample` is given, a seeded
uniform sample of `sample` of the remaining ones. `success_all` is then the stratified estimate of
the share of *all* the planner's grasps that lift (exact when every grasp was simulated).

One bad object never stops a batch: an object that cannot be loaded, planned or simulated is a
row with its one-line `error` (and is computed again on the next run). A folder holding a run
with other settings (planner, protocol, sampling, physics, ...) is refused, never overwritten;
stale temporary files of a killed run are removed. Pools die with the run (`sim.batch.worker_pool`).
"""
from __future__ import annotations

import dataclasses
import json
import time
from concurrent.futures import FIRST_COMPLETED, wait
from pathlib import Path

import numpy as np

from opgrasp.errors import OpgraspError
from opgrasp.planner.config import config_from_dict, config_to_dict
from opgrasp.planner.objects import MESH_SUFFIXES

PLANNERS = ("paper", "antipodal")
PRESETS = ("everyday", "paper")     # PlannerConfig() and PlannerConfig.paper(), as `plan --preset`
SUMMARY_FORMAT = "opgrasp.batch/1"
TOP_K = 10                   # the "top-10" column: success of the first 10 grasps
INDEX_FILE = "objects.json"  # a folder's object index (the everyday schema: file, scale, density per name)
RAY_EXTRA = "pip install -e .[ray]"


# ----------------------------------------------------------------------------------- objects
def resolve_objects(spec: str) -> list[tuple[str, str]]:
    """Object references of a batch: (name, ref) with ref `builtin:NAME`, `everyday:NAME` or a mesh path.

    spec : `everyday`, `builtin`, `random_urdfs` (the committed subset), `SET:NAME,NAME`, or a folder
    of meshes (STL, OBJ, PLY, OFF, GLB, sorted by file name; `run_batch(scale=...)` applies to them). A folder with
    an `objects.json` (the everyday schema, e.g. `python -m opgrasp.experiments.random_urdfs`'s
    output) is read through that index: its objects, in index order, with their densities.
    """
    from opgrasp.planner.everyday import everyday_names
    from opgrasp.planner.objects import builtin_names

    sets = {"everyday": everyday_names, "builtin": builtin_names,
            "random_urdfs": lambda: list(_index_entries(random_urdfs_dir() / INDEX_FILE))}
    head, _, names = str(spec).partition(":")
    if head in sets and (names or ":" not in str(spec)):
        known = sets[head]()
        chosen = [n.strip() for n in names.split(",") if n.strip()] if names else known
        unknown = [n for n in chosen if n not in known]
        if unknown:
            raise OpgraspError(f"unknown {head} object(s) {', '.join(unknown)}; the set has: {', '.join(known)}")
        return [(n, f"{head}:{n}") for n in dict.fromkeys(chosen)]
    path = Path(spec)
    if not path.is_dir():
        raise OpgraspError(f"'{spec}' is neither a folder of meshes nor a set; give a folder, 'everyday', "
                           "'builtin', or 'everyday:NAME,NAME'")
    if (path / INDEX_FILE).is_file():
        return [(n, f"index:{path / INDEX_FILE}#{n}") for n in _index_entries(path / INDEX_FILE)]
    files = sorted(p for p in path.iterdir() if p.is_file() and p.suffix.lower() in MESH_SUFFIXES)
    if not files:
        raise OpgraspError(f"folder {path} holds no mesh files ({', '.join(MESH_SUFFIXES)}); "
                           "point the batch at a folder of meshes")
    stems = [p.stem for p in files]
    dupes = sorted({s for s in stems if stems.count(s) > 1})
    if dupes:
        raise OpgraspError(f"meshes {', '.join(dupes)} exist in several formats in {path}; keep one file per "
                           "object (results are named after the file's stem)")
    return [(p.stem, str(p)) for p in files]


def random_urdfs_dir() -> Path:
    """The committed subset of pybullet's random_urdfs (`experiments/random_urdfs.py` makes the full set)."""
    import opgrasp.assets
    return Path(opgrasp.assets.__file__).resolve().parent / "objects" / "random_urdfs"


def _index_entries(index: Path) -> dict:
    try:
        return json.loads(Path(index).read_text())["objects"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise OpgraspError(f"cannot read the object index {index} ({exc}); regenerate it "
                           "(python -m opgrasp.experiments.random_urdfs --out FOLDER)") from None


def load_indexed(index: Path, name: str):
    """One object of a folder's `objects.json` (file, scale, density) as an ObjectModel named `name`."""
    from opgrasp.planner.objects import hull_parts, load_mesh
    entries = _index_entries(index)
    if name not in entries:
        raise OpgraspError(f"object '{name}' is not in {index}; it has: {', '.join(list(entries)[:10])} ...")
    info = entries[name]
    scale = float(info.get("scale", 1.0))
    model = load_mesh(Path(index).parent / info["file"], scale=None if scale == 1.0 else scale,
                      density=float(info["density"]))
    parts, meta = (), {"set": str(Path(index).parent), "description": info.get("description", "")}
    if info.get("collision"):   # convex collision pieces for the simulator (spares a convex decomposition)
        path = Path(index).parent / info["collision"]
        parts, meta["collision"] = hull_parts(path), str(path)     # recorded in the grasp file (to_dict)
    return dataclasses.replace(model, name=name, parts=parts, meta=meta,
                               mass_source=info.get("mass_source", f"{INDEX_FILE} density"))


# ------------------------------------------------------------------------------- settings
def batch_settings(*, planner: str = "paper", protocol: str = "table", top: int | None = None,
                   sample: int | None = None, seed: int = 0, gripper: str = "plate",
                   support: bool | None = None, scale: float | None = None, validate: int | None = None,
                   validate_trials: int = 8, validate_max: int | None = None,
                   validate_nominal: str = "gate", eval_perturbations: int | None = None,
                   eval_seed: int | None = None, eval_noise: str = "full", preset: str = "everyday",
                   validate_reject: float | None = None, planner_set: dict | None = None,
                   physics_set: dict | None = None, friction: float | None = None,
                   grip_force: float | None = None) -> dict:
    """Everything that decides an object's files; stored in each results file and compared on resume.

    planner_set : {PlannerConfig field: value} over the preset (paper planner only; SI, as the
        files write them), e.g. {"support_margin": 0.004}; stored as `planner_set`.
    physics_set : {PhysicsConfig field: value} over the default physics (SI), e.g. {"friction":
        (1.0, 0.002, 1e-4)}; the resolved physics is stored as always, the overrides as `physics_set`.

    support : both planners know the table the object stands on (z = 0, where the simulator puts
        it): the paper planner's `support_plane`, the baseline's `table_z`. None: on for `table`.
    sampling.points_count None: each object's paper count (builtins), else SamplingConfig's 8,400;
        the count actually used is in each object's grasp file and row (`points`).
    physics : the simulator's PhysicsConfig, so a physics change never reuses old trials.
    friction : the pads' sliding friction MU: the paper planner's `friction` (the antipodal baseline
        plans with its own friction cone), the physics' and the validation's perturbed range
        [MU/2, MU] (stored as `friction`; every grasp file records it as `planner.friction`, which
        `simulate` reads back); None: the defaults.
    grip_force : N per pad in place of the gripper's max_grip_force, for planner and simulator
        alike (stored as `grip_force`); None: the gripper's.
    """
    from opgrasp.planner.config import SamplingConfig
    from opgrasp.planner.gripper import load_gripper, with_grip_force
    from opgrasp.sim.config import PROTOCOLS, PhysicsConfig, physics_dict, resolve, with_sliding
    from opgrasp.sim.validate import ValidationConfig, friction_range_for

    if planner not in PLANNERS:
        raise OpgraspError(f"planner '{planner}' unknown; use one of {', '.join(PLANNERS)}")
    if preset not in PRESETS:
        raise OpgraspError(f"preset '{preset}' unknown; use one of {', '.join(PRESETS)}")
    if protocol not in PROTOCOLS:
        raise OpgraspError(f"protocol '{protocol}' unknown; use one of {', '.join(PROTOCOLS)}")
    if top is not None and (int(top) != top or top < 1):
        raise OpgraspError(f"--top must be an integer >= 1, got {top}")
    if sample is not None and (int(sample) != sample or sample < 0):
        raise OpgraspError(f"--sample must be an integer >= 0, got {sample}")
    if scale is not None and not (np.isfinite(scale) and scale > 0):
        raise OpgraspError(f"--scale must be a finite number > 0, got {scale}")
    support = protocol == "table" if support is None else bool(support)
    planner_set = dict(planner_set or {})
    if planner_set and planner != "paper":
        raise OpgraspError("planner settings (planner_set) apply to the paper planner only")
    pads = {}
    if friction is not None:
        if not (np.isfinite(friction) and 0 < friction <= 3):
            raise OpgraspError(f"--friction must be a sliding friction coefficient in (0, 3], got {friction}")
        if "friction" in planner_set:
            raise OpgraspError("give the pads' friction once: --friction or planner_set's friction, not both")
        # the sliding coefficient replaced, the physics_set's torsional and rolling ones kept
        physics_set = {**(physics_set or {}), "friction": with_sliding(batch_physics(physics_set) or PhysicsConfig(),
                                                                       friction).friction}
        if planner == "paper":   # its hold test; the antipodal baseline plans with its own friction cone
            planner_set["friction"] = float(friction)
        pads["friction_range"] = friction_range_for(friction)
    gripper_model = with_grip_force(load_gripper(gripper), grip_force)
    config = planner_config(planner, seed=int(seed), support=support, preset=preset, overrides=planner_set or None)
    out = {"planner": planner, "preset": preset if planner == "paper" else None, "protocol": protocol,
           "top": top, "sample": sample, "seed": int(seed),
           "gripper": gripper, "support": support, "scale": scale,
           "sampling": {**config_to_dict(SamplingConfig()), "points_count": None},
           "planner_config": config_to_dict(config),
           "physics": physics_dict(resolve(batch_physics(physics_set), gripper_model))}
    if friction is not None:
        out["friction"] = float(friction)
    if grip_force is not None:
        out["grip_force"] = float(grip_force)
    if planner_set:
        out["planner_set"] = _plain(planner_set)
    if physics_set:
        out["physics_set"] = _plain(physics_set)
    if validate:   # sim/validate.py: the K best under N perturbations each, reordered by robust success
        vc = ValidationConfig(top=int(validate), trials=int(validate_trials), seed=int(seed),
                              nominal=validate_nominal, **pads,
                              **({} if validate_max is None else {"max_candidates": int(validate_max)}),
                              **({} if validate_reject is None else {"reject_below": float(validate_reject)}))
        out["validate"] = config_to_dict(vc)
    if eval_perturbations:   # held-out evaluation: the simulated head under M fresh perturbations (issue 9)
        from opgrasp.sim.batch import heldout_config
        base = config_from_dict(ValidationConfig, out["validate"]) if validate else \
            (ValidationConfig(**pads) if pads else None)     # --friction's range without validation too
        hc = heldout_config(eval_perturbations, int(seed) + 1 if eval_seed is None else eval_seed, base,
                            noise=eval_noise, friction=out["physics"]["friction"][0])
        out["heldout"] = {**{k: v for k, v in config_to_dict(hc).items() if k in HELDOUT_KEYS}, "noise": eval_noise}
    return out


HELDOUT_KEYS = ("trials", "seed", "nominal", "position_sigma", "rotation_sigma", "friction_range",
                "mass_scale_range", "threads")    # the ValidationConfig fields the held-out draws use


def heldout_row(scene, grasps, index, settings: dict) -> tuple[dict, dict]:
    """The simulated head's held-out evaluation: (row fields, the results file's `heldout` block).
    heldout_top1: share of its M trials the first grasp lifted; heldout_top10: over the first
    min(10, top) grasps x M."""
    from opgrasp.sim.batch import heldout_lifted
    from opgrasp.sim.validate import ValidationConfig
    cfg = config_from_dict(ValidationConfig, settings["heldout"])
    head = np.asarray(index[:TOP_K], int)
    lifted = heldout_lifted(scene, grasps.subset(head), cfg)
    row = {"heldout_top1": float(lifted[0].mean()) if len(head) and head[0] == 0 else None,
           "heldout_top10": float(lifted.mean()) if len(head) else None, "heldout_trials": int(lifted.size)}
    return row, {"config": settings["heldout"], "index": head.tolist(), "lifted": lifted.sum(axis=1).tolist()}


def _plain(overrides: dict) -> dict:
    """Overrides as the files store them (tuples as lists), so a resumed batch compares equal."""
    return {k: list(v) if isinstance(v, tuple) else v for k, v in overrides.items()}


def _tuples(overrides: dict | None) -> dict:
    """Overrides as the configs take them (lists from a file back to tuples)."""
    return {k: tuple(v) if isinstance(v, list) else v for k, v in (overrides or {}).items()}


def batch_physics(overrides: dict | None):
    """The default PhysicsConfig with `overrides` (a batch's `physics_set`; lists become tuples), or
    None (the default) without any; a field PhysicsConfig does not have is one clear error."""
    if not overrides:
        return None
    from opgrasp.sim.config import PhysicsConfig
    fields = {f.name for f in dataclasses.fields(PhysicsConfig)}
    bad = sorted(set(overrides) - fields)
    if bad:
        raise OpgraspError(f"physics setting(s) {', '.join(bad)} unknown: name PhysicsConfig fields "
                           "(e.g. friction, grip_force)")
    return PhysicsConfig(**_tuples(overrides))


def planner_config(planner: str, *, seed: int, support: bool, preset: str | None = "everyday",
                   overrides: dict | None = None):
    """The PlannerConfig (paper; `preset` everyday: PlannerConfig(), paper: PlannerConfig.paper(),
    then `overrides`) or AntipodalConfig (baseline, with the preset's pre-grasp margin) of a batch;
    the table is z = 0."""
    from opgrasp.planner.antipodal import AntipodalConfig
    from opgrasp.planner.config import PlannerConfig
    if planner == "paper":
        base = PlannerConfig.paper() if preset == "paper" else PlannerConfig()
        fields = {f.name for f in dataclasses.fields(PlannerConfig)}
        bad = sorted(set(overrides or {}) - (fields - {"seed", "support_plane"}))
        if bad:
            raise OpgraspError(f"planner setting(s) {', '.join(bad)} cannot be set here: name PlannerConfig fields "
                               "other than seed and support_plane (the batch's seed and support set those)")
        return dataclasses.replace(base, seed=seed, support_plane=(0.0, 0.0, 1.0, 0.0) if support else None,
                                   **_tuples(overrides))
    # The baseline approaches at the pre-grasp opening under the same rule as the paper planner's
    # preset (everyday: width + 20 mm where that clears; paper: fully open), so both meet the
    # simulator with the same opening protocol (issue 9).
    margin = (PlannerConfig.paper() if preset == "paper" else PlannerConfig()).pregrasp_margin
    return AntipodalConfig(table_z=0.0 if support else None, pregrasp_margin=margin)


# ------------------------------------------------------------------------- one object
def compute_object(name: str, obj, settings: dict) -> dict:
    """Plan and simulate one object; returns {"grasps": file dict, "results": file dict, "row": row}.

    Pure: reads no batch file and writes none. A failure of the object (too big for the hand, a
    mesh the simulator cannot build, ...) becomes a row with its message under `error`: one bad
    object never stops a batch.
    """
    from opgrasp.planner.antipodal import plan_antipodal
    from opgrasp.planner.cloud import sample_cloud
    from opgrasp.planner.config import SamplingConfig
    from opgrasp.planner.grasps import GraspSet, grasp_file_dict
    from opgrasp.planner.gripper import load_gripper, with_grip_force
    from opgrasp.planner.pipeline import plan
    from opgrasp.results import results_dict
    from opgrasp.sim import resolve, simulate

    gripper = with_grip_force(load_gripper(settings["gripper"]), settings.get("grip_force"))
    seed = settings["seed"]
    sampling = SamplingConfig(**{**settings["sampling"],
                                 "points_count": settings["sampling"]["points_count"] or obj.points_count
                                 or SamplingConfig().points_count})
    config = planner_config(settings["planner"], seed=seed, support=settings["support"],
                            preset=settings.get("preset", "everyday"), overrides=settings.get("planner_set"))
    if settings["planner"] == "antipodal":   # its preset is not stored; its pre-grasp margin is
        config = dataclasses.replace(config, pregrasp_margin=settings["planner_config"].get("pregrasp_margin"))
    error = None
    stats: dict = {"points": sampling.points_count}
    plan_seconds = 0.0     # the planner from the oriented cloud to ranked grasps (sampling excluded)
    try:
        if settings["planner"] == "paper":   # the one planning function, as `opgrasp plan` runs it
            job = plan(obj, gripper=gripper, config=config, sampling=sampling, seed=seed)
            grasps, stats, plan_seconds = job.grasps, job.stats, job.stats["seconds"]["total"]
        else:
            cloud = sample_cloud(obj.mesh, sampling, seed=seed)
            t0 = time.perf_counter()
            grasps = plan_antipodal(cloud, gripper, config=config, seed=seed)
            plan_seconds = time.perf_counter() - t0
            stats = {"points": sampling.points_count, "candidates": len(grasps)}
    except Exception as exc:   # noqa: BLE001  (the object's failure is its row, the batch goes on)
        grasps, error = GraspSet.empty(), _message(exc)
        stats = {"points": sampling.points_count, "candidates": 0}
    planner_info = {"name": settings["planner"], "seed": seed, **config_to_dict(config),
                    "sampling": config_to_dict(sampling)}
    if settings.get("friction") is not None:   # the pads' friction, which `simulate` reads back (results.file_physics)
        planner_info["friction"] = float(settings["friction"])
    support_plane = (getattr(config, "support_plane", None)
                     or ((0.0, 0.0, 1.0, config.table_z) if getattr(config, "table_z", None) is not None else None))
    grasp_file = grasp_file_dict(grasps, obj.to_dict(), gripper.to_dict(), planner_info, stats, support_plane)
    physics = resolve(batch_physics(settings.get("physics_set")), gripper)
    validate_seconds, validated = None, {}
    if settings.get("validate") and len(grasps) and error is None:
        from opgrasp.sim.validate import ValidationConfig, annotate_grasp_file, reorder, validate
        tv = time.perf_counter()
        try:
            val = validate(grasps, obj, gripper, config_from_dict(ValidationConfig, settings["validate"]),
                           physics=physics, protocol=settings["protocol"])
            grasp_file, grasps = annotate_grasp_file(grasp_file, val), reorder(grasps, val)
            validated = {"validated": len(val.trials), "validate_trials": int(val.trials.sum())}
        except Exception as exc:   # noqa: BLE001  (the object's failure is its row, the batch goes on)
            error = _message(exc)
        validate_seconds = round(time.perf_counter() - tv, 4)
    index = simulated_indices(len(grasps), settings["top"], settings["sample"], seed)
    t1 = time.perf_counter()
    trials = []
    if len(index) and error is None:
        try:
            trials = simulate(grasps.subset(index), obj, gripper, physics, protocol=settings["protocol"])
        except Exception as exc:   # noqa: BLE001
            error = _message(exc)
    heldout, heldout_block = {}, None
    if settings.get("heldout") and len(index) and error is None:
        from opgrasp.sim.rollout import build_rollout_scene
        try:
            scene = build_rollout_scene(obj, gripper, physics, settings["protocol"])
            heldout, heldout_block = heldout_row(scene, grasps, index, settings)
        except Exception as exc:   # noqa: BLE001
            error = _message(exc)
    if error:
        grasp_file["error"] = error
    sim_seconds = time.perf_counter() - t1
    trials = [{**t, "index": int(i)} for t, i in zip(trials, index)]
    row = summary_row(name, obj.source, trials, len(grasps), settings["top"], plan_seconds, sim_seconds, error)
    row["points"] = int(sampling.points_count)
    if validate_seconds is not None:
        row["validate_seconds"] = validate_seconds
        row.update(validated)
    row.update(heldout)
    results = {**results_dict(f"{name}.grasps.json", settings["protocol"], settings["top"], obj, gripper, physics,
                              trials, sim_seconds, 1),
               "batch": {"settings": settings, "sampling": config_to_dict(sampling), "row": row}}
    if heldout_block is not None:
        results["heldout"] = heldout_block
    return {"grasps": grasp_file, "results": results, "row": row}


def _message(exc: Exception) -> str:
    """One line for an object's error row."""
    text = str(exc).splitlines()[0] if str(exc) else ""
    return text if isinstance(exc, OpgraspError) else f"{type(exc).__name__}: {text}"


def failed_row(name: str, source: str, error: str) -> dict:
    """The row of an object that could not even be loaded (no grasps: top-1 counts as a failure)."""
    return summary_row(name, source, [], 0, None, 0.0, 0.0, error)


def simulated_indices(n: int, top: int | None, sample: int | None, seed: int) -> np.ndarray:
    """Grasp-file positions to simulate: the first `top` (all if None) plus a seeded sample of the rest."""
    head = np.arange(n if top is None else min(top, n))
    if not sample or len(head) == n:
        return head
    rest = np.arange(len(head), n)
    rng = np.random.default_rng(seed)
    return np.concatenate([head, np.sort(rng.choice(rest, size=min(sample, len(rest)), replace=False))])


def summary_row(name: str, source: str, trials: list[dict], n_grasps: int, top: int | None,
                plan_seconds: float, sim_seconds: float, error: str | None = None) -> dict:
    """One object's line of the summary table; rates in [0, 1], None where nothing was simulated."""
    idx = np.array([t["index"] for t in trials], dtype=int)
    ok = np.array([t["success"] for t in trials], dtype=bool)
    n_head = n_grasps if top is None else min(top, n_grasps)
    head, tail = idx < n_head, idx >= n_head
    first = ok[head & (idx < TOP_K)]     # the ranked head only, never sampled grasps
    if n_grasps == 0:
        success_all = None
    elif tail.any():   # stratified: the simulated head exactly, the sample for the rest
        success_all = (ok[head].sum() + ok[tail].mean() * (n_grasps - n_head)) / n_grasps
    elif n_head == n_grasps and head.any():
        success_all = ok[head].mean()
    else:              # only the best `top` were simulated: nothing is known of the rest
        success_all = None
    outcomes: dict = {}
    for t in trials:
        outcomes[t["outcome"]] = outcomes.get(t["outcome"], 0) + 1
    row = {"name": name, "source": source, "candidates": int(n_grasps), "simulated": len(trials),
           "top1": bool(ok[0]) if len(ok) and idx[0] == 0 else (False if n_grasps == 0 else None),
           "top10": float(first.mean()) if len(first) else None, "top10_n": int(len(first)),
           "success_simulated": float(ok.mean()) if len(ok) else None,
           "success_all": None if success_all is None else float(success_all),
           "outcomes": outcomes, "plan_seconds": round(plan_seconds, 4), "sim_seconds": round(sim_seconds, 4)}
    if error:
        row["error"] = error
    return row


# ------------------------------------------------------------------------------- resume
def finished_row(out_dir: Path, name: str, settings: dict) -> dict | None:
    """The stored row of an object finished under the same settings, or None (missing, broken, failed).

    An object whose row holds an error is computed again (the user may have fixed its mesh).
    """
    res_path, grasp_path = out_dir / f"{name}.results.json", out_dir / f"{name}.grasps.json"
    if not (res_path.is_file() and grasp_path.is_file()):
        return None
    try:
        results = json.loads(res_path.read_text())
        grasps = json.loads(grasp_path.read_text())
        batch = results["batch"]
        row = batch["row"]
        same = batch["settings"] == json.loads(json.dumps(settings))
        intact = (results["format"] == "opgrasp.results/1" and grasps["format"] == "opgrasp.grasps/1"
                  and len(grasps["grasps"]) == row["candidates"] and len(results["trials"]) == row["simulated"])
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return {**row, "resumed": True} if same and intact and not row.get("error") else None


def check_folder(out_dir: Path, settings: dict) -> None:
    """Refuse a folder that holds a batch run with other settings (never silently replace it).

    Stale temporary files of a killed run (`.NAME.*.tmp`) are removed first.
    """
    for tmp in out_dir.glob(".*.tmp"):
        tmp.unlink(missing_ok=True)
    plain = json.loads(json.dumps(settings))
    for path in [out_dir / "summary.json", *sorted(out_dir.glob("*.results.json"))]:
        try:
            data = json.loads(path.read_text())
            theirs = data["settings"] if path.name == "summary.json" else data["batch"]["settings"]
        except (OSError, ValueError, KeyError, TypeError):
            continue     # missing or broken: recomputed
        if theirs != plain:
            keys = sorted(k for k in set(plain) | set(theirs) if plain.get(k) != theirs.get(k))
            raise OpgraspError(f"{out_dir} holds a batch run with other settings ({', '.join(keys)} differ, "
                               f"in {path.name}); give a new -o folder, or delete that one to start over")


def _write(out_dir: Path, name: str, done: dict) -> None:
    from opgrasp.planner.grasps import write_json_atomic
    write_json_atomic(out_dir / f"{name}.grasps.json", done["grasps"])
    write_json_atomic(out_dir / f"{name}.results.json", done["results"])   # last: the completion mark


# ------------------------------------------------------------------------------- executors
def _local(jobs, workers: int):
    """Yield (name, computed) as objects finish: in-process for one worker, else a spawn pool."""
    if workers == 1:
        for name, obj, settings in jobs:
            yield name, compute_object(name, obj, settings)
        return
    from opgrasp.sim.batch import worker_pool
    with worker_pool(workers) as pool:
        pending = {}
        jobs = iter(jobs)
        for job in jobs:     # keep at most 2 per worker queued: objects load lazily, the driver stays small
            pending[pool.submit(compute_object, *job)] = job[0]
            if len(pending) >= 2 * workers:
                break
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                name = pending.pop(fut)
                yield name, fut.result()
                nxt = next(jobs, None)
                if nxt is not None:
                    pending[pool.submit(compute_object, *nxt)] = nxt[0]


def _ray(jobs, workers: int, address):
    """Yield (name, computed) from Ray tasks running the same `compute_object`."""
    try:
        import ray
    except ImportError:
        raise OpgraspError(f"--ray needs Ray, an optional extra of opgrasp; install it with '{RAY_EXTRA}' "
                           "(or run without --ray for a local process pool)") from None
    started = not ray.is_initialized()
    if started:
        if address in (None, True, "", "local"):
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
        else:
            ray.init(address=address, include_dashboard=False, log_to_driver=False)
    try:
        task = ray.remote(num_cpus=1)(compute_object)
        pending = {task.remote(*job): job[0] for job in jobs}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            yield pending.pop(done[0]), ray.get(done[0])
    finally:
        if started:
            ray.shutdown()


# ------------------------------------------------------------------------------- the batch
def run_batch(objects, out_dir, *, planner: str = "paper", protocol: str = "table", top: int | None = None,
              workers: int = 1, seed: int = 0, sample: int | None = None, support: bool | None = None,
              scale: float | None = None, use_ray=None, progress=None, gripper: str = "plate",
              validate: int | None = None, validate_trials: int = 8, validate_max: int | None = None,
              validate_nominal: str = "gate", eval_perturbations: int | None = None,
              eval_seed: int | None = None, eval_noise: str = "full", preset: str = "everyday",
              validate_reject: float | None = None, planner_set: dict | None = None,
              physics_set: dict | None = None, friction: float | None = None,
              grip_force: float | None = None) -> dict:
    """Plan and simulate every object, one results file each; returns the summary (also written).

    objects : a spec for `resolve_objects` (`everyday`, `builtin`, a folder), or a list of
        references (`builtin:NAME`, `everyday:NAME`, mesh paths) or (name, ref) pairs
    out_dir : created if missing; holds NAME.grasps.json, NAME.results.json, summary.json, summary.md
    top : simulate the K best grasps of each object (None: all); sample: plus this many of the rest
    support : the planners know the table at z = 0 (default: under the table protocol)
    scale : metres per unit of the mesh files (builtin and everyday objects keep their own)
    gripper : a gripper asset name (plate, franka, robotiq-2f85) or a JSON path
    workers : objects planned and simulated at once (processes, or Ray CPUs for a local Ray)
    use_ray : None/False for the process pool; True or "local" for a local Ray; else a Ray address
    progress : progress(row) once per object as it finishes; rows resumed from an earlier run come
        first, with row["resumed"] True
    validate : validate the K best grasps of each object under `validate_trials` perturbations and
        simulate in the validated order (sim/validate.py); None: the planner's order; further chunks
        of K up to `validate_max` candidates (None: ValidationConfig's default) while fewer than 10 pass;
        `validate_nominal` gate / count / off: ValidationConfig.nominal; `validate_reject`:
        ValidationConfig.reject_below (None: its default)
    preset : the paper planner's PlannerConfig: everyday (default) or paper (PlannerConfig.paper())
    planner_set : {PlannerConfig field: value} over the preset (SI; paper planner only), stored in
        every file as `planner_set`, e.g. {"support_margin": 0.004} for a sweep.
    physics_set : {PhysicsConfig field: value} over the default physics (SI), e.g. {"friction":
        (1.0, 0.002, 1e-4)}: validation, the trials and the held-out draws all run with it.
    friction, grip_force : the pads' sliding friction and N per pad (`batch_settings`), for the
        planner, the validation and the trials alike.
    eval_perturbations : M; also run the simulated top 10 under M fresh perturbations (the
        validation's distributions, all perturbed) drawn from `eval_seed` (None: seed + 1; must
        differ from the validation's seed): rows gain heldout_top1 / heldout_top10, an out-of-sample
        measure where the evaluation trial is validation's own unperturbed trial. None: off.
    eval_noise : full (the validation's pose, friction and mass draws: robustness) or pose (the
        hand-pose error alone, at the simulator's friction and the object's mass: what executing the
        file on the object gives); `sim.batch.heldout_config`.
    """
    if int(workers) != workers or workers < 1:
        raise OpgraspError(f"--workers must be an integer >= 1, got {workers}")
    from opgrasp.planner.gripper import load_gripper
    load_gripper(gripper)     # a wrong name fails here, before any object is planned
    settings = batch_settings(planner=planner, protocol=protocol, top=top, sample=sample, seed=seed,
                              support=support, scale=scale, gripper=gripper, validate=validate,
                              validate_trials=validate_trials, validate_max=validate_max,
                              validate_nominal=validate_nominal, eval_perturbations=eval_perturbations,
                              eval_seed=eval_seed, eval_noise=eval_noise, preset=preset,
                              validate_reject=validate_reject, planner_set=planner_set, physics_set=physics_set,
                              friction=friction, grip_force=grip_force)
    if isinstance(objects, (str, Path)):
        refs = resolve_objects(str(objects))
    else:
        refs = [(r[0], r[1]) if isinstance(r, (tuple, list)) else (_ref_name(r), str(r)) for r in objects]
    if scale is not None and any(str(r).startswith("index:") for _, r in refs):
        raise OpgraspError("an objects.json index gives each object's scale; drop --scale for that folder")
    names = [n for n, _ in refs]
    if len(set(names)) != len(names):
        raise OpgraspError("two objects of the batch share a name; results are named after objects, rename one")
    out_dir = Path(out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OpgraspError(f"cannot create output folder {out_dir} ({exc}); choose another -o") from None
    check_folder(out_dir, settings)

    t0 = time.perf_counter()
    rows: dict = {}
    todo = []
    for name, ref in refs:
        row = finished_row(out_dir, name, settings)
        if row is None:
            todo.append((name, ref))
        else:
            rows[name] = row
            if progress:
                progress(row)
    def jobs():     # objects load lazily, in the driver; one that cannot load is its error row
        for name, ref in todo:
            try:
                obj = _load(ref, scale)
            except Exception as exc:   # noqa: BLE001
                rows[name] = {**failed_row(name, str(ref), _message(exc)), "resumed": False}
                if progress:
                    progress(rows[name])
                continue
            yield name, obj, settings
    stream = _ray(jobs(), int(workers), use_ray) if use_ray not in (None, False) else _local(jobs(), int(workers))
    try:
        for name, done in stream:
            _write(out_dir, name, done)
            rows[name] = {**done["row"], "resumed": False}
            if progress:
                progress(rows[name])
    finally:
        stream.close()      # now, not at garbage collection: an interrupted run terminates its pool here
    summary = summarize_batch([rows[n] for n in names], settings)
    summary["wall_seconds"] = round(time.perf_counter() - t0, 3)
    summary["computed"] = len(todo)
    summary["executor"] = ("ray" if use_ray not in (None, False) else "process pool" if workers > 1 else "in-process")
    summary["workers"] = int(workers)
    summary["errors"] = {r["name"]: r["error"] for r in summary["objects"] if r.get("error")}
    write_summary(out_dir, summary)
    return summary


def _ref_name(ref) -> str:
    ref = str(ref)
    if ref.startswith(("builtin:", "everyday:", "random_urdfs:")):
        return ref.split(":", 1)[1]
    if ref.startswith("index:"):
        return ref.rpartition("#")[2]
    return Path(ref).stem


def _load(ref: str, scale: float | None):
    """A batch reference through the one resolver; `scale` applies to mesh files only."""
    from opgrasp.planner.objects import resolve_object
    if ref.startswith("random_urdfs:"):
        return load_indexed(random_urdfs_dir() / INDEX_FILE, ref.split(":", 1)[1])
    if ref.startswith("index:"):      # an objects.json entry: the index gives scale and density
        index, _, name = ref[len("index:"):].rpartition("#")
        return load_indexed(Path(index), name)
    is_file = Path(str(ref)).suffix.lower() in MESH_SUFFIXES
    return resolve_object(str(ref), scale=scale if is_file else None)


def _mean(values):
    values = [v for v in values if v is not None]
    return float(np.mean(values)) if values else None


def summarize_batch(rows: list[dict], settings: dict) -> dict:
    """Per-object rows and the overall row.

    Overall: top1 = share of objects whose best grasp lifted (an object without grasps counts as a
    failure); top10 and success_all = means over objects with grasps; success_all_pooled = share
    of all grasps of all objects that lift (estimated where sampled).
    """
    with_grasps = [r for r in rows if r["candidates"] > 0]
    pooled_n = sum(r["candidates"] for r in with_grasps if r["success_all"] is not None)
    pooled = (sum(r["success_all"] * r["candidates"] for r in with_grasps if r["success_all"] is not None)
              / pooled_n) if pooled_n else None
    overall = {"objects": len(rows), "objects_with_grasps": len(with_grasps),
               "top1": _mean([bool(r["top1"]) for r in rows if r["top1"] is not None]),
               "top10": _mean([r["top10"] for r in with_grasps]),
               "success_all": _mean([r["success_all"] for r in with_grasps]),
               "success_all_pooled": pooled,
               "candidates": int(sum(r["candidates"] for r in rows)),
               "simulated": int(sum(r["simulated"] for r in rows)),
               "plan_seconds": round(sum(r["plan_seconds"] for r in rows), 3),
               "sim_seconds": round(sum(r["sim_seconds"] for r in rows), 3)}
    if settings.get("heldout"):   # as top1 / top10: top-1 over all objects (none: 0), top-10 over those with grasps
        overall["heldout_top1"] = _mean([r.get("heldout_top1") or 0.0 for r in rows if r["top1"] is not None])
        overall["heldout_top10"] = _mean([r.get("heldout_top10") for r in with_grasps])
    return {"format": SUMMARY_FORMAT, "settings": settings, "objects": rows, "overall": overall}


def _pct(v) -> str:
    return "–" if v is None else f"{100 * v:.0f} %"


def _yes(v) -> str:
    return "–" if v is None else ("yes" if v else "no")


def summary_table(summary: dict) -> str:
    """The summary as a Markdown table (per object, then the overall row)."""
    s = summary["settings"]
    lines = ["| object | candidates | simulated | top-1 | top-10 | all simulated | all grasps | plan s | sim s |",
             "| --- | ---: | ---: | :---: | ---: | ---: | ---: | ---: | ---: |"]
    for r in summary["objects"]:
        name = r["name"] + (" (error)" if r.get("error") else "")
        top10 = _pct(r["top10"]) + (f" (of {r['top10_n']})" if 0 < r["top10_n"] < min(TOP_K, r["candidates"]) else "")
        lines.append(f"| {name} | {r['candidates']} | {r['simulated']} | {_yes(r['top1'])} | {top10} | "
                     f"{_pct(r['success_simulated'])} | {_pct(r['success_all'])} | {r['plan_seconds']:.2f} | "
                     f"{r['sim_seconds']:.2f} |")
    o = summary["overall"]
    lines.append(f"| **overall** ({o['objects_with_grasps']}/{o['objects']} with grasps) | {o['candidates']} | "
                 f"{o['simulated']} | {_pct(o['top1'])} | {_pct(o['top10'])} | – | {_pct(o['success_all'])} "
                 f"(pooled {_pct(o['success_all_pooled'])}) | {o['plan_seconds']:.1f} | {o['sim_seconds']:.1f} |")
    sampled = "all grasps" if s["top"] is None else f"the best {s['top']}" + (
        f" plus a seeded sample of {s['sample']} of the rest" if s["sample"] else "")
    table = "knows the table at z = 0" if s.get("support") else "does not know the table"
    note = (f"Planner `{s['planner']}` ({table}), protocol `{s['protocol']}`, seed {s['seed']}; simulated: {sampled} "
            "per object. "
            "top-1: the best grasp lifted (an object without grasps counts as a failure); top-10: share of the "
            "first 10 grasps that lifted; all grasps: share of all the planner's grasps that lift (estimated "
            "from the sample where one was drawn); overall rates are means over objects with grasps, except "
            "top-1 (over all objects) and pooled (over all grasps). plan s: the planner from the oriented cloud "
            "to ranked grasps; sim s: scene build (convex decomposition, cached on disk) and trials.")
    if s.get("heldout"):
        h = s["heldout"]
        noise = ("hand-pose error only, at the simulator's friction and the object's mass"
                 if h.get("noise") == "pose" else "pose, friction and mass as validation draws them")
        note += (f"\n\nHeld-out ({h['trials']} fresh perturbations per grasp, seed {h['seed']}, {noise}): "
                 f"top-1 {_pct(o.get('heldout_top1'))} (over all objects), top-10 {_pct(o.get('heldout_top10'))} "
                 "(over objects with grasps).")
    return "\n".join(lines) + "\n\n" + note + "\n"


def write_summary(out_dir: Path, summary: dict) -> None:
    from opgrasp.planner.grasps import write_json_atomic
    from opgrasp.machine import machine_info
    write_json_atomic(out_dir / "summary.json", {**summary, "machine": machine_info()})
    from opgrasp.planner.grasps import write_text_atomic
    st = summary["settings"]
    title = ("the antipodal baseline" if st["planner"] == "antipodal"
             else f"opgrasp's planner, preset {st.get('preset') or 'everyday'}")
    text = f"# Batch summary: {title}\n\n" + summary_table(summary)
    write_text_atomic(out_dir / "summary.md", text)
