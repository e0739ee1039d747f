"""Build and compile the MuJoCo scene of one protocol: plate gripper, free object, optional table.

Built with `mujoco.MjSpec` from the gripper asset and the `ObjectModel` (no XML text).

Hand drive (a choice, see docs/design-notes.md, MuJoCo notes §3): the hand is one body carrying the palm with three
*actuated slide joints* along its own x, y, z axes, driven by force-bounded `intvelocity`
actuators (a position servo on an integrated velocity command), with gravity compensation. Every
protocol moves the hand by translations only, so its orientation is a fixed per-trial frame:
`set_hand_orientation` writes it into `model.body_quat` (an exact, infinitely stiff rotation)
instead of a soft weld to a mocap body. Joints give the contact solver real hand velocities
(direct mocap never lifted a cube, notes §3), avoid the weld data default bug, and a piecewise
constant velocity command lets a whole phase run in one `mj_step(nstep=...)` call.

Pads: two boxes on slide joints along the hand's closing axis (+x), coupled by a joint equality
(symmetric, as a rack-and-pinion plate gripper; two independent force-limited pads would let a
sideways pull carry object and pads along x). One `intvelocity` actuator on the tendon
q_neg + q_pos ramps its target past contact; its force bound is the grip force, which acts on
each pad, so each pad squeezes with exactly `grip_force` once closed (MuJoCo tuning guide). A trial may start
the pads part-closed at the grasp's pre-grasp opening (`set_pregrasp`, issue 9), as a real
gripper is commanded to a width before it moves in.

Each pad is a box that touches through four small spheres standing 0.25 mm proud of its face at
its quarter-centres (`PhysicsConfig.pad_points`; why: `_PAD_POINTS_WHY` below, tests/test_slip.py).

Object: a free body. Builtin parts become MuJoCo primitives (box, cylinder, sphere; a dome is a
single convex mesh); any other mesh becomes its convex hull when the hull stays within
`single_hull_max_gap` of it, else convex parts by `coacd`; both cached on disk under
~/.cache/opgrasp/coacd keyed by the mesh hash and the settings. A part that is a box to within
`box_part_max_gap` (a machined part) becomes a MuJoCo box, whose contacts are analytic. Mass, centre of mass and inertia
are set explicitly from the original watertight mesh and the object's mass (issue 9).
"""
from __future__ import annotations

import hashlib
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from opgrasp.errors import OpgraspError
from opgrasp.planner.hand import hand_boxes

from .config import PROTOCOLS, PhysicsConfig, resolve

# Geom roles for contact bookkeeping (index into Scene.geom_role).
ROLE_OTHER, ROLE_PAD_NEG, ROLE_PAD_POS, ROLE_PALM, ROLE_OBJECT, ROLE_TABLE = range(6)
GRAVITY = (0.0, 0.0, -9.81)
_COMPILE_QUAT = (0.9, 0.1, 0.3, 0.3)   # non-identity at compile so no same-frame shortcut is baked in
_INTEGRATOR = {"implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
               "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
               "euler": mujoco.mjtIntegrator.mjINT_EULER, "rk4": mujoco.mjtIntegrator.mjINT_RK4}
_CONE = {"elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC, "pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL}


@dataclass
class Scene:
    """A compiled scene and the ids a trial needs (names looked up once, at build time).

    model, data : the compiled model and its one reusable MjData
    object_mass : kg; object_com : (3,) m, object frame
    geom_role : (ngeom,) int, ROLE_* of each geom
    """

    model: mujoco.MjModel
    data: mujoco.MjData
    protocol: str
    physics: PhysicsConfig
    gripper: object
    object_name: str
    object_mass: float
    object_com: np.ndarray
    geom_role: np.ndarray
    hand_body: int
    object_body: int
    hand_qpos: np.ndarray        # (3,) qpos addresses of the hand slides (hand x, y, z)
    hand_dof: np.ndarray         # (3,) dof addresses
    pad_qpos: np.ndarray         # (2,) qpos addresses of the pad slides (pad at -x, pad at +x)
    pad_dof: np.ndarray
    object_qpos: int             # qpos address of the object's free joint (7 values)
    object_dof: int
    hand_act: np.ndarray         # (3,) actuator ids = act ids (hand)
    pad_act: np.ndarray          # (1,) actuator id of the grip (tendon q_neg + q_pos)
    pad_close_target: float      # m, grip tendon target past contact (activation upper bound)
    settled_qpos: np.ndarray | None = None   # object rest pose on the table (7,), set by settle()
    extra: dict = field(default_factory=dict)

    def reset(self) -> None:
        mujoco.mj_resetData(self.model, self.data)


def set_hand_orientation(scene: Scene, rotation: np.ndarray) -> None:
    """Fix the hand's world orientation for the next trial ((3, 3) rotation, gripper -> world)."""
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(rotation, dtype=float).ravel())
    scene.model.body_quat[scene.hand_body] = quat
    mujoco.mj_setConst(scene.model, scene.data)


def pregrasp_pad_travel(scene: Scene, opening=None) -> float:
    """m, how far each pad starts closed from fully open so that the pads are `opening` apart as
    the hand comes in (a pre-grasp opening, issue 9); None or >= the full opening: 0 (fully open).
    Clipped to the pad slides' range."""
    full = float(scene.gripper.max_opening)
    if opening is None or not np.isfinite(opening) or opening >= full:
        return 0.0
    return float(np.clip(0.5 * (full - float(opening)), 0.0, 0.5 * full - 0.0005))


def set_pregrasp(scene: Scene, model, data, opening=None) -> None:
    """Open the pads of `data` (after mj_resetData, before mj_forward) to `opening` m: each pad's
    slide and the grip's integrated target (q_neg + q_pos) start at the pre-grasp travel."""
    travel = pregrasp_pad_travel(scene, opening)
    if travel > 0:
        data.qpos[scene.pad_qpos] = travel
        data.act[model.actuator_actadr[scene.pad_act]] = 2.0 * travel


def _principal_inertia(mesh, mass: float):
    """Mass, COM, principal moments and their frame quaternion from a watertight mesh."""
    if not mesh.is_watertight or mesh.volume <= 0:
        raise OpgraspError("object mesh is not watertight (or has no volume); repair it so its mass "
                           "and inertia can be computed (e.g. trimesh.repair or a remesher)")
    com = np.asarray(mesh.center_mass, dtype=float)
    inertia = np.asarray(mesh.moment_inertia, dtype=float) * (mass / mesh.mass)
    moments, axes = np.linalg.eigh(inertia)
    if np.linalg.det(axes) < 0:
        axes[:, 0] *= -1
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(axes).ravel())
    moments = np.maximum(moments, 1e-9 * max(moments.max(), 1e-12))
    return com, moments, quat


def _dome_hull(part: dict) -> tuple[np.ndarray, np.ndarray]:
    from opgrasp.planner.objects import part_mesh
    hull = part_mesh(part).convex_hull
    return np.asarray(hull.vertices, dtype=float), np.asarray(hull.faces, dtype=np.int32)


def _cache_dir() -> Path:
    root = os.environ.get("OPGRASP_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "opgrasp")
    return Path(root) / "coacd"


def hull_gap(mesh, *, percentile: float = 95.0, samples: int = 2000, spacing: float = 0.00025,
             seed: int = 0) -> float:
    """m, how far the mesh's convex hull stands off the mesh: the `percentile` of the distance from
    seeded hull samples to the mesh.

    A box, or a scanned box with noise, stays within a millimetre (0.2-0.3 mm of scan noise:
    0.7-1.3 mm); a bottle's neck, a cup's opening or a tool's handle gives 3-30 mm. A percentile,
    not the maximum, because noise outliers set the maximum (measured: 0.3 mm of noise on the tea
    box, 95th percentile 1.3 mm, maximum 1.8). The volume ratio cannot tell these apart (a box
    with 0.2 mm noise keeps 0.96 of its hull's volume, the everyday water bottle with its neck
    0.97). Distances are to mesh samples about `spacing` apart (scipy KD-tree), so they run high
    by a fraction of a millimetre (0.2-0.3 mm on the convex everyday meshes).
    """
    import trimesh
    from scipy.spatial import cKDTree
    rng = np.random.default_rng(seed)
    on_hull = trimesh.sample.sample_surface(mesh.convex_hull, samples, seed=rng)[0]
    dense = int(np.clip(mesh.area / spacing**2, 200_000, 600_000))
    on_mesh = np.vstack([mesh.vertices, trimesh.sample.sample_surface(mesh, dense, seed=rng)[0]])
    return float(np.percentile(cKDTree(on_mesh).query(on_hull)[0], percentile))


def convex_parts(mesh, physics: PhysicsConfig | None = None):
    """The mesh as convex parts for MuJoCo, cached on disk by mesh hash and settings.

    A nearly convex mesh (`hull_gap` <= physics.single_hull_max_gap) is its own convex hull: one
    part whose flat faces are the mesh's (coacd would cut a box into parts whose faces meet a pad
    at 1-3 points, issue 10). Anything else is split by coacd with the physics' settings.
    Returns a list of (vertices (n, 3) float, faces (f, 3) int) in the mesh frame.
    """
    p = physics or PhysicsConfig()
    verts = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    faces = np.ascontiguousarray(mesh.faces, dtype=np.int64)
    settings = (p.seed, p.coacd_threshold, p.coacd_max_hull_vertices, p.single_hull_max_gap,
                p.single_hull_gap_percentile)
    key = hashlib.sha256(verts.tobytes() + faces.tobytes() + repr(settings).encode()).hexdigest()[:32]
    path = _cache_dir() / f"{key}.npz"
    if path.is_file():
        try:
            with np.load(path, allow_pickle=False) as z:
                n = int(z["n"])
                return [(z[f"v{i}"], z[f"f{i}"]) for i in range(n)]
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
            pass   # a corrupt or truncated cache entry: decompose again and replace it
    if hull_gap(mesh, percentile=p.single_hull_gap_percentile, seed=p.seed) <= p.single_hull_max_gap:
        hull = mesh.convex_hull
        parts = [(np.asarray(hull.vertices, dtype=float), np.asarray(hull.faces, dtype=np.int32))]
    else:
        parts = _coacd(verts, faces, p)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
    np.savez(tmp, n=len(parts), **{f"v{i}": v for i, (v, _) in enumerate(parts)},
             **{f"f{i}": f for i, (_, f) in enumerate(parts)})
    os.replace(tmp, path)
    return parts


def _coacd(verts: np.ndarray, faces: np.ndarray, p: PhysicsConfig) -> list:
    try:
        import coacd
    except ImportError as exc:
        raise OpgraspError("convex decomposition needs the 'coacd' package; pip install coacd") from exc
    coacd.set_log_level("error")
    bound = p.coacd_max_hull_vertices
    # coacd ignores max_ch_vertex unless decimate is on (coacd.run_coacd's signature)
    parts = coacd.run_coacd(coacd.Mesh(verts, faces), threshold=p.coacd_threshold, seed=p.seed,
                            decimate=bound is not None, max_ch_vertex=int(bound or 256))
    return [(np.asarray(v, dtype=float), np.asarray(f, dtype=np.int32)) for v, f in parts]


# A machined part's hull has 8 to a couple of dozen vertices (the L-bracket's 9 and 11). The fit
# (trimesh's rotating-calipers search) costs 3-6 ms even then, so larger hulls, which are curved
# parts, are never tried, and a process fits each part once (`_BOXES`).
_BOX_PART_MAX_VERTICES = 24
_BOXES: dict = {}


def box_of_part(vertices: np.ndarray, max_gap: float | None):
    """(centre (3,), rotation (3, 3), half extents (3,)) of the part's oriented bounding box when
    every box corner lies within `max_gap` of a part vertex (then the part, inside its box, is the
    box to within `max_gap` everywhere) and the box is thicker than `max_gap`; else None."""
    v = np.ascontiguousarray(vertices, dtype=float)
    if max_gap is None or not 8 <= len(v) <= _BOX_PART_MAX_VERTICES:
        return None
    key = (hashlib.sha1(v.tobytes()).hexdigest(), float(max_gap))
    if key not in _BOXES:
        if len(_BOXES) > 4096:
            _BOXES.clear()
        _BOXES[key] = _fit_box(v, float(max_gap))
    return _BOXES[key]


def _fit_box(v: np.ndarray, max_gap: float):
    import trimesh
    to_origin, extents = trimesh.bounds.oriented_bounds(v)
    frame = np.linalg.inv(to_origin)
    rot, centre = frame[:3, :3], frame[:3, 3]
    if np.linalg.det(rot) < 0:
        rot = rot * np.array([1.0, 1.0, -1.0])          # a right-handed frame for the quaternion
    half = 0.5 * np.asarray(extents, dtype=float)
    corners = centre + (np.array(np.meshgrid(*[(-1.0, 1.0)] * 3)).reshape(3, -1).T * half) @ rot.T
    gap = np.linalg.norm(corners[:, None] - v[None], axis=2).min(axis=1).max()
    return (centre, rot, half) if gap <= max_gap and half.min() > max_gap else None   # a flat part stays a mesh


def _add_object(spec: mujoco.MjSpec, obj, physics: PhysicsConfig):
    density = physics.density if physics.density is not None else obj.density
    mass = float(obj.mesh.volume * density)
    com, moments, iquat = _principal_inertia(obj.mesh, mass)
    body = spec.worldbody.add_body(name="object")
    body.add_freejoint(name="object_free")
    body.explicitinertial = True
    body.mass = mass
    body.ipos = com
    body.iquat = iquat
    body.inertia = moments

    def geom(name, **kw):
        g = body.add_geom(name=name, **kw)
        g.condim = physics.pad_condim
        g.friction = list(physics.friction)
        g.contype, g.conaffinity = 1, 1
        g.density = 0.0
        g.rgba = [0.8, 0.5, 0.2, 1.0]
        return g

    if obj.parts:
        for i, part in enumerate(obj.parts):
            kind = part["type"]
            pos = [float(v) for v in part.get("pos", (0.0, 0.0, 0.0))]
            if kind == "box":
                geom(f"object_{i}", type=mujoco.mjtGeom.mjGEOM_BOX, pos=pos,
                     size=[0.5 * float(s) for s in part["size"]])
            elif kind == "cylinder":
                geom(f"object_{i}", type=mujoco.mjtGeom.mjGEOM_CYLINDER, pos=pos,
                     size=[float(part["radius"]), 0.5 * float(part["height"]), 0.0])
            elif kind == "sphere":
                geom(f"object_{i}", type=mujoco.mjtGeom.mjGEOM_SPHERE, pos=pos,
                     size=[float(part["radius"]), 0.0, 0.0])
            elif kind == "dome":
                v, f = _dome_hull(part)
                spec.add_mesh(name=f"object_mesh_{i}", uservert=v.ravel().tolist(),
                              userface=f.ravel().tolist())
                geom(f"object_{i}", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"object_mesh_{i}")
            elif kind == "hull":   # a convex piece given by its vertices (m), e.g. a URDF's own collision blobs
                import trimesh
                hull = trimesh.convex.convex_hull(np.asarray(part["vertices"], dtype=float))
                mesh = spec.add_mesh(name=f"object_mesh_{i}", uservert=hull.vertices.ravel().tolist(),
                                     userface=hull.faces.ravel().tolist())
                mesh.maxhullvert = int(physics.mesh_hull_vertices or -1)
                geom(f"object_{i}", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"object_mesh_{i}")
            else:
                raise OpgraspError(f"unknown part type '{kind}'; use box, cylinder, sphere, dome or hull")
    else:
        for i, (v, f) in enumerate(convex_parts(obj.mesh, physics)):
            box = box_of_part(v, physics.box_part_max_gap)
            if box is not None:                  # a machined part: an analytic box (issue 12)
                centre, rot, half = box
                quat = np.zeros(4)
                mujoco.mju_mat2Quat(quat, np.ascontiguousarray(rot).ravel())
                geom(f"object_{i}", type=mujoco.mjtGeom.mjGEOM_BOX, pos=centre.tolist(), quat=quat.tolist(),
                     size=half.tolist())
                continue
            mesh = spec.add_mesh(name=f"object_mesh_{i}", uservert=v.ravel().tolist(),
                                 userface=f.ravel().tolist())
            mesh.maxhullvert = int(physics.mesh_hull_vertices or -1)
            geom(f"object_{i}", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"object_mesh_{i}")
    return mass, com


# _PAD_POINTS_WHY, measured (tests/test_slip.py, experiments/slip.py): MuJoCo puts a box pad's
# contacts at the corners of its overlap with a flat face, and under a torque its solver moves the
# normal load onto the outermost ones (1.97 N at each corner, 0.25 N at the centre, of 20 N), so a
# box pad resists mu F x the half-diagonal, 1.9x a flat patch's mu F r_bar (Goyal et al. 1991).
# Four points at the quarter-centres of the pad all sit at 0.94 r_bar of a 1 x 2 rectangle (0.92
# for a square), so however the solver shares the load the torque stays near mu F r_bar, and a
# sphere meets a mesh at exactly one point whatever the decomposition. The pad box, 0.25 mm behind
# their tips (`pad_point_protrusion`), still takes edges, curved faces, tilted faces and small
# features that miss the points.
def _tile_centres(half: float, n: int) -> np.ndarray:
    """Centres of n equal tiles along [-half, half]."""
    return (2.0 * np.arange(n) + 1.0 - n) * half / n


def _add_gripper(spec: mujoco.MjSpec, gripper, physics: PhysicsConfig) -> float:
    """Palm + two box pads (gripper frame of docs/design-notes.md); returns the pad close target (m)."""
    half_open = 0.5 * gripper.max_opening
    boxes = hand_boxes(gripper)               # the planner's hand: one geometry for both
    hand = spec.worldbody.add_body(name="hand", quat=list(_COMPILE_QUAT), gravcomp=1.0)
    for axis, name in zip(np.eye(3), ("hand_x", "hand_y", "hand_z")):
        hand.add_joint(name=name, type=mujoco.mjtJoint.mjJNT_SLIDE, axis=axis.tolist())
    palm = hand.add_geom(name="palm", type=mujoco.mjtGeom.mjGEOM_BOX, size=boxes.palm.half.tolist(),
                         pos=boxes.palm.center.tolist())
    palm.mass = gripper.palm_mass
    palm.rgba = [0.3, 0.3, 0.35, 1.0]
    ny, nz = (int(n) for n in physics.pad_points)
    t, hw, hl = 2.0 * boxes.plate_neg.half[0], boxes.plate_neg.half[1], boxes.plate_neg.half[2]
    points = [(cy, cz) for cy in _tile_centres(hw, ny) for cz in _tile_centres(hl, nz)]
    radius = 0.5 * t                       # the sphere stays inside the pad's thickness
    for sign, name, plate in ((-1.0, "pad_neg", boxes.plate_neg), (1.0, "pad_pos", boxes.plate_pos)):
        pad = hand.add_body(name=name, pos=plate.center.tolist(), gravcomp=1.0)
        pad.add_joint(name=f"{name}_slide", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[-sign, 0.0, 0.0],
                      range=[0.0, half_open - 0.0005], limited=mujoco.mjtLimited.mjLIMITED_TRUE)
        box = pad.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=plate.half.tolist())
        box.mass = gripper.finger_mass
        box.rgba = [0.2, 0.4, 0.9, 1.0]
        # Contact points (see _PAD_POINTS_WHY): spheres whose tips stand `pad_point_protrusion`
        # proud of the pad face at the centres of an ny x nz tiling of the pad.
        face = -sign * (0.5 * t + physics.pad_point_protrusion - radius)
        spheres = [pad.add_geom(name=f"{name}_point{k}", type=mujoco.mjtGeom.mjGEOM_SPHERE,
                                size=[radius, 0.0, 0.0], pos=[face, cy, cz], rgba=[0.1, 0.2, 0.6, 1.0])
                   for k, (cy, cz) in enumerate(points)]
        for g in [box, *spheres]:
            g.priority = 1
            g.condim = physics.pad_condim
            g.friction = list(physics.friction)
            g.solref = list(physics.pad_solref)
            g.solimp = list(physics.pad_solimp)
        for g in spheres:
            g.mass = 0.0
    for g in (palm,):
        g.contype, g.conaffinity = 1, 0
    for name in ("hand_x", "hand_y", "hand_z"):
        a = spec.add_actuator(name=f"act_{name}", target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        a.set_to_intvelocity(kp=physics.hand_kp, dampratio=1.0)
        a.actrange = [-physics.hand_travel, physics.hand_travel]
        a.ctrlrange = [-physics.hand_speed_limit, physics.hand_speed_limit]
        a.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        a.forcerange = [-physics.hand_force_limit, physics.hand_force_limit]
        a.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
    # Pads are coupled like a real parallel gripper (rack and pinion): a joint equality keeps
    # them symmetric, and one actuator on the tendon q_neg + q_pos squeezes each pad with its force.
    spec.add_equality(name="pad_mimic", type=mujoco.mjtEq.mjEQ_JOINT, objtype=mujoco.mjtObj.mjOBJ_JOINT,
                      name1="pad_pos_slide", name2="pad_neg_slide",
                      data=[0.0, 1.0] + [0.0] * 10, solref=list(physics.pad_solref))
    tendon = spec.add_tendon(name="grip")
    tendon.wrap_joint("pad_neg_slide", 1.0)
    tendon.wrap_joint("pad_pos_slide", 1.0)
    target = 2.0 * half_open + max(2.0 * physics.grip_force / physics.pad_kp, 0.01)
    a = spec.add_actuator(name="act_grip", target="grip", trntype=mujoco.mjtTrn.mjTRN_TENDON)
    a.set_to_intvelocity(kp=physics.pad_kp, dampratio=1.0)
    a.actrange = [0.0, target]
    a.ctrlrange = [-physics.grip_speed_limit, physics.grip_speed_limit]
    a.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    a.forcerange = [-physics.grip_force, physics.grip_force]
    a.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
    return target


def build_spec(obj, gripper, physics: PhysicsConfig | None = None, protocol: str = "table"):
    """The MjSpec of one protocol's scene (before compiling), plus object mass, COM, pad target."""
    if protocol not in PROTOCOLS:
        raise OpgraspError(f"protocol '{protocol}' unknown; use one of {', '.join(PROTOCOLS)}")
    physics = resolve(physics, gripper)
    spec = mujoco.MjSpec()
    spec.modelname = f"opgrasp_{obj.name}_{protocol}"
    opt = spec.option
    opt.timestep = physics.timestep
    opt.integrator = _INTEGRATOR[physics.integrator]
    opt.cone = _CONE[physics.cone]
    opt.impratio = physics.impratio
    opt.noslip_iterations = int(physics.noslip_iterations)
    opt.gravity = list(GRAVITY)
    opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)   # divergence must stay visible
    if not physics.islands:
        opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_ISLAND)  # one hand, one object (config.py)
    spec.worldbody.add_light(name="light", pos=[0.0, 0.0, 1.5], dir=[0.0, 0.0, -1.0])
    if protocol == "table":
        table = spec.worldbody.add_geom(name="table", type=mujoco.mjtGeom.mjGEOM_PLANE,
                                        size=[0.5, 0.5, 0.01], rgba=[0.7, 0.7, 0.7, 1.0])
        table.friction = list(physics.friction)
        table.condim = 3
        table.contype, table.conaffinity = 1, 1
    mass, com = _add_object(spec, obj, physics)
    target = _add_gripper(spec, gripper, physics)
    one_part = len(spec.body("object").geoms) == 1
    if not (physics.midphase if physics.midphase is not None else not one_part):
        opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_MIDPHASE)   # config.py: the same contacts, cheaper
    return spec, physics, mass, com, target


def compile_spec(spec: mujoco.MjSpec, what: str, hint: str) -> mujoco.MjModel:
    """spec.compile() with the compiler's complaint as one OpgraspError line."""
    try:
        return spec.compile()
    except Exception as exc:  # mujoco raises ValueError with the compiler's message
        raise OpgraspError(f"MuJoCo could not compile {what}: {exc}; {hint}") from exc


def build_scene(obj, gripper, physics: PhysicsConfig | None = None, protocol: str = "table",
                extend=None) -> Scene:
    """Compile the scene for `obj` held by `gripper` under `protocol` ('table' or 'float').

    `extend(spec)`, if given, adds to the spec before compiling: sensors (sim/rollout.py) or
    visual-only elements (sim/render.py, sim/viewer.py); a visual addition must not change what
    collides or moves.
    """
    spec, physics, mass, com, target = build_spec(obj, gripper, physics, protocol)
    if extend is not None:
        extend(spec)
    model = compile_spec(spec, f"the scene of {obj.name}", "check the object's mesh and the physics values")
    data = mujoco.MjData(model)

    def jid(name):
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)

    def aid(name):
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name)

    role = np.full(model.ngeom, ROLE_OTHER, dtype=np.int8)
    obj_body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "object")
    role[model.geom_bodyid == obj_body] = ROLE_OBJECT
    for name, r in (("pad_neg", ROLE_PAD_NEG), ("pad_pos", ROLE_PAD_POS)):   # every tile of the pad
        role[model.geom_bodyid == mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)] = r
    for name, r in (("palm", ROLE_PALM), ("table", ROLE_TABLE)):
        gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)
        if gid >= 0:
            role[gid] = r
    hand_j = [jid(n) for n in ("hand_x", "hand_y", "hand_z")]
    pad_j = [jid(n) for n in ("pad_neg_slide", "pad_pos_slide")]
    obj_j = jid("object_free")
    return Scene(model=model, data=data, protocol=protocol, physics=physics, gripper=gripper,
                 object_name=obj.name, object_mass=mass, object_com=np.asarray(com, dtype=float),
                 geom_role=role, hand_body=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "hand"),
                 object_body=obj_body,
                 hand_qpos=model.jnt_qposadr[hand_j].copy(), hand_dof=model.jnt_dofadr[hand_j].copy(),
                 pad_qpos=model.jnt_qposadr[pad_j].copy(), pad_dof=model.jnt_dofadr[pad_j].copy(),
                 object_qpos=int(model.jnt_qposadr[obj_j]), object_dof=int(model.jnt_dofadr[obj_j]),
                 hand_act=np.array([aid(f"act_hand_{a}") for a in "xyz"]),
                 pad_act=np.array([aid("act_grip")]),
                 pad_close_target=float(target))
