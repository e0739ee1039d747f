"""Every tunable number of the simulator (physics, protocol timing, success bounds), SI units.

Defaults follow MuJoCo's own tuning guide (mujoco.readthedocs.io, modeling.html#model-tuning),
the Menagerie Robotiq 2F-85 pads, and the published grasp protocols collected in
docs/design-notes.md, MuJoCo notes §6 (ACRONYM, DexGraspBench, GraspDataGen, robosuite). `dataclasses.asdict`
of the resolved config (see `resolve`) is written into every results file.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from opgrasp.errors import OpgraspError

DEG = math.pi / 180.0
PROTOCOLS = ("table", "float")
INTEGRATORS = ("implicitfast", "implicit", "euler", "rk4")
CONES = ("elliptic", "pyramidal")


@dataclass(frozen=True)
class PhysicsConfig:
    """Physics, protocol and outcome parameters of one simulation run (SI: m, s, N, kg, rad)."""

    # -- engine
    timestep: float = 0.002             # s; MuJoCo tuning guide: ~2 ms; creep did not depend on dt (notes §1)
    integrator: str = "implicitfast"    # tuning guide; the engine default Euler is called "unfortunate"
    cone: str = "elliptic"              # elliptic + impratio 10: 10x less creep than pyramidal (notes §1)
    impratio: float = 10.0              # Menagerie 2F-85, DexGraspBench
    # 0: creep at impratio 10 is ~0.13 mm/s (notes §1). noslip 3 removes it (pebbles lift) but leaves a
    # 2-deg tilted pad 0.48 of its pull capacity against 0.88 (impratio 100 the same), and costs
    # 1.1-1.3x: not the default (experiments/results/contact/README.md, tests/test_tilted_pads.py).
    noslip_iterations: int = 0
    # MuJoCo's constraint islands (on by default since 3.3.6): a scene has one hand and one object,
    # which touch in every step that matters, so island discovery is overhead. Off (mjDSBL_ISLAND)
    # measured 2.3-2.5 % less CPU per L-bracket trial (mujoco 4.1.0, 160 trials, outcomes identical,
    # final qpos within 1e-5 m), ~6 % on a quiet machine with 4.0.1; MJWarp has no islands at all.
    islands: bool = False
    # MuJoCo's midphase (a bounding-volume tree over each body's geoms) pays where a body has many:
    # a decomposed mesh. Against a one-part object the pads' five geoms meet one geom either way, and
    # the tree walk costs more than testing the pairs: off measured 3-6 % less CPU per trial (box 3 %,
    # cylinder 5-6 %, a one-hull soda can 4 %; L-bracket, two boxes, the same; a two-hull mesh +6 %),
    # every outcome, lift and slip identical (MuJoCo orders the contacts as without the tree;
    # experiments/engine_options.py). None: off for a one-part object, on otherwise.
    midphase: bool | None = None
    # -- contact: friction coefficients (sliding, torsional m, rolling m). Sliding 1.0 as ACRONYM and
    # GraspDataGen; rolling 1e-4 m as robosuite's table. Torsional 0.002 m: where a rigid plate meets a
    # rounded face at one point, this alone resists a turn, and a rubber pad's Hertz contact resists up
    # to (3 pi / 16) mu F a, i.e. 1.3-3.9 mm at 20 N on radii of 10-50 mm (E 2-10 MPa). 0.001 m (a hard
    # pad, the default before) let rounded objects turn out of the pads (pebble_3 53 % of its grasps
    # lift, 88 % at 0.002); DexGraspBench's 0.02 m let a 1 mm rim strip resist 0.8 N m. On a flat face
    # torsion comes from the spread of the pad's contact points, and the flat-pad slip tests read the
    # same at 0.001-0.005 (experiments/results/contact/README.md, "The torsional coefficient").
    friction: tuple = (1.0, 0.002, 1e-4)
    pad_condim: int = 4                 # sliding + torsional friction on the pads (notes, DexGraspBench)
    pad_solref: tuple = (0.004, 1.0)    # s, damping ratio; Menagerie 2F-85 pads; >= 2 * timestep
    pad_solimp: tuple = (0.95, 0.99, 0.001, 0.5, 2.0)  # Menagerie 2F-85 pads (crisp contact)
    pad_points: tuple = (2, 2)          # contact spheres per pad (across its width, along its length), at
                                        # tile centres; torsion / analytic on a face covering 100, 75, 50 % of the
                                        # pad: (2, 2) 0.96, 1.16, 0.68; (2, 4) 1.12, 1.04, 0.96 but +19 % trial time
                                        # on the box, +90 % on a 744-vertex hull; (0, 0): box only, 1.9x
    # m, sphere tips proud of the pad face. Just above a point's working penetration (0.07 mm at
    # 5 N, 0.19 mm with the whole 20 N on one point) so that on a flat face square to the pad the
    # points alone carry the load (issue 10), but no more: where a rigid plate meets the object
    # along a line (a curved face, or a flat one tilted by the pose's 1-2 deg of normal noise)
    # the plate's own face must still touch. At 0.5 mm the points held it off and left one point
    # per pad, a pinch that pivots (measured, experiments/results/paper/README.md: a 2 deg tilt held
    # 0.24 of the flat-patch torque, 0.44 at 0.25 mm; square pads 0.96 at both on a 134 g box).
    # Penetration grows as the object gets lighter: on a 13 g box the face touches too and square
    # pads read 1.12 (0.92 at 0.5 mm); the Franka's 70 N and the 2F-85's 235 N press the points
    # 0.5-0.8 mm in, past either value, so their faces touched before as well.
    pad_point_protrusion: float = 0.00025
    # -- gripper drive
    grip_force: float | None = None     # N per pad; None: the gripper asset's max_grip_force (20 N)
    pad_kp: float = 2000.0              # N/m; force saturates at grip_force once 1 cm past contact
    close_time: float = 0.3             # s; pads ramp from open to past-closed in this time
    squeeze_time: float = 0.15          # s; pads keep squeezing before the lift (force settles)
    # -- hand drive (3 actuated slides, see scene.py)
    hand_kp: float = 20000.0            # N/m; 0.1 mm sag per 2 N of load, ~1 mm lag at 0.2 m/s
    hand_force_limit: float = 400.0     # N per axis; bounded so a hand driven into the table stops
    hand_travel: float = 10.0           # m, +- range of each hand slide's integrated target (a bound, never reached)
    hand_speed_limit: float = 2.0       # m/s, hand velocity command bound (the protocols move at <= 0.25 m/s)
    grip_speed_limit: float = 5.0       # m/s, bound on the grip tendon's closing command (close_time 0.3 s: ~0.4 m/s)
    approach_distance: float = 0.05     # m; the hand starts this far back along -approach
    approach_speed: float = 0.25        # m/s
    # -- object
    density: float | None = None        # kg/m^3 override for every object; None: the object's own mass (issue 9)
    settle_time: float = 0.5            # s; table protocol lets the object come to rest first
    # -- table protocol: lift and hold
    lift_height: float = 0.10           # m; DexGraspBench tabletop variant lifts 0.1 m
    lift_speed: float = 0.2             # m/s
    hold_time: float = 1.0              # s; held in the air after the lift
    # -- float protocol: gravity off while closing, then hold and pull (DexGraspBench / GraspDataGen)
    float_hold_time: float = 0.3        # s; gravity on, no pull
    pull_factor: float = 1.0            # x object weight; GraspDataGen tugs with 1 g*m, DexGraspBench ~10*m N
    pull_time: float = 0.4              # s per direction; GraspDataGen 0.5 s, DexGraspBench 2 s
    pull_directions: tuple = ((1.0, 0.0, 0.0), (-1.0, 0.0, 0.0), (0.0, 1.0, 0.0),
                              (0.0, -1.0, 0.0), (0.0, 0.0, 1.0), (0.0, 0.0, -1.0))  # world = object frame
    # -- outcome bounds
    slip_bound: float = 0.02            # m; object motion relative to the hand (DexGraspBench: 5 cm)
    tilt_bound: float = 15.0 * DEG      # rad; object rotation relative to the hand (DexGraspBench: 15 deg)
    push_bound: float = 0.01            # m; object pushed more than this before closing -> collision
    lift_fraction: float = 0.5          # lifted needs the object to rise >= this x lift_height
    blocking_axis_cos: float = 0.7      # a hand/object contact while approaching whose |normal . closing
    #                                     axis| is below this blocks (a pad tip or palm pushing), not squeezes
    record_every: int = 5               # steps between samples up to the end of the squeeze (10 ms)
    record_every_held: int = 25         # steps between samples while lifting, holding, pulling (50 ms)
    seed: int = 0                       # convex decomposition seed (the trials themselves draw nothing)
    # -- mesh objects: one convex hull when the hull stays within this distance of the mesh, else coacd
    single_hull_max_gap: float = 0.0015  # m; measured hull_gap (95th percentile): convex everyday meshes
                                         # 0.2-0.3 (sampling), boxes with 0.2 / 0.3 / 0.5 mm scan noise
                                         # 0.7 / 1.1 / 1.7, pill bottle 1.8, jar 2.7, water bottle 4.2, mug 14
    single_hull_gap_percentile: float = 95.0  # of hull-to-mesh distances (the maximum follows noise outliers)
    coacd_threshold: float = 0.05       # coacd concavity threshold (its default; Wei et al. 2022)
    coacd_max_hull_vertices: int | None = None  # per-part vertex bound (coacd decimate); None: unbounded
    mesh_hull_vertices: int | None = None       # MuJoCo's maxhullvert for object meshes; None: the whole hull
                                                # (64 saved only 5-15 % of trial time on the everyday meshes)
    # m; a convex part whose oriented bounding box has every corner within this of the part is
    # simulated as a MuJoCo box (analytic sphere-box and box-box contacts instead of the general
    # convex test, issue 12): every face moves by at most this, below the pad points' 0.25 mm
    # standoff. Machined parts (the L-bracket's two) qualify; rounded or scanned boxes do not
    # (tea box 4.5 mm, phone 3.0). None: every part stays a mesh.
    box_part_max_gap: float | None = 0.0002

    def __post_init__(self):
        positive = ("timestep", "impratio", "pad_kp", "close_time", "hand_kp", "hand_force_limit",
                    "hand_travel", "hand_speed_limit", "grip_speed_limit", "coacd_threshold",
                    "approach_speed", "lift_height", "lift_speed", "pull_time", "slip_bound",
                    "tilt_bound", "push_bound")
        for name in positive:
            if not getattr(self, name) > 0:
                raise OpgraspError(f"physics {name} must be > 0, got {getattr(self, name)}")
        for name in ("approach_distance", "squeeze_time", "settle_time", "hold_time", "single_hull_max_gap",
                     "pad_point_protrusion",
                     "float_hold_time", "pull_factor", "noslip_iterations"):
            if not getattr(self, name) >= 0:
                raise OpgraspError(f"physics {name} must be >= 0, got {getattr(self, name)}")
        if self.integrator not in INTEGRATORS:
            raise OpgraspError(f"integrator '{self.integrator}' unknown; use one of {INTEGRATORS}")
        if self.cone not in CONES:
            raise OpgraspError(f"cone '{self.cone}' unknown; use one of {CONES}")
        if len(self.friction) != 3 or min(self.friction) < 0:
            raise OpgraspError("friction must be (sliding, torsional, rolling) >= 0")
        if self.grip_force is not None and not self.grip_force > 0:
            raise OpgraspError(f"grip_force must be > 0 N, got {self.grip_force}")
        if self.density is not None and not self.density > 0:
            raise OpgraspError(f"density must be > 0 kg/m^3, got {self.density}")
        if int(self.record_every) < 1 or int(self.record_every_held) < 1:
            raise OpgraspError("record_every must be >= 1 step")
        if len(self.pad_points) != 2 or min(self.pad_points) < 0 or (0 in self.pad_points) != (max(self.pad_points) == 0):
            raise OpgraspError("pad_points must be (across, along) counts > 0, or (0, 0) for a plain box pad")
        if self.box_part_max_gap is not None and not self.box_part_max_gap >= 0:
            raise OpgraspError(f"physics box_part_max_gap must be >= 0 m (or None), got {self.box_part_max_gap}")
        for name in ("coacd_max_hull_vertices", "mesh_hull_vertices"):
            if getattr(self, name) is not None and not int(getattr(self, name)) >= 4:
                raise OpgraspError(f"{name} must be >= 4 (a tetrahedron), or None")
        if not 0 < self.single_hull_gap_percentile <= 100:
            raise OpgraspError("single_hull_gap_percentile must be in (0, 100]")
        if not 0 < self.lift_fraction <= 1:
            raise OpgraspError("lift_fraction must be in (0, 1]")
        if not 0 <= self.blocking_axis_cos <= 1:
            raise OpgraspError("blocking_axis_cos must be in [0, 1]")

    def steps(self, seconds: float) -> int:
        """Whole timesteps covering `seconds` (at least 1 for a positive duration)."""
        return int(math.ceil(seconds / self.timestep - 1e-9)) if seconds > 0 else 0


def with_sliding(physics: PhysicsConfig, sliding: float) -> PhysicsConfig:
    """`physics` with the sliding friction coefficient of pads and object (friction[0]) replaced."""
    _, torsional, rolling = physics.friction
    return dataclasses.replace(physics, friction=(float(sliding), torsional, rolling))


def with_torsional(physics: PhysicsConfig, torsional: float) -> PhysicsConfig:
    """`physics` with the pads' torsional friction coefficient (m, friction[1]) replaced."""
    sliding, _, rolling = physics.friction
    return dataclasses.replace(physics, friction=(sliding, float(torsional), rolling))


def resolve(physics: PhysicsConfig | None, gripper) -> PhysicsConfig:
    """The config with `grip_force` filled from the gripper asset, as written into results."""
    physics = physics or PhysicsConfig()
    if physics.grip_force is None:
        physics = dataclasses.replace(physics, grip_force=float(gripper.max_grip_force))
    return physics


def physics_dict(physics: PhysicsConfig) -> dict:
    """JSON-ready `asdict` (tuples become lists)."""
    def plain(v):
        return [plain(x) for x in v] if isinstance(v, (tuple, list)) else v
    return {k: plain(v) for k, v in dataclasses.asdict(physics).items()}
