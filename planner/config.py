"""Every tunable number of the planner, with the paper's value (or our stated choice) as default.

SI units inside (m, rad). `dataclasses.asdict(config)` is written into every grasp file.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from opgrasp.errors import OpgraspError

DEG = math.pi / 180.0
PREGRASP_ORDERS = ("open_first", "pregrasp_first", "pregrasp_only")


@dataclass(frozen=True)
class SamplingConfig:
    """How a mesh becomes oriented points (paper section 6)."""

    points_count: int = 8400            # paper: 8,400 (box), 10,800 (cylinder)
    # The paper adds normally distributed noise "up to" 10 deg / 5 mm. We read "up to" as 2 sigma
    # (95 % of samples within the bound), so the sigmas below are half the paper's bounds.
    normal_noise_sigma: float = 5.0 * DEG   # rad, per tangent axis
    position_noise_sigma: float = 0.0025    # m, per axis

    def __post_init__(self):
        _check_finite(self)
        if self.points_count < 1:
            raise OpgraspError(f"points count must be >= 1, got {self.points_count}; pass --points-count N")
        if self.normal_noise_sigma < 0 or self.position_noise_sigma < 0:
            raise OpgraspError("noise must be >= 0; pass --normal-noise-deg / --position-noise-mm >= 0")


@dataclass(frozen=True)
class PlannerConfig:
    """Hough, voxel, pruning, search and ranking parameters (paper sections 4-5)."""

    # -- planarity Hough transform (4): coarse bins; the paper gives no sizes, these are ours.
    theta_bin: float = 45.0 * DEG       # rad; 45 deg keeps a 5-deg-noisy face inside one bin
    phi_bin: float = 45.0 * DEG         # rad
    rho_bin: float = 0.03               # m
    min_bin_votes_frac: float = 0.005   # bins with fewer votes (share of all points) are noise
    lmeds_trials: int = 64              # random subsets for the LMedS (minimum-volume) fit
    plane_max_sigma: float = 0.18       # bin widths: largest robust sigma of a plane bin (noisy box faces: 0.10-0.15)
    curve_max_sigma: float = 0.30       # bin widths: 2nd sigma of a cylinder's curve
    # -- voxel integration (5.1.2)
    voxel_size: float = 0.010           # m; paper: 10 mm, the position error the hand tolerates
    voxel_min_points: int = 2           # fewer points: too little evidence for a normal
    voxel_min_count_frac: float = 0.25  # of a typical point's voxel count: sparser voxels are noise tails
    voxel_min_coherence: float = 0.90   # |sum of unit normals| / count; an edge voxel gives ~0.7
    # Split each voxel's points by the side of their normal along the voxel's principal normal
    # axis (our addition): both faces of a wall thinner than a voxel then survive as two opposed
    # voxels instead of cancelling (a 2 mm cup wall: 486 voxels -> 5 coherent without). False: the paper.
    voxel_split_faces: bool = True
    # -- opposing-voxel pruning (5.1.3)
    opposing_max_angle: float = 20.0 * DEG  # rad; b's normal within this of -n_a
    cone_half_angle: float = 10.0 * DEG     # rad; widening for cylinder/other (paper's max normal noise)
    # Least partner depth (m). None: half a voxel (the paper preset), which keeps a voxel from
    # pairing with itself; with split faces the opposed normal is the evidence, so a 2 mm wall pairs.
    opposing_min_depth: float | None = 0.0
    # A cylinder or other voxel (a plane's normal is accurate) with no partner within
    # `opposing_max_angle` may take the nearest one within this wider angle (rad; our addition,
    # issue 9; None: never, the paper). A faceted or rounded rim (pebble_4,
    # 103 x 66 x 33 mm) has its two sides tilted 20-30 deg from opposed; the closing axis averages
    # both normals, so each face is then ~13 deg off the pad, which a 2.5 mm band still reads.
    # Voxels with a partner within `opposing_max_angle` keep exactly the partner they had.
    opposing_fallback_angle: float | None = 30.0 * DEG
    # -- candidate search (5.2)
    rotation_step: float = 45.0 * DEG   # rad; paper: 45 deg
    contact_tolerance: float = 0.0025   # m; surface within this of the pad plane touches the pad (= position noise sigma; a sphere then reads < half a pad)
    contact_cell: float = 0.005         # m; grid on the pad on which covered area is counted
    min_contact_area_frac: float = 0.5  # of the pad's area, on both pads (paper: "large enough")
    facing_cos: float = 0.5             # a touching point's normal within acos(0.5) = 60 deg of the pad's inward direction
    # Offered-area criterion (our addition, planner/offer.py): a pose the paper's test rejects is
    # accepted when each pad touches at least `offer_min_frac` of what the object offers it there
    # (its silhouette between the pads, in the pad's cells) and at least `offer_floor` m^2.
    # A 15 mm handle cannot cover half a 25 mm pad, but can cover most of the 15 x 25 mm^2 it offers.
    offer_criterion: bool = True
    offer_min_frac: float = 0.4
    offer_floor: float = 7.5e-5         # m^2, 3 cells of 5 mm (0.06 of the pad); see offer.py
    # The offered-area test reads what a pad touches in a band of this half-width (m) around its
    # plane (None: `contact_tolerance`), issue 9: the silhouette it is compared with spreads with
    # the position noise (2 sigma = 5 mm) at every edge, so the touch is counted under the same
    # noise; a pad seated on a thin slab's side or on a rounded rim then reads the patch it holds.
    offer_tolerance: float | None = 0.005
    contact_max_points_per_voxel: int = 12  # thins dense clouds for the contact search only (paper density: ~7)
    check_palm: bool = True             # reject poses whose palm or plates would hit the object
    clearance_margin: float = 0.005     # m; hand grown by half a voxel: the object is known at voxel resolution
    # Back-offs, as fractions of finger_length, tried in order for a rejected pose: the hand moves
    # back along -approach so the contact sits toward the plates' tips (our addition, as GPD does;
    # it lets a low object on a table be grasped). (0.0,) is the paper's search exactly.
    backoff: tuple = (0.0, 0.25, 0.45)
    # With a support plane, a pose still rejected is retried once more, backed off just far enough
    # that the hand clears the support by `support_margin` (a phone or a wrench lying flat: the
    # contact sits at the plates' very tips). Capped at `support_backoff_max` x finger_length.
    support_backoff: bool = True
    support_backoff_max: float = 0.6
    # support plane (nx, ny, nz, d), object frame: the object lies where n . p >= d (e.g. a table
    # under it: (0, 0, 1, 0)); the hand must stay on that side on its way in. None: no support.
    support_plane: tuple | None = None
    support_margin: float = 0.002       # m, hand clearance above the support
    # Issue 9 (our addition): the hand's orientation error turns the plates about the grasp centre,
    # and on a wide low object their tips drop by sin(tilt) x their lever (a tuna can held fully
    # open: 58 mm, 5 mm per 5 deg), far more than `support_margin`. So an accepted pose is raised
    # (backed off along -approach) until the hand would clear the support by `support_margin` even
    # turned by `support_tilt` about the worst axis through the grasp centre, where the raised
    # pose still passes every test; a pose that raise would lose (a phone's 8 mm edge, held at the
    # plates' tips) stays where it is. 10 deg: the paper's "up to 10 deg", which the validator's
    # 5 deg sigma reads as 2 sigma (5-10 deg measured alike, 15 deg worse:
    # experiments/results/everyday/support_tilt/). None: no raise (the paper).
    support_tilt: float | None = 10.0 * DEG
    # A pose is raised only where its pads, raised, still hold this share of their length on the
    # object (the height they hold: the percentile below of the heights of the points between them):
    # half, as the paper's half-a-pad area test. A tuna can's 40 mm side keeps 28 mm; a remote's 20 mm
    # side or a phone's 8 mm edge stays put (a remote raised by up to 30 % of its hold slipped: its top
    # grasp's held-out lifts 32 / 32 -> 23 / 32).
    support_tilt_keep: float = 0.5
    support_tilt_top_percentile: float = 90.0
    # Pre-grasp opening (issue 9, our addition): the clearance tests may put the plates at width +
    # `pregrasp_margin` (at most the full opening) instead of fully open (`pregrasp_order`), as a
    # real gripper is commanded to a pre-grasp width before it moves in; the grasp file carries it
    # and the simulator opens the pads to it. 20 mm = 10 mm per side: the validator's hand error
    # (sim/validate.py) puts a plate 2 sigma = 5 mm off along the closing axis, its 5 deg sigma tilt
    # swings the plate's tip 25 mm x sin 5 deg = 2.2 mm more, and the voxel-centre width reads a
    # curved face narrower than it is (the donut's 28 mm tube: 21-28 mm). Measured on the everyday
    # set (candidates at 5/10/15/20/25 mm, open_first): hex_bar 0/2/21/51/28, donut 0/0/0/7/4.
    # None: always fully open (the paper).
    pregrasp_margin: float | None = 0.020
    # Which opening a pose tries first: "open_first" (fully open, the pre-grasp opening where that
    # fails), "pregrasp_first" (the reverse), "pregrasp_only" (never fully open). Measured (table,
    # best 10, experiments/results/everyday/README.md): pregrasp_first gave the best top-10 on the
    # everyday set (87.4 % validated, 82.5 % not; open_first 85.6 / 80.5 %) and on 200 random_urdfs
    # (87.0 %; open_first 86.2 %), keeping open_first's coverage (pregrasp_only lost one object):
    # an opening that clears at back-off 0 keeps the pads centred on the contact.
    pregrasp_order: str = "pregrasp_first"
    # approach cone (ax, ay, az, half-angle rad): accept only approaches within it. None: any.
    approach_cone: tuple | None = None
    # -- ranking (step 5)
    weight_area: float = 0.4
    weight_com: float = 0.3
    weight_reach: float = 0.3
    # Torque-aware ranking (planner/rank.py): the com term becomes the margin of the pads' friction
    # against the weight's torque about the patch and its pull along the pads. False: the paper
    # preset's linear distance term.
    rank_torque: bool = True
    # Grasps the paper's half-pad test accepts rank above those only the offered-area test accepts
    # (score = (score + passes) / 2): where the paper finds grasps its evidence comes first.
    rank_paper_first: bool = True
    # Grasps accepted only through issue 9's coverage additions (`opposing_fallback_angle`,
    # `offer_tolerance`; `Candidates.fallback`) come after all others in the grasp list (the
    # score is unchanged): they fill objects the stricter tests leave short and never displace
    # their grasps (random_urdfs, unvalidated: top-1 89.5 -> 88.5 % when ranked by score alone).
    rank_fallback_last: bool = True
    friction: float = 1.0               # pad-object sliding friction the ranking assumes (the simulator's default)
    density: float = 900.0              # kg/m^3 for a cloud without an object (objects.DEFAULT_DENSITY: the everyday set's median)
    # The hold term is h / (h + hold_scale). In MuJoCo (table protocol, everyday set) top-10 grasps
    # turned out of the pads at model margins h of 3-9 (toothpaste, hammer), so the disc model
    # overstates the torque the pads hold; 10 puts those margins in the term's steep part.
    hold_scale: float = 10.0
    # Acceptance by hold margin (planner/accept.py, issue 9): reject a candidate whose hold margin
    # (the h above, at the object's mass) is below this. None: no such test (the paper). Chosen on
    # 60 random_urdfs objects (seed 1, not the compare's everyday set) at 600 and at 2,400 kg/m^3,
    # every accepted grasp simulated once (table; experiments/hold_study.py, 18,470 grasps) as the
    # margin from which every bin lifts at least the validator's 0.75 success bar: with the area
    # model's margin 4 at the pads' torsional coefficient 0.002 m ([3, 4): 0.70, [4, 5): 0.79; it was 5
    # at 0.001 m: [4, 5) 0.74, [5, 7) 0.81); with the curvature-aware one (`hold_curvature`,
    # experiments/curv_study.py, at 0.001 m) 3 ([1, 3): 0.46, [3, 4): 0.77, [4, 5): 0.85): set 3
    # with `hold_curvature` on.
    # Applied only as measured: with the object's own mass (not a bare cloud's density estimate)
    # and a support plane (gravity's lever; without one the margin takes the worst direction's and
    # only ranks).
    min_hold_margin: float | None = 4.0
    # Where fewer candidates pass, the best-predicted others (highest margin) stay up to this many
    # in all, flagged fallback (ranked last), so no object loses its grasps to the test: 20, the
    # validator's first chunk (ValidationConfig.top), so the test never shortens what validation
    # gets to choose from. At 10 (the validator's target) the everyday validated top-10 fell from
    # 97.3 to 93.0 % (hammer, dumbbell, phone, rock_cluster: no lifting grasp among 10 weak ones).
    hold_keep: int = 20
    # Curvature-aware torque radius (planner/patch.py, issue 9): the hold margin's torque term
    # takes the patch a rigid pad presses on a curved face (where the surface stays within
    # `patch_depth` of the pad, from the touching normals' shape operator) instead of the
    # contact band's sqrt(area / pi). False: the area model (the paper preset never uses it).
    # Measured (experiments/results/accept/README.md): on the 18,470 random_urdfs grasps above it
    # ranks lifting at ROC AUC 0.878 against the area model's 0.826, and at `min_hold_margin` 3
    # keeps more grasps that lift more often than the area model at 5; on the everyday set, which
    # scores it, it changes nothing measurable (accepted grasps 82.3 / 95.2 % against 82.7 / 95.3 %,
    # top-10 95.0 against 95.3 %). Off by default: the failures its threshold was chosen on are
    # mostly MuJoCo's friction creep (experiments/creep_check.py: with noslip every pebble grasp
    # lifts), so the threshold is to be chosen again once the simulator's creep is settled.
    hold_curvature: bool = False
    # m, conforming depth delta: the pooled AUC is 0.880 / 0.878 / 0.875 / 0.871 / 0.853 at 0.05 /
    # 0.1 / 0.15 / 0.2 / 0.5 mm (random_urdfs only); 0.1 mm is on the plateau and the best for the
    # 2,400 kg/m^3 file. Of the order of the simulated pad's 0.25 mm proud contact spheres.
    patch_depth: float = 0.0001
    # m, the least torque radius: MuJoCo's torsional friction (sim/config.py: 0.001 m per
    # contact) gives a point contact mu F 0.001 m, which the disc model's (2/3) mu F R matches at 1.5 mm.
    patch_min_radius: float = 0.0015
    travel_scale: float = 0.2           # m, translation at which the from-pose reach term has fallen to 1/e
    preferred_approach: tuple = (0.0, 0.0, -1.0)  # object frame; from above, when no --from-pose
    seed: int = 0                        # LMedS subsets

    @classmethod
    def paper(cls, **changes) -> "PlannerConfig":
        """The paper's pipeline as main ran it before issue 9 (the paper report uses it): voxels
        not split by face, partners at least half a voxel deep, the half-pad area test only, the
        fixed back-offs, the linear centre-of-mass term, the plates always fully open. `backoff=(0.0,)` is the paper's search alone."""
        base = dict(voxel_split_faces=False, opposing_min_depth=None, opposing_fallback_angle=None, offer_criterion=False,
                    support_backoff=False, support_tilt=None, rank_torque=False,
                    rank_paper_first=False, pregrasp_margin=None, min_hold_margin=None,
                    hold_curvature=False)
        return cls(**{**base, **changes})

    def __post_init__(self):
        _check_finite(self)
        if self.rotation_step < 1.0 * DEG:
            raise OpgraspError(f"rotation step must be >= 1 deg, got {self.rotation_step / DEG:g} deg")
        positive = ("theta_bin", "phi_bin", "rho_bin", "voxel_size", "rotation_step",
                    "contact_tolerance", "contact_cell")
        for name in positive:
            if not getattr(self, name) > 0:
                raise OpgraspError(f"planner setting {name} must be > 0, got {getattr(self, name)}")
        if self.support_plane is not None and (len(self.support_plane) != 4 or
                                               not math.isclose(math.hypot(*self.support_plane[:3]), 1.0, rel_tol=1e-6)):
            raise OpgraspError("support plane must be nx,ny,nz,d with a unit normal (e.g. 0,0,1,0)")
        if self.support_tilt is not None and not 0 <= self.support_tilt < math.pi / 2:
            raise OpgraspError(f"support tilt must be in [0, 90) deg (or None: no raise), got {self.support_tilt / DEG:g} deg")
        if not 0 <= self.support_tilt_top_percentile <= 100:
            raise OpgraspError(f"support tilt top percentile must be in [0, 100], got {self.support_tilt_top_percentile}")
        if not 0 <= self.support_tilt_keep <= 1:
            raise OpgraspError(f"support tilt keep must be in [0, 1], got {self.support_tilt_keep}")
        if self.approach_cone is not None and (len(self.approach_cone) != 4 or not 0 < self.approach_cone[3] <= math.pi):
            raise OpgraspError("approach cone must be an axis and a half-angle in (0, 180] deg")
        if self.pregrasp_margin is not None and not self.pregrasp_margin >= 0:
            raise OpgraspError(f"pre-grasp margin must be >= 0 m (or None: fully open), got {self.pregrasp_margin}")
        if self.pregrasp_order not in PREGRASP_ORDERS:
            raise OpgraspError(f"pre-grasp order must be one of {', '.join(PREGRASP_ORDERS)}, got {self.pregrasp_order!r}")
        if self.offer_tolerance is not None and not self.offer_tolerance > 0:
            raise OpgraspError(f"offer tolerance must be > 0 m (or None: the contact tolerance), got {self.offer_tolerance}")
        if self.opposing_fallback_angle is not None and not 0 < self.opposing_fallback_angle <= math.pi / 2:
            raise OpgraspError("opposing fallback angle must be in (0, 90] deg (or None: none), got "
                               f"{self.opposing_fallback_angle / DEG:g} deg")
        if self.min_hold_margin is not None and not self.min_hold_margin >= 0:
            raise OpgraspError(f"min hold margin must be >= 0 (or None: no hold test), got {self.min_hold_margin}")
        if self.hold_keep < 0:
            raise OpgraspError(f"hold keep must be >= 0, got {self.hold_keep}")
        if not (self.patch_depth > 0 and self.patch_min_radius >= 0):
            raise OpgraspError("patch depth must be > 0 m and patch min radius >= 0 m")
        if not 0 <= self.min_contact_area_frac <= 1:
            raise OpgraspError("min contact area fraction must be in [0, 1]")


def _check_finite(config) -> None:
    """Every number of a config must be finite (NaN slips through every '< 0' check)."""
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        values = value if isinstance(value, tuple) else (value,)
        if any(isinstance(v, float) and not math.isfinite(v) for v in values):
            raise OpgraspError(f"setting {f.name} must be a finite number, got {value}")


def config_to_dict(config) -> dict:
    """`asdict` with tuples as lists (JSON)."""
    return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(config).items()}


def config_from_dict(cls, data: dict):
    """Rebuild a config from a file's dict, ignoring keys this version does not know."""
    names = {f.name for f in dataclasses.fields(cls)}
    kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items() if k in names}
    return cls(**kwargs)
