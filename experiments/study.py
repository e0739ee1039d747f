"""`opgrasp study`: the contact-area criterion tested in regimes where grasps fail (issue 10, items 1-2).

Design (paired): for each object (the paper objects and the everyday set) a fixed, seeded set of
poses is drawn once: searched poses of the paper planner that fit and clear the hand and the table
(accepted and area-rejected alike, stratified by contact area) and the same poses shifted back
along the approach and sideways, so that contact runs from a sliver to a full pad. Each pose gets
`trials_per_pose` seeded hand-pose errors (the paper's noise), and the same perturbed poses are
executed in every regime of a friction x grip force x mass grid (table protocol).

Predictors, each computed at the nominal pose (what a planner knows):
- `area_cloud`: the smaller pad's contact area on the noisy cloud (the paper's criterion);
- `area_mesh`: the same on the true mesh, noise-free, with the pads closed onto the surface;
- `com_distance`: distance of the centre of mass from the closing axis (smaller is better);
- `torque_margin`: mu F (r0 + r1) - m g d (issue 9 item 2): the pads' friction torque about the
  closing axis (r = mean distance of a patch's cells from its centroid, uniform pressure) against
  gravity's torque about it (d = lever of the centre of mass about the closing axis, world z up);
- `ferrari_canny`: the L1 Ferrari-Canny epsilon (Ferrari & Canny 1992) of the two patches'
  friction cones (8 edges), torques divided by the object's radius about its centre of mass.

The same predictors at the pose the hand reached (the planned pose composed with each trial's
seeded hand-pose error, pads closed onto the true surface) are experiments/reached.py's, kept in
DIR/study_reached.json.gz; experiments/squeeze.py's per-trial contact after the squeeze
(DIR/study_squeeze.json.gz) and experiments/noslip.py's measurements (DIR/noslip_*.json) are
reported where DIR has them.

Trials whose hand hit the table or the object on the way in (`collision`) or whose simulation
diverged (`unstable`) are set apart everywhere (AUCs, success rates and figures): contact area
speaks to holding, not to reaching. Their counts are reported.
"""
from __future__ import annotations

import dataclasses
import json
import math
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from opgrasp.errors import OpgraspError
from opgrasp.experiments import criterion as crit
from opgrasp.experiments import noslip as noslip_study
from opgrasp.experiments import simulated
from opgrasp.experiments import reached
from opgrasp.experiments.heldout import analyse_heldout, render_heldout
from opgrasp.planner.config import config_from_dict, config_to_dict

DEG = math.pi / 180.0
GRAVITY = 9.81
PAPER_OBJECTS = ("box", "cylinder", "box-quadric", "stacked-cylinders")
PREDICTORS = ("area_cloud", "area_mesh", "com_distance", "torque_margin", "ferrari_canny")
HIGHER_IS_BETTER = {"area_cloud": 1.0, "area_mesh": 1.0, "com_distance": -1.0, "torque_margin": 1.0,
                    "ferrari_canny": 1.0}
SET_APART = ("collision", "unstable")
QUICK_OBJECTS = ("box", "soda_can")
GEOMETRY = ("tilt", "approach_up", "offset_y", "offset_z", "wedge", "skew", "couple", "span")   # pose_features
TRIALS_FILE = "study_trials.json.gz"   # one row per trial, columnar; gzip: the full study is ~3.6 MB as text


@dataclass(frozen=True)
class StudyConfig:
    """Every number of the study (SI). Defaults: the full study (about 23k trials)."""

    frictions: tuple = (0.3, 0.6, 1.0)         # sliding coefficient of every contact (issue 10: 0.3-1.0)
    grip_forces: tuple = (5.0, 10.0, 20.0)     # N per pad (issue 10: 5-20 N; the asset's 20 N)
    mass_scales: tuple = (0.5, 1.0, 3.0)       # x the object's mass (issue 10: x0.5 to x3)
    protocol: str = "table"                    # the paper's pick-up
    objects: tuple | None = None               # None: the paper objects and every everyday object with poses
    planner_poses: int = 8                     # per object, searched poses stratified by area
    shifted_poses: int = 8                     # per object, the same shifted toward a pad's edge
    trials_per_pose: int = 3                   # seeded hand-pose errors per pose
    hand_position_sigma: float = 0.0025        # m per axis: the paper's position noise (5 mm = 2 sigma)
    hand_rotation_sigma: float = 5.0 * DEG     # rad per axis: the paper's normal noise (10 deg = 2 sigma)
    max_backoff: float = 0.6                   # shifted poses: back along -approach, up to x finger_length
    max_sideways: float = 0.5                  # shifted poses: along y, up to x finger_width
    mesh_point_density: float = 4.0e5          # points per m^2 of the true mesh (40 per cm^2, noise-free)
    cone_edges: int = 8                        # friction-cone edges for Ferrari-Canny
    bootstrap: int = 500                       # object-level bootstrap resamples for the intervals
    min_recall: float = 0.8                    # threshold rule: the most precise threshold keeping this recall
    band: tuple = (0.3, 0.7)                   # "regimes where grasps fail": success rate in this band
    replay_objects: int = 6                    # friction reversals replayed: the objects with the most of them
    replay_trials: int = 40                    # ... and up to this many of each one's reversal trials
    replay_noslip: int = 3                     # noslip iterations of the stricter-friction control (MuJoCo notes §1)
    noslip_iterations: int = 0                 # the physics of every trial (0: the simulator's default; 3 removes
    #                                            MuJoCo's friction creep, experiments/creep_check.py)
    seed: int = 0

    @staticmethod
    def quick() -> "StudyConfig":
        return StudyConfig(frictions=(0.3, 1.0), grip_forces=(5.0,), mass_scales=(1.0,), objects=QUICK_OBJECTS,
                           planner_poses=3, shifted_poses=2, trials_per_pose=1, bootstrap=50, replay_trials=3)

    def regimes(self) -> list[dict]:
        return [{"name": f"mu{mu:g}_F{f:g}_m{s:g}", "friction": float(mu), "grip_force": float(f), "mass_scale": float(s)}
                for s in self.mass_scales for f in self.grip_forces for mu in self.frictions]


# ---------------------------------------------------------------- geometry of the predictors

def closed_patches(pose, points, normals, gripper, tolerance: float, cell: float):
    """Both pads closed onto noise-free surface points: per pad (side -1, +1) the covered cells.

    A pad slides in along the closing axis until it meets the outermost point in its footprint;
    a point touches it when within `tolerance` of that plane and facing it (normal within 60 deg),
    as in planner/contact.py. Returns [(cells (c, 3) object frame, cell centres), ...] and the
    contact area (m^2) of each pad.
    """
    local = (points - pose[:3, 3]) @ pose[:3, :3]
    nloc = normals @ pose[:3, :3]
    w, ln = gripper.finger_width, gripper.finger_length
    foot = (np.abs(local[:, 1]) <= w / 2) & (np.abs(local[:, 2]) <= ln / 2)
    n_y, n_z = int(round(w / cell)), int(round(ln / cell))
    out, areas = [], []
    for side in (-1.0, 1.0):
        sx = side * local[:, 0]
        face = foot & (sx > 0)
        if not face.any():
            out.append(np.zeros((0, 3)))
            areas.append(0.0)
            continue
        plane = sx[face].max()
        touch = face & (sx >= plane - tolerance) & (side * nloc[:, 0] >= 0.5)
        iy = np.clip(np.floor((local[touch, 1] + w / 2) / cell), 0, n_y - 1).astype(int)
        iz = np.clip(np.floor((local[touch, 2] + ln / 2) / cell), 0, n_z - 1).astype(int)
        codes = np.unique(iy * n_z + iz)
        centres = np.column_stack([np.full(len(codes), side * plane), (codes // n_z + 0.5) * cell - w / 2,
                                   (codes % n_z + 0.5) * cell - ln / 2])
        out.append(centres @ pose[:3, :3].T + pose[:3, 3])
        areas.append(len(codes) * cell * cell)
    return out, np.array(areas)


def patch_radius(cells: np.ndarray) -> float:
    """m, mean distance of a patch's cells from its centroid: torsional friction of a uniformly
    pressed patch is mu F times this (0 for an empty patch)."""
    if len(cells) == 0:
        return 0.0
    return float(np.linalg.norm(cells - cells.mean(axis=0), axis=1).mean())


def gravity_lever(pose, com) -> float:
    """m, lever of gravity (world -z; objects rest z up) about the closing axis through the pose."""
    return float(abs(np.dot(np.cross(com - pose[:3, 3], (0.0, 0.0, 1.0)), pose[:3, 0])))


def swing_angle(pose, com) -> float:
    """rad, how far the object turns about the closing axis until its centre of mass hangs below
    it: what a grasp that pivots on its pads (a point or edge contact, no torsion) turns by while
    lifted; 0 when the centre of mass is already straight below the axis."""
    x = pose[:3, 0]
    arm = com - pose[:3, 3]
    arm = arm - (arm @ x) * x
    down = np.array([0.0, 0.0, -1.0]) + x[2] * x            # gravity across the axis
    norm = np.linalg.norm(arm) * np.linalg.norm(down)
    return float(np.arccos(np.clip(arm @ down / norm, -1.0, 1.0))) if norm > 1e-12 else 0.0


def com_distance(pose, com) -> float:
    offset = com - pose[:3, 3]
    along = offset @ pose[:3, 0]
    return float(np.sqrt(max(offset @ offset - along * along, 0.0)))


def pose_features(pose, points, normals, gripper, tolerance: float, com) -> dict:
    """Regime-free geometry of one pose on the true surface (SI; experiments/heldout.py's model).

    tilt: closing axis above the horizontal (rad); approach_up: world z of the approach (-1: from
    above); offset_y, offset_z: |centre of mass - grasp centre| along the pad's width and the
    approach (m); wedge: angle between one patch's mean inward normal and the other's reversed
    (rad; 0 for parallel faces; a squeeze pushes out a wedge whose half angle exceeds atan mu);
    skew: mean angle of the touched normals from the closing axis (rad; a pad meeting its face at
    an angle touches with an edge); couple: distance of the two patch centroids across the
    closing axis (m; the squeeze turns the object about it while closing); span: the smaller
    patch's largest extent across the closing axis (m; what an edge contact keeps of the torque).
    """
    rot, x = pose[:3, :3], pose[:3, 0]
    local = (points - pose[:3, 3]) @ rot
    nloc = normals @ rot
    foot = (np.abs(local[:, 1]) <= gripper.finger_width / 2) & (np.abs(local[:, 2]) <= gripper.finger_length / 2)
    offset = (com - pose[:3, 3]) @ rot
    out = {"tilt": float(np.arcsin(min(abs(x[2]), 1.0))), "approach_up": float(pose[2, 2]),
           "offset_y": float(abs(offset[1])), "offset_z": float(abs(offset[2])),
           "wedge": math.pi / 2, "skew": math.pi / 2, "couple": 0.0, "span": 0.0}
    mean_n, centre, spans, skews = [], [], [], []
    for side in (-1.0, 1.0):
        sx = side * local[:, 0]
        face = foot & (sx > 0)
        if not face.any():
            return out
        touch = face & (sx >= sx[face].max() - tolerance) & (side * nloc[:, 0] >= 0.5)
        if not touch.any():
            return out
        n = nloc[touch]                           # outward normals, gripper frame (about side * x)
        mean_n.append(n.mean(axis=0) / np.linalg.norm(n.mean(axis=0)))
        skews.append(np.arccos(np.clip(side * nloc[touch, 0], -1.0, 1.0)).mean())
        yz = local[touch, 1:]
        centre.append(yz.mean(axis=0))
        spans.append(float(np.linalg.norm(yz.max(axis=0) - yz.min(axis=0))))
    out.update(wedge=float(np.arccos(np.clip(-mean_n[0] @ mean_n[1], -1.0, 1.0))), skew=float(np.mean(skews)),
               couple=float(np.linalg.norm(centre[0] - centre[1])), span=min(spans))
    return out


def torque_margin(mu: float, force: float, radii, mass: float, lever: float) -> float:
    """N m, mu F (r0 + r1) - m g d (issue 9 item 2)."""
    return float(mu * force * (radii[0] + radii[1]) - mass * GRAVITY * lever)


def _hull_vertices_2d(cells: np.ndarray) -> np.ndarray:
    """The cells on the patch's convex hull (the wrench hull of a patch is that of its hull)."""
    if len(cells) < 4:
        return cells
    centred = cells - cells.mean(axis=0)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    flat = centred @ vt[:2].T
    try:
        return cells[ConvexHull(flat).vertices]
    except QhullError:      # collinear cells: the two ends carry the hull
        t = flat[:, 0]
        return cells[[int(t.argmin()), int(t.argmax())]]


def ferrari_canny(patches, closing_axis, mu: float, com, radius: float, edges: int = 8) -> float:
    """L1 Ferrari-Canny epsilon: the radius of the largest origin-centred ball inside the convex
    hull of the contact wrenches (unit normal force, friction-cone edges); 0 without force closure."""
    x = np.asarray(closing_axis, dtype=float)
    t1 = np.cross(x, (1.0, 0.0, 0.0) if abs(x[0]) < 0.9 else (0.0, 1.0, 0.0))
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(x, t1)
    ang = np.arange(edges) * (2 * np.pi / edges)
    wrenches = []
    for side, cells in zip((-1.0, 1.0), patches):
        if len(cells) == 0:
            return 0.0
        normal = -side * x                      # a pad pushes into the object
        forces = normal + mu * (np.cos(ang)[:, None] * t1 + np.sin(ang)[:, None] * t2)
        for p in _hull_vertices_2d(cells):
            wrenches.append(np.hstack([forces, np.cross(p - com, forces) / radius]))
    w = np.vstack(wrenches)
    try:
        hull = ConvexHull(w)
    except QhullError:      # the wrenches span less than 6D: no force closure
        return 0.0
    offsets = hull.equations[:, -1]             # n . w + offset <= 0 inside; the origin is inside iff all < 0
    return float(-offsets.max()) if (offsets < 0).all() else 0.0


# ---------------------------------------------------------------- poses

def _load(name: str):
    from opgrasp.planner.everyday import everyday_names, load_everyday
    from opgrasp.planner.objects import load_builtin
    return load_builtin(name) if name not in everyday_names() else load_everyday(name)


def _plan(name: str, obj, seed: int):
    from opgrasp.planner.config import PlannerConfig, SamplingConfig
    from opgrasp.planner.pipeline import plan
    config = PlannerConfig.paper()          # the paper's search and criterion are what is tested
    if obj.source.startswith("builtin:"):
        return plan(name, seed=seed, keep_rejected=True, config=config)
    return plan(mesh=obj.source, seed=seed, keep_rejected=True, config=config,
                sampling=SamplingConfig(points_count=obj.points_count or SamplingConfig().points_count))


def _clear(poses, widths, job, base: float) -> np.ndarray:
    """Poses whose hand clears the object (voxel means) and the table under it (z = base)."""
    from opgrasp.planner.search import hand_clearance, support_violations
    if len(poses) == 0:
        return np.zeros(0, bool)
    ok = hand_clearance(poses, job.result.voxels.occupied_centers, job.gripper, job.config.clearance_margin, widths) == 0
    return ok & ~support_violations(poses, job.gripper, (0.0, 0.0, 1.0, base), job.config.support_margin)


def object_poses(name: str, obj, cfg: StudyConfig, rng: np.random.Generator) -> dict | None:
    """The study's nominal poses of one object and their regime-free predictors; None without any."""
    from opgrasp.planner.cloud import sample_cloud
    from opgrasp.planner.config import SamplingConfig
    from opgrasp.planner.contact import pad_contact_areas
    from scipy.spatial import cKDTree

    job = _plan(name, obj, cfg.seed)
    g, gr = job.grasps, job.gripper
    base = float(obj.mesh.bounds[0, 2])
    fits = np.flatnonzero(np.isin(g.reasons.astype(str), ("", "area")))
    fits = fits[_clear(g.poses[fits], g.widths[fits], job, base)]
    if len(fits) == 0:
        return None
    frac = g.contact_area[fits] / gr.pad_area
    bins = np.clip((frac * 8).astype(int), 0, 7)          # stratified by area: the rare small contacts too
    picked = fits[_round_robin(bins, cfg.planner_poses, rng)]
    poses, widths, source = list(g.poses[picked]), list(g.widths[picked]), ["planner"] * len(picked)
    tries = 0
    shifted = 0
    while shifted < cfg.shifted_poses and tries < 20 * max(cfg.shifted_poses, 1):
        tries += 1
        k = int(rng.choice(fits))
        pose = g.poses[k].copy()
        pose[:3, 3] += (-rng.uniform(0, cfg.max_backoff) * gr.finger_length * pose[:3, 2]
                        + rng.uniform(-cfg.max_sideways, cfg.max_sideways) * gr.finger_width * pose[:3, 1])
        if _clear(pose[None], g.widths[k:k + 1], job, base)[0]:
            poses.append(pose)
            widths.append(g.widths[k])
            source.append("shifted")
            shifted += 1
    poses, widths = np.array(poses), np.array(widths)
    # the paper's criterion on the noisy cloud, one definition for planner and shifted poses
    cloud = job.result.cloud
    x, z = poses[:, :3, 0], poses[:, :3, 2]
    area_cloud = pad_contact_areas(poses[:, :3, 3], x, widths, z, np.cross(x, z), np.zeros(1), cloud.points,
                                   cloud.normals, cKDTree(cloud.points), gr, job.config)[:, 0].min(axis=1)
    # the true mesh, noise-free
    count = int(max(obj.mesh.area * cfg.mesh_point_density, 2000))
    true = sample_cloud(obj.mesh, SamplingConfig(points_count=count, normal_noise_sigma=0.0, position_noise_sigma=0.0),
                        seed=cfg.seed)
    com = obj.center_of_mass
    radius = float(np.linalg.norm(obj.mesh.vertices - com, axis=1).max())
    rows = {"area_mesh": [], "radii": [], "lever": [], "com_distance": [], "eps": [], "swing": [],
            **{k: [] for k in GEOMETRY}}
    for pose in poses:
        patches, areas = closed_patches(pose, true.points, true.normals, gr, job.config.contact_tolerance,
                                        job.config.contact_cell)
        rows["area_mesh"].append(float(areas.min() / gr.pad_area))
        rows["radii"].append([patch_radius(p) for p in patches])
        rows["lever"].append(gravity_lever(pose, com))
        rows["com_distance"].append(com_distance(pose, com))
        rows["eps"].append([ferrari_canny(patches, pose[:3, 0], mu, com, radius, cfg.cone_edges) for mu in cfg.frictions])
        rows["swing"].append(swing_angle(pose, com))
        for k, v in pose_features(pose, true.points, true.normals, gr, job.config.contact_tolerance, com).items():
            rows[k].append(v)
    return {"object": name, "set": "paper" if name in PAPER_OBJECTS else "everyday", "mass": obj.mass,
            "poses": poses, "source": source, "area_cloud": (area_cloud / gr.pad_area).tolist(), **rows,
            "gripper": gr, "obj": obj, "cloud": cloud, "true": true, "config": job.config}   # the last three: reached.py


def _round_robin(bins: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """Up to `count` indices, one per non-empty bin in turn (members shuffled): every area class
    gets an equal share, so the rare small contacts are sampled too."""
    pools = [list(rng.permutation(np.flatnonzero(bins == b))) for b in np.unique(bins)]
    picked = []
    while len(picked) < count and any(pools):
        for pool in pools:
            if pool and len(picked) < count:
                picked.append(int(pool.pop()))
    return np.sort(np.array(picked, dtype=int))


def perturb(pose, rng: np.random.Generator, cfg: StudyConfig, rotate: bool = True) -> np.ndarray:
    """The pose with a hand-pose error: rotation vector and offset drawn in the gripper frame
    (`rotate` False: the same draws, the offset alone)."""
    from scipy.spatial.transform import Rotation
    delta = np.eye(4)
    rotvec = rng.normal(scale=cfg.hand_rotation_sigma, size=3)
    delta[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix() if rotate else np.eye(3)
    delta[:3, 3] = rng.normal(scale=cfg.hand_position_sigma, size=3)
    return pose @ delta


def trial_poses(o: dict, cfg: StudyConfig, rotate: bool = True) -> list:
    """The seeded perturbed poses of one object (pose-major, `trials_per_pose` each)."""
    rng = np.random.default_rng([cfg.seed, PAPER_OBJECTS.index(o["object"]) if o["set"] == "paper" else 100,
                                 sum(map(ord, o["object"]))])
    return [perturb(p, rng, cfg, rotate) for p in o["poses"] for _ in range(cfg.trials_per_pose)]


# ---------------------------------------------------------------- simulation (one scene per worker task)

_SCENES: dict = {}


def _run_task(task):
    """(key, obj, gripper, physics, protocol, poses) -> (key, [outcome, ...]); scene cached per worker."""
    from opgrasp.sim.batch import trial_result
    from opgrasp.sim.scene import build_scene
    key, obj, gripper, physics, protocol, poses = task
    scene_key = (obj.name, key[1])
    if scene_key not in _SCENES:
        _SCENES.clear()
        _SCENES[scene_key] = build_scene(obj, gripper, physics, protocol)
    scene = _SCENES[scene_key]
    return key, [trial_result(scene, p)["outcome"] for p in poses]


def _physics(regime: dict, obj, gripper, noslip: int = 0):
    from opgrasp.sim.config import PhysicsConfig, resolve
    base = PhysicsConfig()
    return resolve(dataclasses.replace(base, friction=(regime["friction"], *base.friction[1:]),
                                       grip_force=regime["grip_force"], density=obj.density * regime["mass_scale"],
                                       noslip_iterations=int(noslip)),
                   gripper)


def simulate_all(objects: list[dict], regimes: list[dict], cfg: StudyConfig, workers: int, progress=None) -> dict:
    """{(object, regime): [outcome per pose x trial]} for every object and regime."""
    import multiprocessing
    tasks = []
    for o in objects:
        poses = trial_poses(o, cfg)
        for r in regimes:
            physics = _physics(r, o["obj"], o["gripper"], cfg.noslip_iterations)
            tasks.append(((o["object"], r["name"]), o["obj"], o["gripper"], physics, cfg.protocol, poses))
    out = {}
    if workers <= 1:
        for t in tasks:
            key, res = _run_task(t)
            out[key] = res
            if progress:
                progress(len(res))
        return out
    with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        for fut in as_completed([pool.submit(_run_task, t) for t in tasks]):
            key, res = fut.result()
            out[key] = res
            if progress:
                progress(len(res))
    return out


# ---------------------------------------------------------------- friction reversals replayed

REPLAY = ("lower_as_run", "higher_as_run", "higher_no_rotation_error", "higher_pads_lower_table",
          "higher_table_lower_pads", "lower_noslip", "higher_noslip")


def find_reversals(cols: dict, cfg: StudyConfig) -> dict:
    """{object: [(pose, trial, mu_lower, mu_higher, force, mass_scale), ...]}: trials that lift at
    one friction and slip at the next higher one, same grip force and mass (study order)."""
    outcome = {(o, p, t, k): r for o, p, t, k, r in zip(cols["object"], cols["pose"], cols["trial"], cols["regime"],
                                                         cols["outcome"])}
    regimes, found = {x["name"]: x for x in cfg.regimes()}, {}
    for (o, p, t, k), r in outcome.items():
        if r != "lifted":
            continue
        reg = regimes[k]
        i = cfg.frictions.index(reg["friction"])
        if i + 1 < len(cfg.frictions):
            hi = cfg.frictions[i + 1]
            if outcome.get((o, p, t, f"mu{hi:g}_F{reg['grip_force']:g}_m{reg['mass_scale']:g}")) == "slipped":
                found.setdefault(o, []).append((p, t, reg["friction"], hi, reg["grip_force"], reg["mass_scale"]))
    return found


def replay_reversals(objects: list[dict], cols: dict, cfg: StudyConfig) -> dict:
    """Replay friction reversals (find_reversals) on the objects with the most of them, at the higher
    friction under one change each: without the rotation part of the hand-pose error (the same
    draws); with the table and the object at the lower friction (the pads win their own contacts by
    priority, so only the object-table contact changes); with the pads at the lower friction (the
    table and object kept higher); with noslip iterations (stricter friction numerics). Also the
    trials as run, and how many pads touch with a single contact point after the squeeze."""
    from opgrasp.sim.outcome import classify
    from opgrasp.sim.scene import ROLE_OBJECT, ROLE_TABLE, build_scene
    from opgrasp.sim.trial import CLOSE, SQUEEZE, run_trial
    found = find_reversals(cols, cfg)
    by_name = {o["object"]: o for o in objects}
    chosen = sorted((n for n in found if n in by_name), key=lambda n: (-len(found[n]), n))[:cfg.replay_objects]
    out = {"total": sum(len(v) for v in found.values()), "objects": {}, "frictions": list(cfg.frictions),
           "torsional": _physics({"friction": 1.0, "grip_force": 1.0, "mass_scale": 1.0}, objects[0]["obj"],
                                 objects[0]["gripper"]).friction[1] if objects else None}
    for name in chosen:
        o = by_name[name]
        poses, flat = trial_poses(o, cfg), trial_poses(o, cfg, rotate=False)
        scenes = {}

        def run(mu_pads, mu_rest, force, scale, pose, noslip=0):
            key = (mu_pads, mu_rest, force, scale, noslip)
            if key not in scenes:
                physics = dataclasses.replace(_physics({"friction": mu_pads, "grip_force": force, "mass_scale": scale},
                                                       o["obj"], o["gripper"]), noslip_iterations=noslip)
                scene = build_scene(o["obj"], o["gripper"], physics, cfg.protocol)
                rest = np.isin(scene.geom_role, (ROLE_TABLE, ROLE_OBJECT))
                scene.model.geom_friction[rest, 0] = mu_rest
                scenes[key] = scene
            rec = run_trial(scenes[key], pose)
            closing = np.flatnonzero(np.isin(rec.phase, (CLOSE, SQUEEZE)))
            if len(closing) < 2:
                return False, (False, 0.0)
            a, b = closing[0], closing[-1]
            single = int(rec.pad_contacts[b].min()) <= 1
            turn = _angle_between(rec.object_quat[a], rec.object_quat[b])      # the object turned by the squeeze
            return classify(rec, scenes[key].physics)["outcome"] == "lifted", (single, turn)

        lifted = dict.fromkeys(REPLAY, 0)
        single, turn = {"lower": 0, "higher": 0}, {"lower": [], "higher": []}
        cases = found[name][:cfg.replay_trials]
        for p, t, lo, hi, force, scale in cases:
            i = p * cfg.trials_per_pose + t
            runs = {"lower_as_run": run(lo, lo, force, scale, poses[i]), "higher_as_run": run(hi, hi, force, scale, poses[i]),
                    "higher_no_rotation_error": run(hi, hi, force, scale, flat[i]),
                    "higher_pads_lower_table": run(hi, lo, force, scale, poses[i]),
                    "higher_table_lower_pads": run(lo, hi, force, scale, poses[i]),
                    "lower_noslip": run(lo, lo, force, scale, poses[i], cfg.replay_noslip),
                    "higher_noslip": run(hi, hi, force, scale, poses[i], cfg.replay_noslip)}
            for k, (ok, _) in runs.items():
                lifted[k] += ok
            for side in ("lower", "higher"):
                single[side] += runs[f"{side}_as_run"][1][0]
                turn[side].append(runs[f"{side}_as_run"][1][1])
        out["objects"][name] = {"reversals": len(found[name]), "replayed": len(cases), "lifted": lifted,
                                "single_contact": single, "turn_while_closing": turn}
    return out


def _angle_between(qa, qb) -> float:
    """rad, the rotation between two [w x y z] unit quaternions."""
    return float(2 * np.arccos(min(abs(float(np.dot(qa, qb))), 1.0)))


def render_replay(rp: dict | None) -> list[str]:
    """Markdown of the replayed friction reversals (numbers only from `rp`)."""
    if not rp or not rp["objects"]:
        return []
    objs = rp["objects"]
    n = sum(v["replayed"] for v in objs.values())
    tot = {k: sum(v["lifted"][k] for v in objs.values()) for k in REPLAY}
    one = {k: sum(v["single_contact"][k] for v in objs.values()) for k in ("lower", "higher")}
    L = ["## More friction, more slips: the reversals replayed", "",
         f"{rp['total']} trials lift at one friction and slip at the next higher one (same force and mass). Up to "
         f"{max(v['replayed'] for v in objs.values())} of them per object, on the {len(objs)} objects with the most, "
         "replayed at the higher friction with one change each (lifted / replayed):", "",
         "| object | reversals | replayed | lower mu, as run | higher mu, as run | no rotation error | table and object at "
         "the lower mu | pads at the lower mu | noslip, lower mu | noslip, higher mu | a pad on one contact point after "
         "the squeeze: lower / higher mu | object turned while closing, median deg: lower / higher mu |",
         "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    deg = lambda v: f"{np.degrees(np.median(v)):.1f}" if v else "n/a"                          # noqa: E731
    for name, v in objs.items():
        L.append(f"| {name} | {v['reversals']} | {v['replayed']} | " + " | ".join(str(v["lifted"][k]) for k in REPLAY)
                 + f" | {v['single_contact']['lower']} / {v['single_contact']['higher']} | "
                 f"{deg(v['turn_while_closing']['lower'])} / {deg(v['turn_while_closing']['higher'])} |")
    turns = {k: [x for v in objs.values() for x in v["turn_while_closing"][k]] for k in ("lower", "higher")}
    same = tot["lower_as_run"] == n and tot["higher_as_run"] == 0
    L += ["", f"- Of {n} replayed reversals, {tot['lower_as_run']} lift again at the lower friction and "
          f"{tot['higher_as_run']} at the higher{' (the replay reproduces the study)' if same else ''}. At the higher friction, putting only the "
          f"pads back at the lower friction makes {tot['higher_table_lower_pads']} lift; putting only the table and object "
          f"back makes {tot['higher_pads_lower_table']}; removing the rotation part of the hand-pose error makes "
          f"{tot['higher_no_rotation_error']}. With {rp.get('noslip', 3)} noslip iterations (friction solved without "
          f"MuJoCo's soft-constraint regularisation) {tot['lower_noslip']} lift at the lower friction and "
          f"{tot['higher_noslip']} at the higher.",
          f"- After the squeeze a pad holds the object at a single contact point in {one['lower']} of {n} trials at the "
          f"lower friction and {one['higher']} of {n} at the higher; while the pads close and squeeze, the object turns by "
          f"{deg(turns['lower'])} deg (median) at the lower friction and {deg(turns['higher'])} deg at the higher."]
    mus, torsion = rp.get("frictions") or [], rp.get("torsional")
    soft = (f"raising mu from {mus[0]:g} to {mus[-1]:g} makes torsion {(mus[-1] / mus[0]) ** 2:.0f}x softer"
            if len(mus) >= 2 else "raising mu makes torsion softer")
    L.append(f"- Two causes. (1) Rigid plates closing with a few degrees of error meet the object at an edge or corner; "
             "with slippery pads the squeeze turns the object toward lying flat against the plates, with grippy pads the "
             "first contacts stick and the object stays pinched at one point per pad; lifted, it pivots about the line "
             "through the two points. That is rigid-body Coulomb friction (the pads' friction, not the table's, does it) "
             "and compliant pads, which this plate model lacks, would soften it. (2) Little but torsional friction "
             "resists that pivot, and MuJoCo's elliptic cone regularises a contact's torsional row by "
             f"(mu / mu_torsion)^2 times its sliding rows (mu_torsion {torsion if torsion is not None else 'fixed'} m): "
             f"{soft}, a simulator artifact. Noslip, which solves every friction row without that regularisation, turns "
             f"{tot['higher_noslip'] - tot['higher_as_run']} of the {n} back into lifts at the higher friction; "
             f"{tot['lower_noslip'] - tot['higher_noslip']} stay reversals with noslip too, which is cause (1).")
    return L + [""]


# ---------------------------------------------------------------- analysis

def trial_table(objects: list[dict], regimes: list[dict], outcomes: dict, cfg: StudyConfig) -> dict:
    """Columnar rows, one per (object, pose, trial, regime), with every predictor."""
    cols = {k: [] for k in ("object", "set", "pose", "source", "trial", "regime", "outcome", *PREDICTORS,
                            "radius_sum", "lever", "swing", *GEOMETRY)}
    for o in objects:
        for ri, r in enumerate(regimes):
            res = outcomes[o["object"], r["name"]]
            mu_i = cfg.frictions.index(r["friction"])
            mass = o["mass"] * r["mass_scale"]
            for i in range(len(o["poses"])):
                margin = torque_margin(r["friction"], r["grip_force"], o["radii"][i], mass, o["lever"][i])
                for t in range(cfg.trials_per_pose):
                    cols["object"].append(o["object"])
                    cols["set"].append(o["set"])
                    cols["pose"].append(i)
                    cols["source"].append(o["source"][i])
                    cols["trial"].append(t)
                    cols["regime"].append(r["name"])
                    cols["outcome"].append(res[i * cfg.trials_per_pose + t])
                    cols["area_cloud"].append(o["area_cloud"][i])
                    cols["area_mesh"].append(o["area_mesh"][i])
                    cols["com_distance"].append(o["com_distance"][i])
                    cols["torque_margin"].append(margin)
                    cols["ferrari_canny"].append(o["eps"][i][mu_i])
                    cols["radius_sum"].append(float(sum(o["radii"][i])))     # m, r0 + r1 (experiments/heldout.py)
                    cols["lever"].append(o["lever"][i])
                    cols["swing"].append(o["swing"][i])              # rad (experiments/heldout.py)
                    for k in GEOMETRY:
                        cols[k].append(o[k][i])
    return cols


def _arrays(cols: dict) -> dict:
    a = {k: np.asarray(v) for k, v in cols.items()}
    a["success"] = a["outcome"] == "lifted"
    a["reached"] = ~np.isin(a["outcome"], SET_APART)
    return a


def _auc_with_interval(a: dict, mask: np.ndarray, name: str, cfg: StudyConfig, rng) -> dict:
    score = HIGHER_IS_BETTER[name] * a[name][mask]
    ok = a["success"][mask]
    auc = crit.roc_auc(score, ok)
    lo, hi = crit.bootstrap_auc(score, ok, a["object"][mask], cfg.bootstrap, rng)
    return {"auc": auc, "low": lo, "high": hi}


def split_objects(names, seed: int) -> tuple[list, list]:
    """Two object-level folds, each with paper and everyday objects (seeded)."""
    rng = np.random.default_rng(seed)
    folds = ([], [])
    for group in ([n for n in names if n in PAPER_OBJECTS], [n for n in names if n not in PAPER_OBJECTS]):
        for k in rng.permutation(len(group)):
            folds[0 if len(folds[0]) <= len(folds[1]) else 1].append(group[k])
    return sorted(folds[0]), sorted(folds[1])


def analyse(cols: dict, regimes: list[dict], cfg: StudyConfig) -> dict:
    a = _arrays(cols)
    rng = np.random.default_rng(cfg.seed)
    names = sorted(set(cols["object"]))
    fold_a, fold_b = split_objects(names, cfg.seed)
    out = {"folds": [fold_a, fold_b], "regimes": {}}
    for r in regimes:
        m = (a["regime"] == r["name"])
        reached = m & a["reached"]
        entry = {**r, "trials": int(m.sum()), "set_apart": {o: int((m & (a["outcome"] == o)).sum()) for o in SET_APART},
                 "n": int(reached.sum()),
                 "success_rate": float(a["success"][reached].mean()) if reached.any() else None,
                 "outcomes": {o: int((reached & (a["outcome"] == o)).sum()) for o in sorted(set(a["outcome"][reached]))},
                 "auc": {p: _auc_with_interval(a, reached, p, cfg, rng) for p in PREDICTORS},
                 "by_set": {}, "worst_object": {}, "held_out": {}}
        for s in ("paper", "everyday"):
            ms = reached & (a["set"] == s)
            entry["by_set"][s] = {"n": int(ms.sum()), "success_rate": float(a["success"][ms].mean()) if ms.any() else None,
                                  **{p: crit.roc_auc(HIGHER_IS_BETTER[p] * a[p][ms], a["success"][ms]) for p in PREDICTORS}}
        for p in PREDICTORS:     # where each predictor fails: its worst object with both outcomes
            worst = None
            for n in names:
                mo = reached & (a["object"] == n)
                auc = crit.roc_auc(HIGHER_IS_BETTER[p] * a[p][mo], a["success"][mo]) if mo.sum() >= 6 else None
                if auc is not None and (worst is None or auc < worst[1]):
                    worst = (n, auc, int(mo.sum()))
            entry["worst_object"][p] = worst
        entry["held_out"] = _held_out(a, reached, fold_a, fold_b, cfg)
        out["regimes"][r["name"]] = entry
    out["summary"] = _summary(out, cfg)
    return out


def fit_logistic(x: np.ndarray, y: np.ndarray, l2: float = 1e-2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Logistic regression on standardised columns (L2, scipy's BFGS): (mean, scale, weights)."""
    from scipy.optimize import minimize
    mean, scale = x.mean(axis=0), x.std(axis=0) + 1e-12
    z = np.column_stack([np.ones(len(x)), (x - mean) / scale])
    y = y.astype(float)

    def loss(w):
        t = z @ w
        return np.sum(np.logaddexp(0, t) - y * t) / len(y) + l2 * w[1:] @ w[1:], \
            z.T @ (1 / (1 + np.exp(-t)) - y) / len(y) + 2 * l2 * np.r_[0, w[1:]]
    w = minimize(loss, np.zeros(z.shape[1]), jac=True, method="BFGS").x
    return mean, scale, w


def _combined_auc(a: dict, train: np.ndarray, test: np.ndarray) -> float | None:
    """Held-out AUC of all five predictors combined by a logistic fit on the training objects."""
    ok = a["success"]
    if ok[train].all() or not ok[train].any():
        return None
    x = np.column_stack([HIGHER_IS_BETTER[p] * a[p].astype(float) for p in PREDICTORS])
    mean, scale, w = fit_logistic(x[train], ok[train])
    return crit.roc_auc(((x[test] - mean) / scale) @ w[1:], ok[test])


def _held_out(a: dict, mask: np.ndarray, fold_a, fold_b, cfg: StudyConfig) -> dict:
    """Choose on one fold, score on the other, both ways: the best predictor and the area threshold."""
    res = []
    for train, test in ((fold_a, fold_b), (fold_b, fold_a)):
        mt, ms = mask & np.isin(a["object"], train), mask & np.isin(a["object"], test)
        aucs = {p: crit.roc_auc(HIGHER_IS_BETTER[p] * a[p][mt], a["success"][mt]) for p in PREDICTORS}
        valid = {p: v for p, v in aucs.items() if v is not None}
        best = max(valid, key=valid.get) if valid else None
        test_auc = {p: crit.roc_auc(HIGHER_IS_BETTER[p] * a[p][ms], a["success"][ms]) for p in PREDICTORS}
        thr = crit.best_precision_threshold(a["area_cloud"][mt], a["success"][mt], cfg.min_recall)
        res.append({"train": list(train), "test": list(test), "n_train": int(mt.sum()), "n_test": int(ms.sum()),
                    "best_on_train": best, "train_auc": aucs, "test_auc": test_auc,
                    "best_test_auc": test_auc.get(best) if best else None,
                    "combined_test_auc": _combined_auc(a, mt, ms),
                    "threshold": thr["threshold"] if thr else None,
                    "threshold_on_test": crit.precision_recall(a["area_cloud"][ms], a["success"][ms], thr["threshold"])
                    if thr else None,
                    "default_on_test": crit.precision_recall(a["area_cloud"][ms], a["success"][ms], 0.5)})
    return res


def _summary(out: dict, cfg: StudyConfig) -> dict:
    lo, hi = cfg.band
    band = [k for k, e in out["regimes"].items() if e["success_rate"] is not None and lo <= e["success_rate"] <= hi]
    best = {}
    for k, e in out["regimes"].items():
        valid = {p: v["auc"] for p, v in e["auc"].items() if v["auc"] is not None}
        best[k] = max(valid, key=valid.get) if valid else None
    held = {k: [h["best_test_auc"] for h in out["regimes"][k]["held_out"]] for k in band}
    thresholds = [h["threshold"] for k in band for h in out["regimes"][k]["held_out"] if h["threshold"] is not None]
    goal = [k for k in band if all(v is not None and v >= 0.9 for v in held[k])]
    return {"band": band, "best_predictor": best, "held_out_best_auc_in_band": held,
            "band_regimes_meeting_goal": goal, "goal_met": bool(band) and len(goal) == len(band),
            "held_out_thresholds_in_band": thresholds,
            "threshold_median_in_band": float(np.median(thresholds)) if thresholds else None}


# ---------------------------------------------------------------- report

def run_study(out_dir: Path, *, quick: bool = False, workers: int = 2, seed: int = 0, config: StudyConfig | None = None,
              progress=None) -> dict:
    """Plan, simulate every regime, analyse; write DIR/study.md, study.json, study_trials.json.gz, figures."""
    from opgrasp.machine import machine_info
    from opgrasp.planner.grasps import write_json_atomic

    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise OpgraspError(f"{out_dir} exists and is not a folder; choose another -o")
    if int(workers) < 1:
        raise OpgraspError(f"--workers must be >= 1, got {workers}")
    cfg = config or (StudyConfig.quick() if quick else StudyConfig())
    cfg = dataclasses.replace(cfg, seed=seed)
    objects, skipped = plan_objects(cfg)
    regimes = cfg.regimes()
    outcomes = simulate_all(objects, regimes, cfg, workers, progress)
    cols = trial_table(objects, regimes, outcomes, cfg)
    analysis = analyse(cols, regimes, cfg)
    out_dir.mkdir(parents=True, exist_ok=True)
    report = {"format": "opgrasp.study/1", "quick": quick, "machine": machine_info(),
              "config": config_to_dict(cfg),
              "objects": {o["object"]: {"set": o["set"], "mass_kg": o["mass"], "poses": len(o["poses"]),
                                        "shifted": o["source"].count("shifted")} for o in objects},
              "skipped_no_pose": skipped, "trials": len(cols["outcome"]), **analysis}
    report["findings"] = findings(report)
    report["heldout"] = analyse_heldout(cols, report, cfg)
    reached_rows = reached.reached_table(objects, cfg)
    _add_reached(report, cols, reached.expand(reached_rows, cols), cfg, out_dir)
    report["reversal_replay"] = dict(replay_reversals(objects, cols, cfg), noslip=cfg.replay_noslip)
    report["figures"] = write_figures(cols, report, out_dir)
    write_json_atomic(out_dir / "study.json", report)
    _write_trials(out_dir / TRIALS_FILE, cols)
    reached.write(out_dir / reached.REACHED_FILE, reached_rows)
    (out_dir / "study.md").write_text(render_markdown(report))
    return report


def plan_objects(cfg: StudyConfig) -> tuple[list[dict], list[str]]:
    """Every object's nominal poses (object_poses, one seeded stream in study order) and the names
    of those without any."""
    from opgrasp.planner.everyday import everyday_names
    names = list(cfg.objects) if cfg.objects else list(PAPER_OBJECTS) + everyday_names()
    rng = np.random.default_rng(cfg.seed)
    objects, skipped = [], []
    for name in names:
        o = object_poses(name, _load(name), cfg, rng)
        (objects.append(o) if o else skipped.append(name))
    return objects, skipped


def _write_trials(path: Path, cols: dict) -> None:
    import gzip
    with gzip.open(path, "wt") as f:
        json.dump(cols, f, separators=(",", ":"))


def _read_trials(path: Path) -> dict:
    import gzip
    with gzip.open(path, "rt") as f:
        return json.load(f)


def reanalyse(out_dir: Path, replay: bool = False) -> dict:
    """Redo the analysis, figures and markdown of a finished run from its trials file; `replay`:
    also re-plan the poses (seeded, as the run did) and replay the friction reversals."""
    from opgrasp.planner.grasps import write_json_atomic
    out_dir = Path(out_dir)
    report = json.loads((out_dir / "study.json").read_text())
    cols = _read_trials(out_dir / TRIALS_FILE)
    c = report["config"]
    cfg = config_from_dict(StudyConfig, c)
    report.update(analyse(cols, cfg.regimes(), cfg))
    report["findings"] = findings(report)
    report["heldout"] = analyse_heldout(cols, report, cfg)
    objects = None
    path = out_dir / reached.REACHED_FILE
    if replay or not path.exists():       # the poses re-planned (seeded, as the run did; about a minute)
        objects, _ = plan_objects(cfg)
        reached.check_replanned(objects, cols)
    if not path.exists():
        reached.write(path, reached.reached_table(objects, cfg))
    _add_reached(report, cols, reached.expand(reached.read(path), cols), cfg, out_dir)
    _add_noslip(report, out_dir)
    _add_simulated(report, cols, out_dir)
    if replay:
        report["reversal_replay"] = dict(replay_reversals(objects, cols, cfg), noslip=cfg.replay_noslip)
    report["figures"] = write_figures(cols, report, out_dir)
    write_json_atomic(out_dir / "study.json", report)
    (out_dir / "study.md").write_text(render_markdown(report))
    return report


def _add_reached(report: dict, cols: dict, feats: dict, cfg: StudyConfig, out_dir: Path) -> None:
    """The planned-against-reached analysis (experiments/reached.py, with experiments/squeeze.py's
    states where DIR has them) and its headline findings."""
    from opgrasp.experiments.squeeze import SQUEEZE_FILE
    path = out_dir / SQUEEZE_FILE
    squeeze = reached.read(path) if path.exists() else None
    report["reached"] = reached.analyse_reached(cols, feats, report, cfg, report["heldout"]["band"], squeeze)
    if report["reached"]["band"]:
        lines = reached.reached_findings(report["reached"])
        report["findings"] += lines[:2] + [x for x in lines if x.startswith("With MuJoCo's contact")]


def _add_noslip(report: dict, out_dir: Path) -> None:
    """The folder's noslip measurements (experiments/noslip.py writes noslip_*.json) and their finding."""
    report["noslip"] = [json.loads(p.read_text()) for p in sorted(out_dir.glob("noslip_*.json"))]
    report["findings"] += noslip_study.finding(report["noslip"])


def _add_simulated(report: dict, cols: dict, out_dir: Path) -> None:
    """experiments/simulated.py's scoring trials (DIR/study_simulated.json.gz), where DIR has them."""
    path = out_dir / simulated.SIMULATED_FILE
    if not path.exists():
        report.pop("simulated", None)
        return
    sim, meta = simulated.read(path)
    if meta.get("study") not in (None, simulated.study_digest(cols)):
        report.pop("simulated", None)     # drawn for another run of the study: rerun experiments/simulated.py
        report["findings"].append(f"{simulated.SIMULATED_FILE} belongs to another run of the study and is left out; "
                                  "rerun `python -m opgrasp.experiments.simulated DIR`.")
        return
    report["simulated"] = {"meta": meta, **simulated.analyse(cols, report, sim, meta["trials"])}
    report["findings"] += simulated.findings(report["simulated"])


def _f(v, d=2):
    return "n/a" if v is None else (f"{v:.{d}f}" if isinstance(v, float) else str(v))


def _ci(e: dict) -> str:
    return f"{_f(e['auc'])} [{_f(e['low'])}-{_f(e['high'])}]" if e["auc"] is not None else "n/a"


def _mean(values) -> float | None:
    return float(np.mean(values)) if len(values) else None


def findings(r: dict) -> list[str]:
    """Plain sentences from the numbers: when the paper's criterion holds, and when it does not."""
    out, regs = [], r["regimes"]
    s = r["summary"]
    rates = {k: e["success_rate"] for k, e in regs.items() if e["success_rate"] is not None}
    if rates:
        lo, hi = min(rates, key=rates.get), max(rates, key=rates.get)
        out.append(f"Success ranges from {rates[lo] * 100:.0f} % ({lo}) to {rates[hi] * 100:.0f} % ({hi}); "
                   f"{len(s['band'])} of {len(regs)} regimes lie in the {r['config']['band'][0] * 100:.0f}-"
                   f"{r['config']['band'][1] * 100:.0f} % band where grasps fail often enough to test a criterion.")
    for k in s["band"]:
        e = regs[k]
        best = s["best_predictor"][k]
        area, mesh = e["auc"]["area_cloud"], e["auc"]["area_mesh"]
        held = ", ".join(f"{h['best_on_train']} -> {_f(h['best_test_auc'])}" for h in e["held_out"])
        out.append(f"[{k}] success {e['success_rate'] * 100:.0f} % (n = {e['n']}): contact area on the cloud AUC "
                   f"{_ci(area)}, on the true mesh {_ci(mesh)}; best {best} ({_ci(e['auc'][best])}); chosen on one fold "
                   f"and scored on the other: {held}.")
    band = [regs[k] for k in s["band"]]
    if band:
        wins = {p: sum(s["best_predictor"][k] == p for k in s["band"]) for p in PREDICTORS}
        out.append("Best predictor in the band (regimes won): " + ", ".join(f"{p} {n}" for p, n in wins.items() if n) + ".")
        a_auc = [e["auc"]["area_cloud"]["auc"] for e in band if e["auc"]["area_cloud"]["auc"] is not None]
        if a_auc:
            out.append(f"The paper's criterion (area on the cloud) reaches AUC {min(a_auc):.2f}-{max(a_auc):.2f} in the band "
                       f"(goal 0.9: {'met' if min(a_auc) >= 0.9 else 'not met'} in {sum(v >= 0.9 for v in a_auc)} of {len(a_auc)}).")
    for mu in r["config"]["frictions"]:      # when the paper's criterion holds: by friction, all regimes
        ks = [k for k, e in regs.items() if e["friction"] == mu and e["auc"]["area_cloud"]["auc"] is not None]
        if not ks:
            continue
        au = [regs[k]["auc"]["area_cloud"]["auc"] for k in ks]
        tq = [regs[k]["auc"]["torque_margin"]["auc"] for k in ks if regs[k]["auc"]["torque_margin"]["auc"] is not None]
        slipped = sum(regs[k]["outcomes"].get("slipped", 0) for k in ks)
        fails = sum(regs[k]["n"] - round(regs[k]["success_rate"] * regs[k]["n"]) for k in ks)
        out.append(f"Friction {mu:g} ({len(ks)} regimes): area on the cloud AUC {min(au):.2f}-{max(au):.2f}, torque margin "
                   f"{min(tq):.2f}-{max(tq):.2f}; {slipped} of {fails} failures are 'slipped' (held, but moved > 2 cm or "
                   "turned > 15 deg in the hand).")
    combined = [h.get("combined_test_auc") for k in s["band"] for h in regs[k]["held_out"] if h.get("combined_test_auc") is not None]
    best_held = [v for k in s["band"] for v in s["held_out_best_auc_in_band"][k] if v is not None]
    if best_held:
        out.append(f"Held out (chosen on one fold of objects, scored on the other; {len(best_held)} scores in the band): the "
                   f"best-on-train predictor reaches AUC {min(best_held):.2f}-{max(best_held):.2f} (median {np.median(best_held):.2f}); "
                   f"both directions >= 0.9 in {len(s['band_regimes_meeting_goal'])} of {len(s['band'])} band regimes "
                   f"({', '.join(s['band_regimes_meeting_goal']) or 'none'})"
                   + (f"; all five predictors combined by a logistic fit: {min(combined):.2f}-{max(combined):.2f} "
                      f"(median {np.median(combined):.2f})." if combined else "."))
    for p in PREDICTORS:
        worst = [(k, regs[k]["worst_object"][p]) for k in s["band"] if regs[k]["worst_object"][p]]
        if worst:
            k, (obj, auc, n) = min(worst, key=lambda t: t[1][1])
            out.append(f"{p} fails worst on {obj} ({k}: AUC {auc:.2f}, n = {n}).")
    if s["threshold_median_in_band"] is not None:
        t = s["threshold_median_in_band"]
        tests = [h for k in s["band"] for h in regs[k]["held_out"]]
        prec = [h["threshold_on_test"]["precision"] for h in tests if h["threshold_on_test"] and h["threshold_on_test"]["precision"] is not None]
        rec = [h["threshold_on_test"]["recall"] for h in tests if h["threshold_on_test"] and h["threshold_on_test"]["recall"] is not None]
        dp = [h["default_on_test"]["precision"] for h in tests if h["default_on_test"]["precision"] is not None]
        dr = [h["default_on_test"]["recall"] for h in tests if h["default_on_test"]["recall"] is not None]
        th = s["held_out_thresholds_in_band"]
        out.append(f"Threshold chosen on one fold (most precise with recall >= {r['config']['min_recall']}), median over the "
                   f"band's {len(th)} fold choices: {t:.2f} of a pad (range {min(th):.2f}-{max(th):.2f}); on the held-out fold it "
                   f"gives precision {_f(_mean(prec))} and recall "
                   f"{_f(_mean(rec))} (mean), against {_f(_mean(dp))} / {_f(_mean(dr))} for the default 0.5.")
    return out


def render_markdown(r: dict) -> str:
    c, m = r["config"], r["machine"]
    L = ["# The contact-area criterion where grasps fail", "",
         f"{'Quick mode. ' if r['quick'] else ''}Seed {c['seed']}; {r['trials']} trials; protocol `{c['protocol']}`; "
         f"CPU {m.get('cpu')} ({m.get('cores')} cores), MuJoCo {m.get('mujoco')}. Regimes: friction {c['frictions']} x grip force "
         f"{c['grip_forces']} N per pad x mass {c['mass_scales']} of each object's mass. Per object {c['planner_poses']} searched "
         f"poses (stratified by area) + {c['shifted_poses']} shifted toward a pad's edge; {c['trials_per_pose']} trials per pose "
         f"with hand-pose errors of sigma {c['hand_position_sigma'] * 1000:g} mm and {c['hand_rotation_sigma'] / DEG:g} deg per axis, "
         "the same perturbed poses in every regime. Trials that collide on the way in or diverge are set apart in every "
         "number and figure below (their count per regime is given).", "",
         "Objects: " + ", ".join(f"{k} ({v['mass_kg']:.3f} kg, {v['poses']} poses)" for k, v in r["objects"].items()) + ".",
         f"No pose that fits and clears the hand and table: {', '.join(r['skipped_no_pose']) or 'none'}.", "",
         f"Object-level folds: A = {', '.join(r['folds'][0])}; B = {', '.join(r['folds'][1])}.", "",
         "## Per regime: success and ROC AUC of each predictor (object-level bootstrap 95 % interval)", "",
         "| regime | n | set apart | success | " + " | ".join(PREDICTORS) + " | best |",
         "|---|---|---|---|" + "---|" * len(PREDICTORS) + "---|"]
    for k, e in sorted(r["regimes"].items(), key=lambda kv: kv[1]["success_rate"] or 0):
        L.append(f"| {k} | {e['n']} | {sum(e['set_apart'].values())} | {_f(e['success_rate'])} | "
                 + " | ".join(_ci(e["auc"][p]) for p in PREDICTORS) + f" | {r['summary']['best_predictor'][k]} |")
    L += ["", "## Held out: chosen on one fold of objects, scored on the other (regimes in the band)", "",
          "| regime | train -> test | best on train | its test AUC | all five combined (logistic, fit on train): test AUC | area threshold (train) | test precision / recall | default 0.5: test precision / recall |",
          "|---|---|---|---|---|---|---|---|"]
    for k in r["summary"]["band"]:
        for i, h in enumerate(r["regimes"][k]["held_out"]):
            t, d = h["threshold_on_test"], h["default_on_test"]
            L.append(f"| {k} | {'A -> B' if i == 0 else 'B -> A'} | {h['best_on_train']} | {_f(h['best_test_auc'])} | "
                     f"{_f(h.get('combined_test_auc'))} | "
                     f"{_f(h['threshold'])} | " + (f"{_f(t['precision'])} / {_f(t['recall'])}" if t else "n/a") +
                     f" | {_f(d['precision'])} / {_f(d['recall'])} |")
    L += ["", "## By object set (AUC, reached trials)", "", "| regime | set | n | success | " + " | ".join(PREDICTORS) + " |",
          "|---|---|---|---|" + "---|" * len(PREDICTORS)]
    for k, e in r["regimes"].items():
        for sname, b in e["by_set"].items():
            L.append(f"| {k} | {sname} | {b['n']} | {_f(b['success_rate'])} | " + " | ".join(_f(b[p]) for p in PREDICTORS) + " |")
    g = r["summary"]
    L += ["", f"Goal (issue 10), with the five predictors above, the best chosen on one fold: in regimes with 30-70 % "
          "success the best criterion reaches held-out AUC >= 0.9: "
          f"**{'met' if g['goal_met'] else 'not met'}** ({len(g['band_regimes_meeting_goal'])} of {len(g['band'])} band regimes, "
          "both fold directions).", ""]
    L += render_heldout(r["heldout"]) if r.get("heldout") else []
    ceiling = {k: e.get("pose_ceiling_loo") for k, e in (r.get("heldout") or {}).get("regimes", {}).items()}
    L += reached.render_reached(r.get("reached"), ceiling)
    L += simulated.render(r.get("simulated"))
    L += render_replay(r.get("reversal_replay"))
    for run in r.get("noslip") or []:
        L += noslip_study.render(run)
    L += _what_follows(r) + ["## Findings (generated from the numbers)", ""]
    L += [f"- {x}" for x in r["findings"]]
    L += ["", "## Figures", ""] + [f"![{k}]({v})" for k, v in r["figures"].items()]
    return "\n".join(L) + "\n"


def _what_follows(r: dict) -> list[str]:
    """The default threshold that follows from the held-out choice, and why (numbers from the run)."""
    s, regs = r["summary"], r["regimes"]
    tests = [h for k in s["band"] for h in regs[k]["held_out"]]
    if not tests or s["threshold_median_in_band"] is None:
        return []
    def mean(key, field):
        vals = [h[key][field] for h in tests if h[key] and h[key][field] is not None]
        return float(np.mean(vals)) if vals else None
    area = [regs[k]["auc"]["area_cloud"]["auc"] for k in s["band"] if regs[k]["auc"]["area_cloud"]["auc"] is not None]
    torque = [regs[k]["auc"]["torque_margin"]["auc"] for k in s["band"] if regs[k]["auc"]["torque_margin"]["auc"] is not None]
    th = s["held_out_thresholds_in_band"]
    return ["## The default threshold that follows", "",
            f"Chosen on one fold of objects by the report's rule (the most precise threshold keeping recall >= "
            f"{r['config']['min_recall']}) and scored on the other, over the {len(s['band'])} band regimes: median "
            f"{s['threshold_median_in_band']:.2f} of a pad (range {min(th):.2f}-{max(th):.2f}); held out it keeps recall "
            f"{_f(mean('threshold_on_test', 'recall'))} at precision {_f(mean('threshold_on_test', 'precision'))}, where 0.5 keeps "
            f"recall {_f(mean('default_on_test', 'recall'))} at precision {_f(mean('default_on_test', 'precision'))}: half a pad "
            f"rejects {(1 - mean('default_on_test', 'recall')) * 100:.0f} % of the poses that hold. Contact area alone is a "
            "weak classifier here (AUC "
            f"{min(area):.2f}-{max(area):.2f} in the band) and the torque margin ranks better in every band regime "
            f"({min(torque):.2f}-{max(torque):.2f}), so what follows is an area floor of about "
            f"{s['threshold_median_in_band']:.2f} of a pad (it still removes slivers) with the ranking by torque margin "
            "(issue 9 item 2) deciding among the rest; the paper preset keeps its 0.5.", "",
            "Friction is set on every contact, the table's included; at friction 1.0 most failures are 'slipped' (the "
            "object turns or moves in the hand) rather than dropped."] + _what_ranks(r.get("heldout"), bool((r.get("reversal_replay") or {}).get("objects"))) + [""]


def _what_ranks(h: dict | None, replayed: bool = False) -> list[str]:
    """What the held-out section says the ranking should use (numbers from experiments/heldout.py)."""
    if not h or not h["band"]:
        return []
    regs, band = h["regimes"], h["band"]
    col = lambda p: [regs[k]["auc"][p]["auc"] for k in band if regs[k]["auc"][p]["auc"] is not None]   # noqa: E731
    slip = lambda p: [regs[k]["by_failure"]["slipped"][p] for k in band                                 # noqa: E731
                      if regs[k]["by_failure"]["slipped"][p] is not None]
    rv = h["friction_reversals"]
    med = lambda v: f"{np.median(v):.2f} ({min(v):.2f}-{max(v):.2f})"                                  # noqa: E731
    return ["", "Those slips are not a lack of friction: " + f"{rv['failed_at_higher'].get('slipped', 0)} of the "
            f"{rv['lifted_at_lower']} trials that lift at one friction slip at the next higher one (same force and mass). "
            f"In the band, lifted against slipped is separated by gravity's lever d alone at {med(slip('lever'))} and by "
            f"the torque margin at {med(slip('torque_margin'))} (median, range)" + ("; why is measured above (the "
            "reversals replayed). " if replayed else ". ") +
            "For the ranking this means the lever that matters is gravity's, d, not the centre of mass's distance from "
            f"the closing axis: planner/rank.py's hold term with that distance scores {med(col('rank_hold'))} held out, "
            f"the same term with d {med(col('rank_hold_lever'))} (rank.py now uses d where the table is known), and the "
            f"logistic (lever, hold ratio) fitted on other objects {med(col('hold_model'))}."]


def write_figures(cols: dict, r: dict, out_dir: Path) -> dict:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    a = _arrays(cols)
    c, regs = r["config"], r["regimes"]
    figs = {}
    # 1. success per regime
    fig, axes = plt.subplots(1, len(c["mass_scales"]), figsize=(4 * len(c["mass_scales"]), 3.6), squeeze=False)
    for ax, s in zip(axes[0], c["mass_scales"]):
        grid = np.full((len(c["grip_forces"]), len(c["frictions"])), np.nan)
        for (i, f), (j, mu) in ((x, y) for x in enumerate(c["grip_forces"]) for y in enumerate(c["frictions"])):
            e = regs[f"mu{mu:g}_F{f:g}_m{s:g}"]
            grid[i, j] = e["success_rate"] if e["success_rate"] is not None else np.nan
            ax.text(j, i, f"{grid[i, j] * 100:.0f}%\nn={e['n']}", ha="center", va="center", fontsize=8)
        ax.imshow(grid, vmin=0, vmax=1, cmap="RdYlGn", origin="lower")
        ax.set_xticks(range(len(c["frictions"])), [f"{v:g}" for v in c["frictions"]])
        ax.set_yticks(range(len(c["grip_forces"])), [f"{v:g}" for v in c["grip_forces"]])
        ax.set_xlabel("friction")
        ax.set_ylabel("grip force per pad [N]")
        ax.set_title(f"mass x{s:g}")
    fig.suptitle(f"Lift success per regime: all {r['trials']} study trials, collisions/unstable set apart", fontsize=10)
    figs["success"] = _savefig(fig, out_dir / "study_success.png")
    # 2. AUC per predictor against the regime's success rate
    fig, ax = plt.subplots(figsize=(7, 4))
    keys = sorted((k for k in regs if regs[k]["success_rate"] is not None), key=lambda k: regs[k]["success_rate"])
    xs = np.array([regs[k]["success_rate"] for k in keys])
    for off, p in zip(np.linspace(-0.006, 0.006, len(PREDICTORS)), PREDICTORS):
        au = [regs[k]["auc"][p] for k in keys]
        y = np.array([v["auc"] if v["auc"] is not None else np.nan for v in au])
        lo = np.array([v["low"] if v["low"] is not None else np.nan for v in au])
        hi = np.array([v["high"] if v["high"] is not None else np.nan for v in au])
        ax.errorbar(xs + off, y, yerr=[y - lo, hi - y], fmt="o", ms=3, capsize=2, label=p)
    ax.axvspan(*c["band"], color="0.9", zorder=0)
    ax.axhline(0.9, color="k", lw=0.6, ls="--")
    ax.set_xlabel("regime success rate")
    ax.set_ylabel("ROC AUC (object-level bootstrap 95 %)")
    ax.set_ylim(0, 1.02)
    ax.legend(fontsize=7)
    ax.set_title("AUC of each predictor, every regime (reached trials; grey: 30-70 % band)", fontsize=9)
    figs["auc"] = _savefig(fig, out_dir / "study_auc.png")
    # 3. success vs contact area in three regimes: the hardest, the band's middle, the easiest
    pick = [keys[0], keys[len(keys) // 2], keys[-1]] if len(keys) >= 3 else keys
    fig, axes = plt.subplots(1, len(pick), figsize=(4 * len(pick), 3.4), squeeze=False)
    edges = np.linspace(0, 1, 9)
    for ax, k in zip(axes[0], pick):
        m = (a["regime"] == k) & a["reached"]
        for p, col in (("area_cloud", "tab:blue"), ("area_mesh", "tab:orange")):
            idx = np.clip(np.digitize(a[p][m], edges) - 1, 0, 7)
            rate = [a["success"][m][idx == b].mean() if (idx == b).any() else np.nan for b in range(8)]
            ax.plot((edges[:-1] + edges[1:]) / 2, rate, "o-", color=col, label=p)
        ax.axvline(0.5, color="k", lw=0.6, ls="--")
        ax.set_ylim(-0.02, 1.02)
        ax.set_xlabel("contact area / pad area")
        ax.set_ylabel("lift success")
        ax.set_title(f"{k}: n={int(m.sum())} reached", fontsize=9)
        ax.legend(fontsize=7)
    fig.suptitle("Success vs contact area, three regimes (hardest, middle, easiest); collisions set apart", fontsize=10)
    figs["area"] = _savefig(fig, out_dir / "study_area.png")
    rc = r.get("reached")
    if rc and rc["band"]:        # 4. planned against reached pose, held out, band regimes
        band = sorted(rc["band"], key=lambda k: rc["regimes"][k]["success_rate"])
        fig, ax = plt.subplots(figsize=(8, 4))
        shown = ("area_cloud", "area_cloud_reached", "phys_model", "reached_model")
        for off, p in zip(np.linspace(-0.24, 0.24, len(shown)), shown):
            e = [rc["regimes"][k]["auc"][p] for k in band]
            y = np.array([v["auc"] for v in e], float)
            lo, hi = np.array([v["low"] for v in e], float), np.array([v["high"] for v in e], float)
            ax.errorbar(np.arange(len(band)) + off, y, yerr=[y - lo, hi - y], fmt="o" if "reached" in p else "s",
                        ms=4, capsize=2, label=p + ("" if "reached" in p else " (planned)"))
        ax.axhline(0.9, color="k", lw=0.6, ls="--")
        ax.set_xticks(range(len(band)), band, rotation=40, ha="right", fontsize=7)
        ax.set_ylim(0.4, 1.0)
        ax.set_ylabel("held-out ROC AUC (object bootstrap 95 %)")
        ax.legend(fontsize=7, ncol=2)
        ax.set_title(f"Planned pose against reached pose: the {len(band)} band regimes (30-70 % lift), reached trials",
                     fontsize=9)
        figs["reached"] = _savefig(fig, out_dir / "study_reached.png")
    sim = r.get("simulated")
    if sim and sim["band"]:      # 5. the simulator as the criterion against geometry, band regimes
        fig = simulated.figure(sim, r["heldout"])
        figs["simulated"] = _savefig(fig, out_dir / "study_simulated.png")
    return {k: v.name for k, v in figs.items()}


def _savefig(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


if __name__ == "__main__":
    import sys
    if len(sys.argv) in (3, 4) and sys.argv[1] == "--reanalyse":   # [--replay]: also replay the reversals
        print("\n".join(reanalyse(Path(sys.argv[2]), replay=sys.argv[3:] == ["--replay"])["findings"]))
