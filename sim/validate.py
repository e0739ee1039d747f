"""Simulation-validated output: execute the K best candidates under N seeded perturbations each
and order the candidates by robust success (the fraction of a grasp's trials that lifted), then
by score.

Perturbations (one set of N, shared by every grasp, so grasps are compared on the same draws):
- hand pose error in the gripper frame: translation N(0, 2.5 mm) per axis and a rotation vector
  N(0, 5 deg) per axis; the paper's point noise "up to 5 mm / 10 deg" read as 2 sigma, as
  `planner.config.SamplingConfig` reads it (the paper gives no hand error of its own);
- sliding friction of the pads and the object, uniform in [0.5, 1.0] (the default is 1.0,
  ACRONYM's; 0.5 is a dry plastic/rubber low end);
- object mass (and inertia) x a factor log-uniform in [0.5, 2] (x0.5 and x2 equally likely).

Trials run as `mujoco.rollout` batches (sim/rollout.py, one compiled scene per object), with
`engine="step"` through the per-step reference `trial.run_trial` (both give the same outcomes),
or with `engine="warp"` as one MuJoCo Warp batch (sim/warp_batch.py, the optional [gpu] extra).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from opgrasp.errors import OpgraspError
from opgrasp.planner.config import config_to_dict

from .config import PROTOCOLS, PhysicsConfig, physics_dict, resolve
from .outcome import OUTCOMES

DEG = math.pi / 180.0
ENGINES = ("rollout", "step", "warp")
NOMINALS = ("gate", "count", "off")
LIFTED = OUTCOMES.index("lifted")


@dataclass(frozen=True)
class ValidationConfig:
    """How many candidates, how many perturbed trials each, the perturbation ranges (SI), and the
    adaptive rule: validate chunks of `top` candidates, best first, until `target` of them reach
    `success_bar` (and lift unperturbed, under the gate) or `max_candidates` have been validated."""

    top: int = 20                        # K: the best K candidates are validated first (issue 9: 20), and
    #                                      each further chunk is K more
    trials: int = 8                      # N: trials per candidate, the first unperturbed unless nominal is off
    #                                      (issue 9: 8; 16 measured no better, experiments/results/validate_study)
    target: int = 10                     # stop once this many validated grasps pass (the top-10 the batch runs)
    success_bar: float = 0.75            # robust success (6 of 8) a grasp needs to pass; 0.875 measured the same
    #                                      top-10 at +8 % trials (everyday study)
    max_candidates: int = 60             # cap on validated candidates (= top: no further chunks); 40 measured
    #                                      the same at -13 % trials on the study's objects; 60 leaves room
    nominal: str = "gate"                # trial 0 of every candidate is the unperturbed one (no pose error, the
    #                                      physics' friction, x1 mass): gate = a grasp whose unperturbed trial
    #                                      fails ranks after every one whose trial lifted (the planned pose is
    #                                      the centre of the error distribution; measured: nominal slips of
    #                                      grasps with 14/16 perturbed lifts); count = one of the N like the
    #                                      others; off = all N perturbed
    position_sigma: float = 0.0025       # m per axis, hand position error (paper's 5 mm as 2 sigma)
    rotation_sigma: float = 5.0 * DEG    # rad per axis, hand orientation error (paper's 10 deg as 2 sigma)
    friction_range: tuple = (0.5, 1.0)   # sliding friction, uniform (issue 9)
    mass_scale_range: tuple = (0.5, 2.0)  # x object mass, log-uniform (issue 9)
    seed: int = 0
    engine: str = "rollout"              # rollout (threaded C++), step (the per-step reference) or
    #                                      warp (one MuJoCo Warp batch, the [gpu] extra; docs/gpu.md)
    threads: int = 1                     # rollout threads (outcomes do not depend on it)
    # A validated grasp whose perturbed trials (all but the unperturbed trial 0, which this rule never
    # reads) lift less than this share is dropped from the output, as the planner drops a rejected
    # candidate; an object never loses its last grasp (the highest perturbed success stays). None: keep all.
    # 0.57 (4 of 7 perturbed trials at N = 8), chosen on random_urdfs (60 objects, seed 1, at 600 and
    # 2,400 kg/m^3; 2,430 validated grasps at the pads' torsional coefficient 0.002 m,
    # experiments/reject_study.py): grasps with 3 of 7 lift unperturbed 56 %, with 4 of 7 77 %, 5 of 7
    # 88 %: the bar from which every level lifts at the success bar (0.75), as the hold test's
    # threshold was chosen (at 0.001 m it was 5 of 7: 4 of 7 lifted 66 %).
    reject_below: float | None = 0.57

    def __post_init__(self):
        if int(self.top) < 1 or int(self.trials) < 1:
            raise OpgraspError(f"validation needs K >= 1 candidates and N >= 1 trials, got K={self.top}, "
                               f"N={self.trials}; pass --validate K --validate-trials N")
        if int(self.target) < 1 or int(self.max_candidates) < 1:
            raise OpgraspError(f"validation target and max_candidates must be >= 1, got {self.target}, "
                               f"{self.max_candidates}; pass --validate-max M with an integer M >= 1")
        if not 0 <= self.success_bar <= 1:
            raise OpgraspError(f"validation success bar must be in [0, 1], got {self.success_bar}")
        if self.nominal not in NOMINALS:
            raise OpgraspError(f"validation nominal '{self.nominal}' unknown; use one of {NOMINALS}")
        if not (self.position_sigma >= 0 and self.rotation_sigma >= 0):
            raise OpgraspError("validation pose noise must be >= 0")
        lo, hi = self.friction_range
        if not 0 < lo <= hi:
            raise OpgraspError(f"validation friction range must be 0 < low <= high, got {self.friction_range}")
        lo, hi = self.mass_scale_range
        if not 0 < lo <= hi:
            raise OpgraspError(f"validation mass scale range must be 0 < low <= high, got {self.mass_scale_range}")
        if self.engine not in ENGINES:
            raise OpgraspError(f"validation engine '{self.engine}' unknown; use one of {ENGINES}")
        if int(self.threads) < 1:
            raise OpgraspError(f"validation threads must be >= 1, got {self.threads}")
        if int(self.seed) < 0:
            raise OpgraspError(f"validation seed must be >= 0, got {self.seed}")
        if self.reject_below is not None and not 0 <= self.reject_below <= 1:
            raise OpgraspError(f"validation reject_below must be in [0, 1] (or None), got {self.reject_below}")


def friction_range_for(sliding: float) -> tuple:
    """The validation's perturbed-friction range for pads of sliding friction `sliding`: the
    default range (for the default 1.0) scaled by sliding / 1.0, i.e. [MU/2, MU]."""
    lo, hi = ValidationConfig().friction_range
    ratio = float(sliding) / PhysicsConfig().friction[0]
    return (lo * ratio, hi * ratio)


@dataclass(frozen=True)
class Perturbations:
    """N perturbations: position (N, 3) m and rotation vector (N, 3) rad in the gripper frame,
    sliding friction (N,), object mass factor (N,)."""

    position: np.ndarray
    rotation: np.ndarray
    friction: np.ndarray
    mass_scale: np.ndarray

    def to_dict(self) -> dict:
        return {"position_m": np.round(self.position, 9).tolist(),
                "rotation_rad": np.round(self.rotation, 9).tolist(),
                "friction": np.round(self.friction, 9).tolist(),
                "mass_scale": np.round(self.mass_scale, 9).tolist()}


def draw_perturbations(config: ValidationConfig, nominal_friction: float = 1.0) -> Perturbations:
    """The N perturbations of `config.seed` (same seed, same draws); unless `config.nominal` is
    off, the first is replaced by the unperturbed trial (zero pose error, `nominal_friction`, x1
    mass) and the other N - 1 stay as drawn."""
    rng = np.random.default_rng(config.seed)
    n = int(config.trials)
    position = rng.normal(0.0, config.position_sigma, (n, 3))
    rotation = rng.normal(0.0, config.rotation_sigma, (n, 3))
    friction = rng.uniform(*config.friction_range, n)
    lo, hi = np.log(config.mass_scale_range)
    mass_scale = np.exp(rng.uniform(lo, hi, n))
    if config.nominal != "off":
        position[0], rotation[0], friction[0], mass_scale[0] = 0.0, 0.0, nominal_friction, 1.0
    return Perturbations(position, rotation, friction, mass_scale)


def _rotvec_to_mat(v: np.ndarray) -> np.ndarray:
    """(n, 3) rotation vectors -> (n, 3, 3) matrices (Rodrigues)."""
    angle = np.linalg.norm(v, axis=1)
    axis = v / np.where(angle > 0, angle, 1.0)[:, None]
    x, y, z = axis.T
    k = np.zeros((len(v), 3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 0], k[:, 1, 2], k[:, 2, 0], k[:, 2, 1] = -z, y, z, -x, -y, x
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3) + s * k + (1 - c) * (k @ k)


def perturbed_poses(poses: np.ndarray, pert: Perturbations) -> np.ndarray:
    """(K, N, 4, 4): every pose with every pose error applied in its own gripper frame."""
    err = np.repeat(np.eye(4)[None], len(pert.position), axis=0)
    err[:, :3, :3] = _rotvec_to_mat(pert.rotation)
    err[:, :3, 3] = pert.position
    return np.einsum("kij,njl->knil", poses, err)


@dataclass(frozen=True)
class Validation:
    """Validation of the first K grasps of a GraspSet.

    robust_success : (K,) fraction of each grasp's trials that lifted
    trials : (K,) int, trials run per grasp (N)
    outcomes : (K, len(OUTCOMES)) int, outcome counts per grasp (OUTCOMES order)
    order : (len(grasps),) int, the new order: validated grasps by robust success then score,
        then the unvalidated rest in their old order
    unperturbed : (K,) outcome names of the unperturbed trial (trial 0), or None where
        `config.nominal` is off
    rejected : (K,) bool, validated grasps dropped from the output (`config.reject_below`), or None
    """

    robust_success: np.ndarray
    trials: np.ndarray
    outcomes: np.ndarray
    order: np.ndarray
    perturbations: Perturbations
    config: ValidationConfig
    protocol: str
    physics: PhysicsConfig
    unperturbed: tuple | None = None
    rejected: np.ndarray | None = None

    def kept_order(self) -> np.ndarray:
        """`order` without the rejected grasps: the output's order."""
        if self.rejected is None or not self.rejected.any():
            return self.order
        drop = np.flatnonzero(self.rejected)
        return self.order[~np.isin(self.order, drop)]

    def outcome_counts(self, k: int) -> dict:
        return {name: int(c) for name, c in zip(OUTCOMES, self.outcomes[k]) if c}

    def to_dict(self) -> dict:
        """What the grasp file records about the validation (every number used)."""
        cfg = config_to_dict(self.config)
        return {"config": cfg, "protocol": self.protocol, "physics": physics_dict(self.physics),
                "perturbations": self.perturbations.to_dict(),
                "pose_error_frame": "gripper", "mass_scale_distribution": "log-uniform",
                "friction_distribution": "uniform", "candidates_validated": int(len(self.trials)),
                "trials_total": int(self.trials.sum()),
                "candidates_rejected": 0 if self.rejected is None else int(self.rejected.sum())}


def _runner(obj, gripper, physics, protocol, config, progress):
    """A function (poses, friction, mass_scale, openings) -> outcome names, on one scene built here
    (openings: each trial's pre-grasp opening, m, or None: fully open)."""
    if config.engine in ("rollout", "warp"):
        from .rollout import build_rollout_scene, run_trials
        # the rollout engine reads the poses from its recorded states; Warp reads frame sensors
        scene = build_rollout_scene(obj, gripper, physics, protocol, frame_sensors=config.engine == "warp",
                                    sample_sensors=config.engine == "rollout")
        if config.engine == "warp":
            from .warp_batch import run_trials_warp

            def run(poses, friction, mass_scale, openings):
                res = run_trials_warp(scene, poses, friction=friction, mass_scale=mass_scale, openings=openings,
                                      progress=progress)
                return [r["outcome"] for r in res]
            return run

        def run(poses, friction, mass_scale, openings):
            # only the outcome is kept: trials already failed after the squeeze stop there (exact)
            res = run_trials(scene, poses, friction=friction, mass_scale=mass_scale, openings=openings,
                             threads=config.threads, progress=progress, early_stop=True)
            return [r["outcome"] for r in res]
        return run
    from .batch import trial_result
    from .scene import build_scene
    from .trial import perturbed, settle
    scene = build_scene(obj, gripper, physics, protocol)
    if protocol == "table":
        settle(scene)          # at the nominal mass, as the rollout engine does

    def run(poses, friction, mass_scale, openings):
        if openings is None:
            openings = np.full(len(poses), np.inf)
        out = []
        for pose, mu, s, opening in zip(poses, friction, mass_scale, openings):
            with perturbed(scene, float(mu), float(s)):
                out.append(trial_result(scene, pose, float(opening))["outcome"])
            if progress:
                progress(1)
        return out
    return run


def validated_order(lifted: np.ndarray, scores: np.ndarray, total: int, config: ValidationConfig,
                    nominal_lifted: np.ndarray | None = None) -> np.ndarray:
    """The new order of `total` grasps of which the first len(lifted) were validated (all with the
    same N trials): those by robust success, then score, then old rank, after every grasp whose
    unperturbed trial lifted where `config.nominal` is gate; the rest after, in their old order."""
    k = len(lifted)
    gate = (np.zeros(k) if config.nominal != "gate" or nominal_lifted is None
            else 1.0 - np.asarray(nominal_lifted, float))
    head = np.lexsort((np.arange(k), -np.asarray(scores[:k], float), -np.asarray(lifted, float), gate))
    return np.concatenate([head, np.arange(k, total)]).astype(int)


def passing(codes: np.ndarray, config: ValidationConfig) -> np.ndarray:
    """(K,) bool: grasps that count towards `config.target` (robust success at the bar, and, under
    the gate, an unperturbed trial that lifted)."""
    ok = (codes == LIFTED).mean(axis=1) >= config.success_bar - 1e-12
    return ok & (codes[:, 0] == LIFTED) if config.nominal == "gate" else ok


def perturbed_success(codes: np.ndarray, config: ValidationConfig) -> np.ndarray:
    """(K,) share of each grasp's perturbed trials that lifted: trial 0 is left out unless
    `config.nominal` is off (it is the unperturbed trial); NaN where no trial is perturbed."""
    pert = codes if config.nominal == "off" else codes[:, 1:]
    if pert.shape[1] == 0:
        return np.full(len(codes), np.nan)
    return (pert == LIFTED).mean(axis=1)


def rejected_mask(codes: np.ndarray, total: int, config: ValidationConfig) -> np.ndarray | None:
    """(K,) bool: validated grasps whose perturbed success is below `config.reject_below` (None when
    the rule is off). Where they are all of the object's `total` grasps, the one with the highest
    perturbed success stays (the planner's best of those tied), so that an object the planner covers
    keeps a grasp; trial 0 decides nothing here either."""
    if config.reject_below is None:
        return None
    share = np.nan_to_num(perturbed_success(codes, config), nan=1.0)
    out = share < config.reject_below - 1e-12
    if len(out) and out.all() and total == len(out):
        out[int(np.argmax(share))] = False       # argmax: the first (best planned) of the tied
    return out


def chunk_ends(total: int, config: ValidationConfig) -> list:
    """Validated-candidate counts after each chunk: K, 2K, ... up to max_candidates (at least K)."""
    cap = min(total, max(int(config.top), int(config.max_candidates)))
    return list(range(int(config.top), cap, int(config.top))) + [cap] if cap else []


def validate(grasps, obj, gripper, config: ValidationConfig | None = None, *, physics: PhysicsConfig | None = None,
             protocol: str = "table", progress=None, **overrides) -> Validation:
    """Execute the first `config.top` grasps of `grasps` (a GraspSet, best first) under
    `config.trials` perturbations each, then further chunks of `top` while fewer than
    `config.target` validated grasps reach `config.success_bar` (up to `config.max_candidates`);
    `overrides` replace config fields (e.g. top=5, seed=1). `progress(n)` is called with the number
    of trials just finished (tqdm's `update`); `progress.total`, where it exists, grows by each
    further chunk's trials."""
    if protocol not in PROTOCOLS:
        raise OpgraspError(f"protocol '{protocol}' unknown; use one of {', '.join(PROTOCOLS)}")
    config = dataclasses.replace(config or ValidationConfig(), **overrides)
    physics = resolve(physics, gripper)
    n = int(config.trials)
    pert = draw_perturbations(config, float(physics.friction[0]))
    ends = chunk_ends(len(grasps), config)
    if not ends:
        return Validation(np.zeros(0), np.zeros(0, int), np.zeros((0, len(OUTCOMES)), int),
                          np.arange(len(grasps)), pert, config, protocol, physics)
    from .batch import check_poses
    poses = np.asarray(grasps.poses[:ends[-1]], dtype=float)
    check_poses(poses)
    run = _runner(obj, gripper, physics, protocol, config, progress)
    openings = getattr(grasps, "openings", None)   # each grasp's pre-grasp opening, for its N trials
    codes = np.zeros((0, n), int)
    for lo, hi in zip([0] + ends[:-1], ends):
        if lo and hasattr(getattr(progress, "__self__", None), "total"):   # a tqdm bar: its total grows
            bar = progress.__self__
            bar.total = (bar.total or 0) + (hi - lo) * n
            bar.refresh()
        flat = perturbed_poses(poses[lo:hi], pert).reshape((hi - lo) * n, 4, 4)
        names = run(flat, np.tile(pert.friction, hi - lo), np.tile(pert.mass_scale, hi - lo),
                    None if openings is None else np.repeat(np.asarray(openings[lo:hi], dtype=float), n))
        codes = np.vstack([codes, np.array([OUTCOMES.index(x) for x in names]).reshape(hi - lo, n)])
        if passing(codes, config).sum() >= int(config.target):
            break
    k = len(codes)
    counts = np.stack([(codes == i).sum(axis=1) for i in range(len(OUTCOMES))], axis=1)
    lifted = counts[:, LIFTED]
    order = validated_order(lifted, grasps.scores, len(grasps), config, codes[:, 0] == LIFTED)
    first = None if config.nominal == "off" else tuple(OUTCOMES[c] for c in codes[:, 0])
    return Validation(lifted / n, np.full(k, n), counts, order, pert, config, protocol, physics, first,
                      rejected_mask(codes, len(grasps), config))


def reorder(grasps, validation: Validation):
    """The GraspSet in the validated order, without the rejected grasps."""
    return grasps.subset(validation.kept_order())


def annotate_grasp_file(data: dict, validation: Validation) -> dict:
    """A grasp-file dict with its grasps in the validated order, each validated grasp carrying
    `robust_success`, `trials` and `outcomes`, and a top-level `validation` record; rejected grasps
    leave the list and are listed (with the same fields) under `validation.rejected`."""
    rows = data["grasps"]
    if len(rows) != len(validation.order):
        raise OpgraspError("validation does not match the grasp file (different number of grasps); re-validate")
    k = len(validation.trials)

    def annotated(i):
        row = dict(rows[int(i)])
        row["planned_rank"] = int(i)
        if i < k:
            row.update(robust_success=round(float(validation.robust_success[i]), 6),
                       trials=int(validation.trials[i]), outcomes=validation.outcome_counts(int(i)))
            if validation.unperturbed is not None:
                row["unperturbed_outcome"] = validation.unperturbed[int(i)]
        return row
    record = validation.to_dict()
    if validation.rejected is not None:
        record["rejected"] = [annotated(i) for i in np.flatnonzero(validation.rejected)]
    return {**data, "grasps": [annotated(i) for i in validation.kept_order()], "validation": record}
