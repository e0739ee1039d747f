"""The `opgrasp` command line: parses flags, calls one library function per command, prints.

Degrees and millimetres live here only. Each command is one row of `COMMANDS`: its help, the
function that adds its flags, and the function that runs it (`cmd_*`, which checks the flags,
calls the library and prints). Flags shared by several commands have one helper each
(`_add_input`, `_add_sim`, `_add_gripper`), so a new flag is added in one place.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import signal
import sys
import warnings
from pathlib import Path

import numpy as np

from opgrasp.errors import OpgraspError, OpgraspWarning
from opgrasp.paths import check_outputs

DEG = math.pi / 180
MAX_IMAGE_PIXELS = 4096         # a side of a simulated depth image; larger ones exhaust memory


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (what is wrong, and where to look)."""

    def error(self, message):
        self.exit(2, f"opgrasp: error: {message} (see '{self.prog} --help')\n")


# ---------------------------------------------------------------------------- shared flags
def _add_gripper(p) -> None:
    p.add_argument("--gripper", default="plate", help="plate, franka, robotiq-2f85 (assets/grippers) or a JSON path (default plate)")


def _add_pads(p) -> None:
    """What the pads grip with, where the user knows it: the planner's hold test and every
    simulation (validation, the trials) then use it, and the files record it."""
    p.add_argument("--friction", type=_friction, metavar="MU",
                   help="sliding friction between the pads and the object (default 1.0); validation then "
                        "draws each perturbed trial's friction in [MU/2, MU]")
    p.add_argument("--grip-force", type=_grip_force, metavar="N",
                   help="grip force per pad, N (default: the gripper's max_grip_force, 20 N for plate)")


def _share(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not 0 <= value <= 1:
        raise argparse.ArgumentTypeError(f"expected a share in [0, 1], got '{text}'")
    return value


def _positive_int(text: str) -> int:
    """argparse type: an integer >= 1 (a bad value is argparse's one-line error)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got '{text}'")
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {value}")
    return value


def validation_flags(p, default=None, adaptive: bool = True) -> None:
    """--validate K / --validate-trials N (and --no-validate where validation is on by default);
    adaptive: also --validate-max M and --validate-nominal (where the command passes them on)."""
    p.add_argument("--validate", type=_positive_int, metavar="K", default=default,
                   help="execute the K best candidates under N perturbations each and order them by robust "
                        "success" + (f" (default {default})" if default else ""))
    p.add_argument("--validate-trials", type=_positive_int, metavar="N", default=8, help="trials per candidate, the first unperturbed (default 8)")
    if adaptive:
        p.add_argument("--validate-max", type=_positive_int, metavar="M", default=None,
                       help="validate further chunks of K while fewer than 10 grasps reach the success bar, up to "
                            "M candidates (default: ValidationConfig's 60; M = K: only the K best)")
        p.add_argument("--validate-nominal", choices=("gate", "count", "off"), default="gate",
                       help="trial 1 of N is the unperturbed one: gate = a grasp failing it ranks last (default); "
                            "count = one trial like the others; off = all N perturbed")
        p.add_argument("--validate-reject", type=_share, metavar="P", default=None,
                       help="drop validated grasps whose perturbed trials lift less than this share (default: "
                            "ValidationConfig's reject_below; 0 keeps every grasp)")
    if default:
        p.add_argument("--no-validate", dest="validate", action="store_const", const=None,
                       help="keep the planner's order; no validation trials")


def _add_input(p) -> None:
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--object", metavar="NAME", help="builtin object (box, cylinder, sphere, box-quadric, "
                     "stacked-cylinders) or everyday-set name (mug, tea_box, ...)")
    src.add_argument("--mesh", metavar="PATH", help="any mesh file trimesh reads, in metres (see --scale)")
    src.add_argument("--points", metavar="PATH", help="oriented points: .npy/.npz N x 6 or PLY with normals")
    src.add_argument("--cloud", metavar="PATH", help="raw points without normals (PLY, ASCII PCD/xyz, .npy N x 3): normals are estimated")
    p.add_argument("--viewpoint", type=float, nargs=3, metavar=("X", "Y", "Z"), help="sensor position for --cloud (m): normals face it")
    p.add_argument("--normal-k", type=int, default=None, help="neighbours for normal estimation with --cloud (default 16; 64 for noisy clouds)")
    table = p.add_mutually_exclusive_group()
    table.add_argument("--support-plane", nargs="?", const="auto", metavar="NX,NY,NZ,D", default=None,
                       help="the surface the object stands on (n . p >= d on the object's side, m); alone: the "
                            "plane under the lowest point, normal +z, which is the default for --object/--mesh")
    table.add_argument("--no-support", action="store_true",
                       help="plan free-floating, with no table (simulate then defaults to the float protocol)")
    p.add_argument("--approach-cone", nargs=2, metavar=("AXIS", "DEG"), help="accept only approaches within DEG of AXIS (x,y,z in the object frame), e.g. 0,0,-1 60")
    p.add_argument("--scale", type=float, help="multiply mesh coordinates by this (0.001 for millimetres)")
    mass = p.add_mutually_exclusive_group()
    mass.add_argument("--mass", type=float, metavar="KG", help="the object's mass (default: the builtin's or set's real mass, else 900 kg/m^3)")
    mass.add_argument("--density", type=float, metavar="KG_M3", help="the object's density over its mesh volume, instead of --mass")
    p.add_argument("--seed", type=int, default=0, help="random seed for sampling and LMedS (default 0)")
    p.add_argument("--points-count", type=int, help="oriented points sampled from the surface (default: the paper's count for builtins, 8400)")
    p.add_argument("--normal-noise-deg", type=float, default=10.0, help="normal noise 'up to' (= 2 sigma), degrees (paper: 10)")
    p.add_argument("--position-noise-mm", type=float, default=5.0, help="position noise 'up to' (= 2 sigma), mm (paper: 5)")
    _add_gripper(p)
    _add_pads(p)
    p.add_argument("--preset", choices=("everyday", "paper"), default="everyday",
                   help="everyday (default): thin walls, slabs and handles, torque-aware ranking; paper: "
                        "the paper's pipeline exactly (PlannerConfig.paper())")
    p.add_argument("--pregrasp-mm", type=_pregrasp_mm, metavar="MM|open",
                   help="open the plates to the grasp's width + MM before the approach, or 'open': "
                        "fully open, as the paper (default: 20 with --preset everyday, open with paper)")
    p.add_argument("--support-tilt-deg", type=_support_tilt_deg, metavar="DEG|off",
                   help="raise table grasps until the hand clears the table turned by DEG about the grasp "
                        "centre, where the pads keep half their length on the object, or 'off' (default: 10 "
                        "with --preset everyday, off with paper)")
    p.add_argument("--voxel-mm", type=float, default=10.0, help="voxel size, mm (paper: 10)")
    p.add_argument("--rotation-step-deg", type=float, default=45.0, help="hand rotation step about the normal, degrees, in (0, 360] (paper: 45)")
    p.add_argument("--min-contact-area", type=float, default=0.5, help="contact-area threshold as a fraction of the pad (default 0.5)")
    p.add_argument("--keep-rejected", action="store_true", help="also write rejected poses with their areas and reason")
    p.add_argument("--from-pose", metavar="POSE", help="current hand pose in the object frame: 16 comma-separated numbers (row-major 4x4, m) or a .npy/.json file")


def _add_sim(p, top_default=None, protocol_default=None) -> None:
    follow = "" if protocol_default else " (default: table when the grasp file records a support, else float)"
    p.add_argument("--protocol", choices=("table", "float"), default=protocol_default,
                   help="table: pick-up (paper); float: stability alone" + follow)
    p.add_argument("--top", type=int, default=top_default, help="simulate only the K best grasps")
    p.add_argument("--workers", type=int, default=1, help="worker processes (default 1)")


def _check_sim_args(args) -> None:
    """Simulation flags, checked before anything is planned or written."""
    if getattr(args, "top", None) is not None and args.top < 1:
        raise OpgraspError("--top must be >= 1")
    if getattr(args, "workers", 1) < 1:
        raise OpgraspError("--workers must be >= 1")


def _check_out_file(path) -> None:
    """An output file name that can be written, checked before the work starts."""
    path = Path(path)
    if path.is_dir():
        raise OpgraspError(f"{path} is a folder; give a file name to -o")
    if not path.parent.exists():
        raise OpgraspError(f"output folder {path.parent} does not exist; create it or choose another -o")


# ---------------------------------------------------------------------------- flag parsing
def _object_with_mass(args):
    """The --object / --mesh model at --mass or --density (mass is part of the object), else None."""
    from opgrasp.planner.objects import resolve_object, with_mass
    if args.mass is None and args.density is None:
        return None
    if not (args.object or args.mesh):
        raise OpgraspError("--mass and --density need --object or --mesh (points have no volume)")
    obj = resolve_object(args.object) if args.object else resolve_object(args.mesh, scale=args.scale)
    return with_mass(obj, mass=args.mass, density=args.density)


def _numbers(text: str, count: int, flag: str) -> tuple:
    try:
        values = tuple(float(v) for v in text.replace(" ", ",").split(",") if v)
    except ValueError:
        values = ()
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise OpgraspError(f"{flag} needs {count} comma-separated finite numbers, got '{text}'")
    return values


def _support_plane(text):
    """(nx, ny, nz, d) with a unit normal; None for none given or `auto` (the plane under the object)."""
    if text in (None, "auto"):
        return None
    n = np.array(_numbers(text, 4, "--support-plane"))
    length = np.linalg.norm(n[:3])
    if length == 0:
        raise OpgraspError("--support-plane normal must not be zero")
    return tuple(float(v) for v in n / length)


def _approach_cone(values):
    if values is None:
        return None
    axis = np.array(_numbers(values[0], 3, "--approach-cone AXIS"))
    try:
        deg = float(values[1])
    except ValueError:
        raise OpgraspError(f"--approach-cone DEG must be a number, got '{values[1]}'") from None
    if np.linalg.norm(axis) == 0 or not 0 < deg <= 180:
        raise OpgraspError("--approach-cone needs a non-zero axis and 0 < DEG <= 180")
    return (*(axis / np.linalg.norm(axis)), deg * DEG)


def _from_pose(text):
    if text is None:
        return None
    path = Path(text)
    try:
        if path.suffix == ".npy" and path.is_file():
            pose = np.load(path, allow_pickle=False).astype(float)
        elif path.suffix == ".json" and path.is_file():
            pose = np.array(json.loads(path.read_text()), dtype=float)
        else:
            pose = np.array([float(v) for v in text.split(",")], dtype=float)
        pose = pose.reshape(4, 4)
    except (ValueError, TypeError, OSError) as exc:
        raise OpgraspError(f"--from-pose must be 16 comma-separated numbers or a .npy/.json 4x4 file ({exc})") from None
    rot = pose[:3, :3]
    if (not np.isfinite(pose).all() or not np.allclose(rot.T @ rot, np.eye(3), atol=1e-4)
            or np.linalg.det(rot) < 0 or not np.allclose(pose[3], [0, 0, 0, 1])):
        raise OpgraspError("--from-pose is not a rigid transform: its 3x3 part must be a rotation, its last row 0 0 0 1")
    return pose


def _check_plan_numbers(args) -> None:
    if args.seed < 0:
        raise OpgraspError(f"--seed must be >= 0, got {args.seed}")
    for name in ("normal_noise_deg", "position_noise_mm", "voxel_mm", "rotation_step_deg", "min_contact_area"):
        if not math.isfinite(getattr(args, name)):
            raise OpgraspError(f"--{name.replace('_', '-')} must be a finite number")
    for name in ("normal_noise_deg", "position_noise_mm"):
        if getattr(args, name) < 0:
            raise OpgraspError(f"--{name.replace('_', '-')} must be >= 0")
    if not args.voxel_mm > 0:
        raise OpgraspError("--voxel-mm must be > 0")
    if not 0 < args.rotation_step_deg <= 360:
        raise OpgraspError(f"--rotation-step-deg must be in (0, 360], got {args.rotation_step_deg:g}")
    if args.points_count is not None and args.points_count < 1:
        raise OpgraspError(f"--points-count must be >= 1, got {args.points_count} (leave it out for the default)")
    if args.normal_k is not None and args.normal_k < 3:
        raise OpgraspError(f"--normal-k must be >= 3, got {args.normal_k}")
    if args.scale is not None and not (math.isfinite(args.scale) and args.scale > 0):
        raise OpgraspError(f"--scale must be a finite number > 0, got {args.scale}")


def _number_or(word: str, low: float, high: float | None, what: str):
    """An argparse type: `word` itself, or a finite number in [low, high) (high None: no bound)."""
    def parse(text: str):
        if text.strip().lower() == word:
            return word
        try:
            value = float(text)
        except ValueError:
            value = float("nan")
        if not (math.isfinite(value) and value >= low and (high is None or value < high)):
            raise argparse.ArgumentTypeError(f"must be {what} or '{word}', got '{text}'")
        return value
    return parse


def _positive(what: str, high: float):
    """argparse type: a finite number in (0, high]."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = float("nan")
        if not (math.isfinite(value) and 0 < value <= high):
            raise argparse.ArgumentTypeError(f"must be {what} in (0, {high:g}], got '{text}'")
        return value
    return parse


_friction = _positive("a sliding friction coefficient", 3.0)
_grip_force = _positive("a force in N per pad", 5000.0)
_pregrasp_mm = _number_or("open", 0.0, None, "a margin in mm >= 0")              # 'open': fully open
_support_tilt_deg = _number_or("off", 0.0, 90.0, "an angle in degrees in [0, 90)")  # 'off': no raise


def _gripper(args):
    """The --gripper asset, with --grip-force in place of its max_grip_force."""
    from opgrasp.planner.gripper import load_gripper, with_grip_force
    return with_grip_force(load_gripper(args.gripper), getattr(args, "grip_force", None))


def pad_physics(friction: float | None):
    """(PhysicsConfig, ValidationConfig fields) for a sliding friction MU (None: the defaults): the
    simulator's pads and object at MU, validation's perturbed friction drawn in [MU/2, MU]."""
    from opgrasp.sim.config import PhysicsConfig, with_sliding
    from opgrasp.sim.validate import friction_range_for
    if friction is None:
        return None, {}
    return with_sliding(PhysicsConfig(), friction), {"friction_range": friction_range_for(friction)}


def _planner_config(args):
    from opgrasp.planner.config import PlannerConfig
    base = PlannerConfig.paper() if getattr(args, "preset", "everyday") == "paper" else PlannerConfig()
    if getattr(args, "friction", None) is not None:
        base = dataclasses.replace(base, friction=float(args.friction))
    pregrasp = getattr(args, "pregrasp_mm", None)
    if pregrasp is not None:
        base = dataclasses.replace(base, pregrasp_margin=None if pregrasp == "open" else pregrasp / 1000)
    tilt = getattr(args, "support_tilt_deg", None)
    if tilt is not None:
        base = dataclasses.replace(base, support_tilt=None if tilt == "off" else tilt * DEG)
    return dataclasses.replace(base, voxel_size=args.voxel_mm / 1000,
                               rotation_step=args.rotation_step_deg * DEG,
                               min_contact_area_frac=args.min_contact_area,
                               support_plane=_support_plane(args.support_plane),
                               approach_cone=_approach_cone(args.approach_cone))


def _support_below(args) -> bool:
    """The table rule: objects and meshes stand on a table unless --no-support; clouds only when
    asked (`--support-plane` alone), since their frame need not have z up."""
    if args.no_support or args.support_plane not in (None, "auto"):
        return False
    return args.support_plane == "auto" or bool(args.object or args.mesh)


def _input_paths(args) -> list:
    paths = [args.mesh, args.points, args.cloud]
    if args.from_pose and Path(args.from_pose).suffix in (".npy", ".json"):
        paths.append(args.from_pose)
    return paths


def _plan(args):
    """`opgrasp plan`'s library call: `planner.pipeline.plan` with the flags in SI units."""
    from opgrasp.planner.config import SamplingConfig
    from opgrasp.planner.pipeline import plan

    _check_plan_numbers(args)
    sampling = None
    if args.object or args.mesh:
        count = args.points_count
        if count is None and args.object:
            from opgrasp.planner.objects import resolve_object
            count = resolve_object(args.object).points_count
        sampling = SamplingConfig(points_count=count or SamplingConfig().points_count,
                                  normal_noise_sigma=args.normal_noise_deg / 2 * DEG,
                                  position_noise_sigma=args.position_noise_mm / 2 / 1000)
    heavy = _object_with_mass(args)     # --mass / --density: plan the object at that mass
    return plan(heavy or args.object, mesh=None if heavy else args.mesh, points=args.points, raw=args.cloud,
                scale=None if heavy else args.scale,
                gripper=_gripper(args), config=_planner_config(args), sampling=sampling, seed=args.seed,
                from_pose=_from_pose(args.from_pose), keep_rejected=args.keep_rejected,
                support_below=_support_below(args), normal_k=args.normal_k, viewpoint=args.viewpoint)


# ---------------------------------------------------------------------------- printing
def print_plan_summary(job, out=None) -> None:
    s = job.stats
    sec = s.get("seconds", {})
    print(f"object {job.object_info['name']} ({job.object_info['source']}), gripper {job.gripper.name} "
          f"(opening {job.gripper.max_opening * 1000:.0f} mm)")
    plane = job.config.support_plane
    print("support: none (free-floating)" if plane is None else
          "support: plane n = ({:+.2f}, {:+.2f}, {:+.2f}), d = {:.4f} m".format(*plane))
    labels = ", ".join(f"{k} {v}" for k, v in s["labels"].items())
    print(f"points {s['points']} ({labels})")
    print(f"voxels {s['voxels_occupied']} occupied -> {s['voxels']} coherent -> {s['voxels_pruned']} with an "
          f"opposing voxel -> {s['candidates']} candidate poses on {s['candidate_voxels']} voxels")
    rej = ", ".join(f"{k} {v}" for k, v in s["rejected"].items())
    print(f"rejected poses: {rej}")
    extra = {"backed off": s.get("candidates_backed_off"), "at the pre-grasp opening": s.get("candidates_pregrasp"),
             "raised for the hand's tilt": s.get("candidates_raised"), "fallback": s.get("candidates_fallback")}
    extra = ", ".join(f"{k} {v}" for k, v in extra.items() if v)
    if extra:
        print(f"of the candidates: {extra}")
    print("time " + ", ".join(f"{k} {v * 1000:.1f} ms" for k, v in sec.items()) + " (not written to the file)")
    g = job.grasps
    if len(g) == 0:
        print("no grasp candidate found")
    else:
        print(" rank  score  width mm  area cm2 (pad 0/1)  shape     approach (object frame)")
        for i in range(min(5, len(g))):
            a = g.contact_areas[i] * 1e4
            z = g.poses[i][:3, 2]
            print(f" {i:4d}  {g.scores[i]:.3f}  {g.widths[i] * 1000:8.1f}  {a[0]:7.2f} / {a[1]:<7.2f}      "
                  f"{g.shapes[i]:<9} [{z[0]:+.2f} {z[1]:+.2f} {z[2]:+.2f}]")
    if out:
        print(f"wrote {out}")


def _validate_job(job, args, protocol: str | None = None) -> dict:
    """The plan's grasp-file dict; with --validate K, its K best validated and reordered (sim/validate.py)."""
    data = job.to_dict()
    if not getattr(args, "validate", None) or len(job.grasps) == 0:
        return data
    from opgrasp.planner.objects import resolve_object
    from opgrasp.results import default_protocol
    from opgrasp.sim.validate import ValidationConfig, annotate_grasp_file, validate
    if str(job.object_info.get("source", "")).startswith(("points:", "cloud")):
        raise OpgraspError("--validate needs the object itself (--object or --mesh), not only a cloud; "
                           "or pass --no-validate")
    protocol = protocol or default_protocol(data)       # the table rule: validate where it will be used
    physics, pads = pad_physics(getattr(args, "friction", None))
    config = ValidationConfig(top=args.validate, trials=args.validate_trials, seed=args.seed, **pads,
                              threads=getattr(args, "workers", 1),
                              nominal=getattr(args, "validate_nominal", "gate"),
                              **({} if getattr(args, "validate_max", None) is None
                                 else {"max_candidates": args.validate_max}),
                              **({} if getattr(args, "validate_reject", None) is None
                                 else {"reject_below": args.validate_reject}))
    obj = resolve_object(job.object_info)
    bar = _progress(min(config.top, len(job.grasps)) * config.trials, f"validating ({protocol})")
    try:
        val = validate(job.grasps, obj, job.gripper, config, physics=physics, protocol=protocol, progress=bar.update)
    finally:
        bar.close()
    head = [int(i) for i in val.kept_order()[:5] if i < len(val.trials)]
    dropped = 0 if val.rejected is None else int(val.rejected.sum())
    print(f"validated {len(val.trials)} candidates x {config.trials} perturbed trials ({protocol}): "
          f"{int(val.outcomes[:, 0].sum())}/{int(val.trials.sum())} lifted; {dropped} dropped (perturbed trials "
          f"below {config.reject_below}); robust success of the new top {len(head)}: "
          + ", ".join(f"{r:.2f}" for r in val.robust_success[head]))
    if head and config.reject_below is not None and val.robust_success[head[0]] < config.reject_below:
        # validation never empties an object: say so when even its best grasp mostly fails
        warnings.warn(f"the best validated grasp lifts in {100 * val.robust_success[head[0]]:.0f} % of its "
                      f"{config.trials} trials (the reject bar is {100 * config.reject_below:.0f} % of the perturbed "
                      "ones): the object may be too heavy or slippery for these pads; check --mass, --grip-force "
                      "and --friction", OpgraspWarning)
    return annotate_grasp_file(data, val)


def print_sim_summary(results: dict, out=None) -> None:
    counts = results.get("outcomes") or {}
    if not counts:
        for t in results["trials"]:
            counts[t["outcome"]] = counts.get(t["outcome"], 0) + 1
    n = len(results["trials"])
    print(f"protocol {results['protocol']}: {sum(t['success'] for t in results['trials'])}/{n} lifted "
          f"(success rate {results['success_rate'] * 100:.1f} %)")
    print("outcomes: " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())))
    if out:
        print(f"wrote {out}")


def _progress(total, desc):
    from tqdm import tqdm
    return tqdm(total=total, desc=desc, unit="trial", leave=False, file=sys.stderr)


# ---------------------------------------------------------------------------- commands
def cmd_plan(args):
    check_outputs(_input_paths(args), [args.output])
    _check_out_file(args.output)
    job = _plan(args)
    from opgrasp.planner.grasps import write_json_atomic
    write_json_atomic(args.output, _validate_job(job, args))
    print_plan_summary(job, args.output)
    return 0


def _simulate(grasps_path, args, output):
    """`opgrasp simulate`'s library call: `results.simulate_file`, with a progress bar."""
    from opgrasp.planner.grasps import read_grasp_file
    from opgrasp.planner.objects import resolve_object
    from opgrasp.results import default_protocol, simulate_file
    data, grasps = read_grasp_file(grasps_path)
    obj = resolve_object(data["object"], base=Path(grasps_path).parent)   # refused before the bar opens
    if Path(obj.source).is_file():
        check_outputs([obj.source], [output])                               # the object's mesh is an input
    total = len(grasps) if args.top is None else min(args.top, len(grasps))
    bar = _progress(total, f"simulating ({args.protocol or default_protocol(data)})")
    try:
        return simulate_file(grasps_path, protocol=args.protocol, top=args.top, workers=args.workers,
                             out_path=output, progress=lambda done=1: bar.update(done), obj=obj,
                             physics=pad_physics(getattr(args, "friction", None))[0],
                             grip_force=getattr(args, "grip_force", None))
    finally:
        bar.close()


def cmd_simulate(args):
    _check_sim_args(args)
    check_outputs([args.grasps], [args.output])
    _check_out_file(args.output)
    results = _simulate(args.grasps, args, args.output)
    print_sim_summary(results, args.output)
    return 0


def default_results_path(grasps_path: str) -> str:
    name = str(grasps_path)
    return (name[: -len(".grasps.json")] if name.endswith(".grasps.json") else name.rsplit(".", 1)[0]) + ".results.json"


def cmd_run(args):
    _check_sim_args(args)
    if args.points or args.cloud:
        raise OpgraspError("run simulates on the object itself: give --object NAME or --mesh PATH (plan a "
                           "cloud with 'opgrasp plan', the simulator needs the object's mesh)")
    results_path = args.results or default_results_path(args.output)
    check_outputs(_input_paths(args), [args.output, results_path])
    _check_out_file(args.output)
    _check_out_file(results_path)
    job = _camera_plan(args) if args.view_from == "camera" else _plan(args)
    if len(job.grasps) == 0:
        print_plan_summary(job)
        raise OpgraspError("no grasp candidate to simulate; try a smaller --min-contact-area or another object")
    from opgrasp.planner.grasps import write_json_atomic
    write_json_atomic(args.output, _validate_job(job, args, args.protocol))
    print_plan_summary(job, args.output)
    results = _simulate(args.output, args, results_path)
    print_sim_summary(results, results_path)
    return 0


def _camera_plan(args):
    """`run --view-from camera`: `partial_view_plan` on the true object (sim/camera.py)."""
    from opgrasp.partial_view import partial_view_plan
    if not (args.object or args.mesh):
        raise OpgraspError("--view-from camera needs the true object: --object NAME or --mesh PATH")
    if args.views < 1:
        raise OpgraspError("--views must be >= 1")
    ignored = [flag for flag, given in (("--from-pose", args.from_pose), ("--keep-rejected", args.keep_rejected),
                                         ("--points-count", args.points_count)) if given]
    if ignored:
        raise OpgraspError(f"{', '.join(ignored)} cannot be used with --view-from camera (the cameras give the points)")
    _check_plan_numbers(args)
    return partial_view_plan(_object_with_mass(args) or (_mesh(args) if args.mesh else args.object), views=args.views,
                             seed=args.seed, gripper=_gripper(args), planner_config=_planner_config(args),
                             support_below=_support_below(args))


def _mesh(args):
    from opgrasp.planner.objects import resolve_object
    return resolve_object(args.mesh, scale=args.scale)


def cmd_view_plan(args) -> int:
    from opgrasp.partial_view import partial_view_plan
    from opgrasp.sim.camera import CameraConfig
    for flag in ("width", "height"):
        if not 2 <= getattr(args, flag) <= MAX_IMAGE_PIXELS:
            raise OpgraspError(f"--{flag} must be 2 to {MAX_IMAGE_PIXELS} pixels, got {getattr(args, flag)}")
    if args.views < 1:
        raise OpgraspError("--views must be >= 1")
    if args.normal_k < 3:
        raise OpgraspError(f"--normal-k must be >= 3, got {args.normal_k}")
    check_outputs([args.mesh], [args.output])
    _check_out_file(args.output)
    config = CameraConfig(width=args.width, height=args.height, fovy=args.fov_deg * DEG,
                          distance=args.distance_m, elevation=args.elevation_deg * DEG,
                          azimuth=args.azimuth_deg * DEG, depth_noise_sigma=args.depth_noise_mm / 1000)
    from opgrasp.planner.config import PlannerConfig
    plane = _support_plane(args.support_plane)        # None: the table under the true object (or --no-support)
    job = partial_view_plan(_mesh(args) if args.mesh else args.object, views=args.views, camera_config=config,
                            seed=args.seed, gripper=args.gripper, normal_k=args.normal_k,
                            completion=args.completion, support_below=not args.no_support and plane is None,
                            planner_config=PlannerConfig(support_plane=None if args.no_support else plane))
    job.write(args.output)
    cam = job.stats["camera"]
    print(f"camera: {cam['views']} view(s) saw {cam['seen_points']} points "
          f"({', '.join(map(str, cam['seen_per_view']))} per view), completion {cam['completion']}")
    print_plan_summary(job, args.output)
    return 0


def cmd_demo(args):
    from opgrasp.demo import run_demo
    _check_sim_args(args)
    run_demo(Path(args.output), top=args.top, workers=args.workers, seed=args.seed, protocol=args.protocol,
             object_name=args.object, gripper=args.gripper)
    return 0


def cmd_view(args):
    from opgrasp.planner.grasps import read_grasp_file
    from opgrasp.planner.gripper import gripper_from_dict
    from opgrasp.planner.objects import resolve_object
    from opgrasp.results import default_protocol, file_physics
    from opgrasp.sim.viewer import view_trial
    data, grasps = read_grasp_file(args.grasps)
    if not 0 <= args.index < len(grasps):
        raise OpgraspError(f"--index {args.index} is out of range: the file holds {len(grasps)} grasps")
    view_trial(resolve_object(data["object"], base=Path(args.grasps).parent), gripper_from_dict(data["gripper"]),
               grasps.poses[args.index], physics=file_physics(data), protocol=args.protocol or default_protocol(data),
               opening=float(grasps.openings[args.index]))
    return 0


def cmd_render(args):
    import warnings

    from opgrasp.errors import OpgraspWarning
    from opgrasp.figures import render_grasp_file
    from opgrasp.sim.render import RenderConfig
    width, height = _numbers(args.size.replace("x", ","), 2, "--size")
    config = RenderConfig(width=int(width), height=int(height), fps=args.fps)
    from opgrasp.planner.grasps import read_grasp_file
    from opgrasp.results import default_protocol
    protocol = args.protocol or default_protocol(read_grasp_file(args.grasps)[0])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", OpgraspWarning)
        rendering = render_grasp_file(args.grasps, args.index, args.output, protocol=protocol, config=config)
    for w in caught:
        print(f"opgrasp: {w.message}", file=sys.stderr)
    if rendering is None:
        return 1
    r = rendering.result
    print(f"grasp {args.index} ({protocol}): {r['outcome']}; {len(rendering.frames)} frames over "
          f"{rendering.times[-1]:.2f} s simulated; wrote {rendering.path}")
    return 0


def _run_report(run, args, desc: str, report: str) -> int:
    """`paper` and `study`: run an experiment with a progress bar, print its findings."""
    from tqdm import tqdm
    if args.workers < 1:
        raise OpgraspError("--workers must be >= 1")
    with tqdm(desc=desc, unit="trial", file=sys.stderr) as bar:
        result = run(Path(args.output), quick=args.quick, workers=args.workers, seed=args.seed, progress=bar.update)
    for line in result["findings"]:
        print(line)
    print(f"wrote {Path(args.output) / report}")
    return 0


def cmd_paper(args):
    from opgrasp.experiments.paper import run_paper
    return _run_report(run_paper, args, "paper experiments", "report.md")


def cmd_study(args):
    from opgrasp.experiments.study import run_study
    return _run_report(run_study, args, "study", "study.md")


class BatchBar:
    """tqdm bar over objects for `progress(row)`; resumed objects count as done without skewing the rate."""

    def __init__(self, total: int, desc: str):
        from tqdm import tqdm
        # smoothing=0: the rate is (objects computed) / (time), objects differ too much for a moving average
        self.bar = tqdm(total=total, desc=desc, unit="obj", smoothing=0, file=sys.stderr, dynamic_ncols=True)

    def __call__(self, row: dict) -> None:
        if row.get("resumed"):
            self.bar.initial += 1   # counted as done, not in the rate
        self.bar.set_postfix_str(row["name"], refresh=False)
        self.bar.update(1)

    def close(self) -> None:
        self.bar.close()


def cmd_batch(args) -> int:
    from opgrasp.batch import resolve_objects, run_batch, summary_table
    refs = resolve_objects(args.objects)
    bar = BatchBar(len(refs), f"batch ({args.planner})")
    try:
        summary = run_batch(refs, args.output, planner=args.planner, protocol=args.protocol,
                            top=None if args.all else args.top, workers=args.workers, seed=args.seed,
                            sample=args.sample, support=args.support, scale=args.scale, use_ray=args.ray,
                            progress=bar, gripper=args.gripper, validate=args.validate,
                            validate_trials=args.validate_trials, validate_max=args.validate_max,
                            validate_nominal=args.validate_nominal, eval_perturbations=args.eval_perturbations,
                            eval_seed=args.eval_seed, eval_noise=args.eval_noise, preset=args.preset,
                            validate_reject=args.validate_reject, friction=args.friction,
                            grip_force=args.grip_force)
    finally:
        bar.close()
    print(summary_table(summary))
    for name, error in summary["errors"].items():
        print(f"error: {name}: {error}")
    resumed = len(refs) - summary["computed"]
    print(f"{summary['computed']} object(s) computed, {resumed} resumed, {len(summary['errors'])} failed, in "
          f"{summary['wall_seconds']:.1f} s; wrote {Path(args.output) / 'summary.json'} and summary.md")
    return 0


def cmd_compare(args) -> int:
    from opgrasp.batch import PLANNERS
    from opgrasp.experiments.compare import QUICK_SAMPLE, compare_markdown, compare_objects, run_compare
    refs = compare_objects(args.objects, quick=args.quick)
    bar = BatchBar(len(refs) * len(PLANNERS), "compare")
    try:
        result = run_compare(refs, args.output, top=args.top, sample=args.sample if args.sample is not None else
                             (QUICK_SAMPLE if args.quick else None), workers=args.workers, seed=args.seed,
                             support=args.support, use_ray=args.ray, progress=bar, gripper=args.gripper,
                             validate=args.validate, validate_trials=args.validate_trials,
                             validate_max=args.validate_max, validate_nominal=args.validate_nominal,
                             validate_reject=args.validate_reject,
                             eval_perturbations=args.eval_perturbations, eval_seed=args.eval_seed,
                             eval_noise=args.eval_noise, preset=args.preset, baseline=args.baseline,
                             friction=args.friction, grip_force=args.grip_force)
    finally:
        bar.close()
    print(compare_markdown(result, figure=None).split("## Per object")[0].rstrip())
    out = Path(args.output)
    print(f"wrote {out / 'compare.md'}, {out / 'compare.json'}, {out / 'compare.png'}")
    return 0


def cmd_import_acronym(args) -> int:
    from opgrasp.acronym import import_acronym
    from opgrasp.planner.grasps import write_json_atomic
    check_outputs([args.file, args.mesh], [args.output])
    _check_out_file(args.output)
    data = import_acronym(args.file, mesh=args.mesh, mesh_root=args.mesh_root, gripper=args.gripper,
                          pad_centre_z=args.pad_centre_z_m, scale=args.scale)
    write_json_atomic(args.output, data)
    q = [r["qualities"].get("flex/object_in_gripper") for r in data["grasps"]]
    print(f"imported {len(data['grasps'])} grasps on {data['object']['name']} ({data['object']['source']}); "
          f"frame map d = {data['planner']['pad_centre_z'] * 1000:.2f} mm along approach")
    if any(v is not None for v in q):
        print(f"ACRONYM (FleX) object_in_gripper: {sum(1 for v in q if v)}/{len(q)}")
    print(f"wrote {args.output}; run 'opgrasp simulate {args.output} -o OUT.results.json' (float protocol: "
          "ACRONYM's grasps know no table)")
    return 0


def cmd_export_acronym(args) -> int:
    from opgrasp.acronym import ACRONYM_PAD_CENTRE_Z, export_acronym
    check_outputs([args.grasps, args.results], [args.output, args.mesh_out])
    summary = export_acronym(args.grasps, args.output, results_path=args.results, mesh_out=args.mesh_out,
                             pad_centre_z=ACRONYM_PAD_CENTRE_Z if args.pad_centre_z_m is None else args.pad_centre_z_m)
    sim = (f", {summary['lifted']}/{summary['simulated']} lifted under '{summary['protocol']}'"
           if summary["protocol"] else ", no outcomes (give --results)")
    print(f"exported {summary['grasps']} grasps{sim}")
    if summary["mesh_file"]:
        print(f"wrote {summary['mesh_file']} (object/file)")
    print(f"wrote {args.output}")
    return 0


# ---------------------------------------------------------------------------- flags per command
def _flags_plan(p):
    _add_input(p)
    p.add_argument("-o", "--output", required=True, metavar="FILE.grasps.json")
    validation_flags(p)


def _flags_simulate(p):
    p.add_argument("grasps", metavar="FILE.grasps.json")
    _add_sim(p)
    p.add_argument("--friction", type=_friction, metavar="MU",
                   help="sliding friction of pads and object (default: the file's planner friction, else 1.0)")
    p.add_argument("--grip-force", type=_grip_force, metavar="N",
                   help="grip force per pad, N (default: the file's gripper's max_grip_force)")
    p.add_argument("-o", "--output", required=True, metavar="FILE.results.json")


def _flags_run(p):
    _add_input(p)
    _add_sim(p)
    p.add_argument("-o", "--output", required=True, metavar="FILE.grasps.json")
    p.add_argument("--results", metavar="FILE.results.json", help="default: beside the grasp file")
    p.add_argument("--view-from", choices=("model", "camera"), default="model",
                   help="model: sample the whole surface; camera: plan from simulated depth cameras (partial views)")
    p.add_argument("--views", type=int, default=2, help="cameras around the object for --view-from camera (default 2)")
    validation_flags(p, default=20)


def _flags_demo(p):
    p.add_argument("-o", "--output", default="opgrasp-demo", metavar="DIR", help="report folder (default opgrasp-demo)")
    _add_sim(p, top_default=20, protocol_default="table")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--object", default="box", help="builtin or everyday object (default box)")
    _add_gripper(p)


def _flags_view(p):
    p.add_argument("grasps", metavar="FILE.grasps.json")
    p.add_argument("--index", type=int, default=0, help="grasp index in the file (default 0)")
    p.add_argument("--protocol", choices=("table", "float"), default=None,
                   help="default: table when the grasp file records a support, else float")



def _flags_render(p):
    p.add_argument("grasps", metavar="FILE.grasps.json")
    p.add_argument("--index", type=int, default=0, help="grasp index in the file (default 0, the best)")
    p.add_argument("--protocol", choices=("table", "float"), default=None,
                   help="default: table when the grasp file records a support, else float")
    p.add_argument("--fps", type=float, default=15.0, help="frames per simulated second (default 15)")
    p.add_argument("--size", default="320x240", metavar="WxH", help="frame size in pixels (default 320x240)")
    p.add_argument("-o", "--output", required=True, metavar="trial.gif",
                   help=".gif, .mp4 (needs imageio-ffmpeg) or .png (the last frame)")


def _flags_paper(p):
    p.add_argument("-o", "--output", default="paper-report", metavar="DIR")
    p.add_argument("--quick", action="store_true", help="small samples (for CI)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)


def _flags_study(p):
    p.add_argument("-o", "--output", required=True, metavar="DIR")
    p.add_argument("--quick", action="store_true", help="two objects, two regimes, one trial per pose (seconds)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)


def _flags_batch(p):
    from opgrasp.batch import PLANNERS, PRESETS, RAY_EXTRA
    p.add_argument("objects", metavar="DIR_OR_SET",
                   help="a folder of meshes (or with an objects.json index), 'everyday', 'builtin', "
                        "'random_urdfs', or 'everyday:NAME,NAME'")
    p.add_argument("-o", "--output", required=True, metavar="OUT",
                   help="results folder (created; a rerun with the same settings resumes, other settings are refused)")
    p.add_argument("--planner", choices=PLANNERS, default="paper",
                   help="paper: opgrasp's planner after the paper (default), or the antipodal baseline")
    p.add_argument("--preset", choices=PRESETS, default="everyday",
                   help="the paper planner's settings: everyday (default) or paper (the paper's pipeline exactly)")
    p.add_argument("--protocol", choices=("table", "float"), default="table",
                   help="table: pick-up (paper); float: stability alone")
    p.add_argument("--top", type=int, default=10, help="simulate the K best grasps of each object (default 10)")
    p.add_argument("--all", action="store_true", help="simulate every grasp (overrides --top)")
    p.add_argument("--sample", type=int, help="also simulate a seeded random sample of N of the other grasps")
    p.add_argument("--workers", type=int, default=1, help="objects at once: processes, or local Ray CPUs (default 1)")
    p.add_argument("--ray", nargs="?", const=True, default=None, metavar="ADDRESS",
                   help=f"run on Ray (needs '{RAY_EXTRA}'): a cluster's ADDRESS, or a local Ray when none")
    p.add_argument("--no-support", dest="support", action="store_false", default=None,
                   help="plan as if there were no table (default: both planners avoid the table at z = 0 "
                        "under --protocol table)")
    p.add_argument("--scale", type=float, help="multiply the folder's mesh coordinates by this (0.001 for mm)")
    p.add_argument("--seed", type=int, default=0, help="random seed for sampling, planning and grasp samples")
    _add_gripper(p)
    _add_pads(p)
    validation_flags(p, default=20)
    _eval_flags(p)


def _eval_flags(p):
    p.add_argument("--eval-perturbations", type=_positive_int, metavar="M", default=None,
                   help="also run the simulated top 10 under M fresh perturbations (out-of-sample; default off)")
    p.add_argument("--eval-seed", type=int, metavar="S", default=None,
                   help="seed of those perturbations (default: --seed + 1; must differ from the validation's)")
    p.add_argument("--eval-noise", choices=("full", "pose"), default="full",
                   help="what those perturbations vary: full = hand pose, friction and mass as validation "
                        "(default); pose = the hand-pose error alone, at the object's own mass and friction")


def _flags_compare(p):
    from opgrasp.experiments.compare import QUICK_OBJECTS, QUICK_SAMPLE
    p.add_argument("objects", nargs="?", default="everyday", metavar="SET",
                   help="a set or folder as for 'opgrasp batch' (default everyday)")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="report folder (reruns resume)")
    p.add_argument("--top", type=int, default=10, help="with --sample: the K best grasps always simulated (default 10)")
    p.add_argument("--sample", type=int, help="simulate the best K plus a seeded sample of N of the other grasps "
                   f"(default: every grasp; {QUICK_SAMPLE} with --quick)")
    p.add_argument("--quick", action="store_true", help=f"a few objects ({', '.join(QUICK_OBJECTS)}) and a small sample")
    p.add_argument("--workers", type=int, default=1, help="objects at once (default 1)")
    p.add_argument("--ray", nargs="?", const=True, default=None, metavar="ADDRESS", help="run the batches on Ray")
    p.add_argument("--no-support", dest="support", action="store_false",
                   help="neither planner is told about the table (default: both avoid it)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--preset", choices=("everyday", "paper"), default="everyday",
                   help="the paper planner's settings: everyday (default) or paper (the paper's pipeline exactly)")
    p.add_argument("--baseline", metavar="SUMMARY", help="join this earlier antipodal summary.json instead of rerunning "
                   "the baseline (refused unless its settings, objects and MuJoCo version are this run's)")
    _add_gripper(p)
    p.add_argument("--friction", type=_friction, metavar="MU",
                   help="sliding friction of the pads for every trial of both planners (default 1.0) and the "
                        "paper planner's hold test; validation draws [MU/2, MU]")
    p.add_argument("--grip-force", type=_grip_force, metavar="N",
                   help="grip force per pad for both planners and every trial, N (default: the gripper's "
                        "max_grip_force, 20 N for plate)")
    validation_flags(p, default=20)   # both planners, as batch
    _eval_flags(p)


def _flags_view_plan(p):
    from opgrasp.partial_view import COMPLETIONS
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--object", metavar="NAME", help="builtin object or everyday-set name")
    src.add_argument("--mesh", metavar="PATH", help="mesh file in metres (see --scale)")
    p.add_argument("--scale", type=float, help="multiply mesh coordinates by this")
    p.add_argument("--views", type=int, default=2, help="cameras evenly spaced in azimuth (default 2)")
    p.add_argument("--completion", choices=COMPLETIONS, default="none",
                   help="none: plan on seen points only; mirror: assume the back mirrors the front (default none)")
    p.add_argument("--width", type=int, default=160, help=f"image width, pixels, 2 to {MAX_IMAGE_PIXELS} (default 160)")
    p.add_argument("--height", type=int, default=120, help=f"image height, pixels, 2 to {MAX_IMAGE_PIXELS} (default 120)")
    p.add_argument("--fov-deg", type=float, default=45.0, help="vertical field of view, degrees (default 45)")
    p.add_argument("--distance-m", type=float, default=0.5, help="camera distance to the object centre, m (default 0.5)")
    p.add_argument("--elevation-deg", type=float, default=30.0, help="camera elevation, degrees (default 30)")
    p.add_argument("--azimuth-deg", type=float, default=0.0, help="azimuth of the first camera, degrees (default 0)")
    p.add_argument("--depth-noise-mm", type=float, default=1.0, help="range noise sigma, mm (default 1)")
    p.add_argument("--normal-k", type=int, default=16, help="neighbours for normal estimation (default 16)")
    table = p.add_mutually_exclusive_group()
    table.add_argument("--support-plane", nargs="?", const="auto", metavar="NX,NY,NZ,D",
                       help="the table (default, or alone: under the true object's lowest point)")
    table.add_argument("--no-support", action="store_true", help="plan free-floating, with no table")
    _add_gripper(p)
    p.add_argument("--seed", type=int, default=0, help="depth noise and LMedS seed (default 0)")
    p.add_argument("-o", "--output", required=True, metavar="FILE.grasps.json")


def _flags_import_acronym(p):
    from opgrasp.acronym import ACRONYM_PAD_CENTRE_Z
    p.add_argument("file", metavar="FILE.h5")
    p.add_argument("--mesh", metavar="PATH", help="the object's mesh (default: object/file under --mesh-root)")
    p.add_argument("--mesh-root", metavar="DIR", help="folder object/file is relative to (default: the .h5's folder)")
    p.add_argument("--scale", type=float, help="metres per mesh unit (default: object/scale)")
    p.add_argument("--gripper", help="our gripper to simulate them with (default: the file's if exported by opgrasp, else franka)")
    p.add_argument("--pad-centre-z-m", type=float, help="pad centre along ACRONYM's approach axis, m "
                   f"(default: the file's, else {ACRONYM_PAD_CENTRE_Z:g})")
    p.add_argument("-o", "--output", required=True, metavar="FILE.grasps.json")


def _flags_export_acronym(p):
    from opgrasp.acronym import ACRONYM_PAD_CENTRE_Z
    p.add_argument("grasps", metavar="FILE.grasps.json")
    p.add_argument("--results", metavar="FILE.results.json", help="simulated outcomes to store as qualities")
    p.add_argument("--mesh-out", metavar="MESH.obj", help="also write the object's mesh here and name it in "
                   "object/file (default: a builtin's object/file is its name, builtin:NAME)")
    p.add_argument("--pad-centre-z-m", type=float, help=f"pad centre along ACRONYM's approach axis, m (default {ACRONYM_PAD_CENTRE_Z:g})")
    p.add_argument("-o", "--output", required=True, metavar="FILE.h5")


# name: (help, flags, command); the README's command table follows this one.
COMMANDS = {
    "plan": ("plan grasp candidates and write a grasp file", _flags_plan, cmd_plan),
    "simulate": ("execute a grasp file's grasps in MuJoCo", _flags_simulate, cmd_simulate),
    "run": ("plan, then simulate the candidates", _flags_run, cmd_run),
    "demo": ("plan and simulate the builtin box; write a small report with a picture", _flags_demo, cmd_demo),
    "view": ("open MuJoCo's viewer on one trial (needs a display)", _flags_view, cmd_view),
    "render": ("simulate one grasp and render its trial to a GIF, MP4 or PNG (headless)", _flags_render, cmd_render),
    "paper": ("reproduce the paper's experiments and test its criterion in physics", _flags_paper, cmd_paper),
    "study": ("the contact-area criterion where grasps fail: friction x grip force x mass sweep", _flags_study, cmd_study),
    "batch": ("plan and simulate every object of a folder or set; resumable", _flags_batch, cmd_batch),
    "compare": ("the paper planner vs the antipodal baseline, simulated side by side", _flags_compare, cmd_compare),
    "view-plan": ("plan from a simulated depth camera's partial view (executes on the true object)",
                  _flags_view_plan, cmd_view_plan),
    "import-acronym": ("import grasps from an ACRONYM-layout HDF5 file into a grasp file",
                       _flags_import_acronym, cmd_import_acronym),
    "export-acronym": ("export a grasp file (and its outcomes) to the ACRONYM HDF5 layout",
                       _flags_export_acronym, cmd_export_acronym),
}


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="opgrasp", description="Plate-gripper grasp planning from oriented points "
                     "(Yamazaki et al.), every grasp checked in MuJoCo.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name, (help_text, flags, func) in COMMANDS.items():
        p = sub.add_parser(name, help=help_text)
        flags(p)
        p.set_defaults(func=func)
    return parser


# ---------------------------------------------------------------------------- main
def _bar_open() -> bool:
    """Whether a progress bar may still own the terminal line (so the error starts a new one)."""
    try:
        from tqdm import tqdm
        return bool(getattr(tqdm, "_instances", None))
    except ImportError:
        return False


def _terminate(signum, frame):
    """SIGTERM unwinds like Ctrl-C, so every pool is terminated and no output is half-written."""
    raise KeyboardInterrupt


def _warn(message, category, filename, lineno, file=None, line=None):
    if issubclass(category, OpgraspWarning):
        prefix = "\n" if _bar_open() else ""      # a progress bar may own the line
        print(f"{prefix}opgrasp: warning: {message}", file=sys.stderr)
    else:
        sys.stderr.write(warnings.formatwarning(message, category, filename, lineno, line))


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        previous = signal.signal(signal.SIGTERM, _terminate)
    except ValueError:      # not the main thread (an embedding application): leave signals alone
        previous = None
    shown = warnings.showwarning
    warnings.showwarning = _warn
    try:
        return args.func(args)
    except OpgraspError as exc:
        message = str(exc).replace("\n", " ")
        print(f"\nopgrasp: error: {message}" if _bar_open() else f"opgrasp: error: {message}", file=sys.stderr)
        return 2
    except OSError as exc:      # a file system refusal (permissions, full disk): still one line
        print(f"opgrasp: error: {exc.strerror or exc}: {exc.filename or ''}; check the path and permissions",
              file=sys.stderr)
        return 2
    except MemoryError:
        print("opgrasp: error: out of memory; use a smaller input (points, image size, --top)", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("opgrasp: interrupted", file=sys.stderr)
        return 130
    finally:
        warnings.showwarning = shown
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
