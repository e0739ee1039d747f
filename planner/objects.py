"""Objects to grasp: the builtin shapes of `assets/objects/` and user meshes, as watertight meshes in metres."""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np
import trimesh

from opgrasp.errors import OpgraspError

# A hand-held object is a few centimetres to a few decimetres; an extent above this is millimetres.
MAX_EXTENT_M = 2.0
# kg/m^3 for a mesh that states no mass: the median effective density (published mass / solid mesh
# volume) of the 17 everyday objects whose mass is published (assets/objects/everyday/objects.json,
# 910), rounded. Not ACRONYM's 150 kg/m^3: light made-up masses make every grasp look good.
DEFAULT_DENSITY = 900.0
DEFAULT_MASS_SOURCE = f"default density {DEFAULT_DENSITY:g} kg/m^3 (no mass stated)"


@lru_cache(maxsize=1)
def _objects_dir() -> Path:
    import opgrasp.assets
    return Path(opgrasp.assets.__file__).resolve().parent / "objects"


def builtin_names() -> list[str]:
    return list(_builtin_names())


@lru_cache(maxsize=1)
def _builtin_names() -> tuple[str, ...]:
    """The asset folder's builtins, listed once per process (a glob and path resolution per call
    were ~0.1 ms of every `plan("box")`, issue 12)."""
    return tuple(sorted(p.stem for p in _objects_dir().glob("*.json")))


@dataclass(frozen=True)
class ObjectModel:
    """An object in its own frame (metres; builtins rest on z = 0 with z up).

    parts : primitive parts (dicts as in assets/objects/README.md) or () for a mesh file
    mesh : watertight triangle mesh of the whole object (union of the parts), object frame
    """

    name: str
    source: str                      # "builtin:NAME" or the mesh file path
    mesh: trimesh.Trimesh
    density: float = DEFAULT_DENSITY  # kg/m^3, effective over the mesh volume: mass / volume
    parts: tuple = ()
    scale: float = 1.0
    points_count: int | None = None  # the paper's sample count, for builtins
    meta: dict = field(default_factory=dict)
    mass_source: str = DEFAULT_MASS_SOURCE   # where the mass comes from (a published mass, a material, a flag)

    @property
    def mass(self) -> float:
        """kg, from the mesh volume and the density (a stated mass sets the density, see with_mass)."""
        return float(self.mesh.volume * self.density)

    @property
    def center_of_mass(self) -> np.ndarray:
        return np.asarray(self.mesh.center_mass, dtype=float)

    def to_dict(self) -> dict:
        out = {"name": self.name, "source": self.source, "frame": "object",
               "density": self.density, "mass": self.mass, "mass_source": self.mass_source}
        if self.scale != 1.0:
            out["scale"] = self.scale
        if self.meta.get("collision"):     # the convex pieces it was simulated with, read back by resolve_object
            out["collision"] = self.meta["collision"]
        return out


def hull_parts(path) -> tuple:
    """The convex collision pieces of a `*.hulls.json` ({"hulls": [[[x, y, z], ...], ...]}, metres)
    as `hull` parts: the simulator uses them instead of a convex decomposition."""
    try:
        hulls = json.loads(Path(path).read_text())["hulls"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise OpgraspError(f"cannot read the collision hulls {path} ({exc}); regenerate the set") from None
    return tuple({"type": "hull", "vertices": v} for v in hulls)


def with_mass(obj: ObjectModel, *, mass: float | None = None, density: float | None = None,
              source: str | None = None) -> ObjectModel:
    """The object at a stated mass (kg) or density (kg/m^3) (`--mass` / `--density`); inertia then
    follows from the mesh. Neither: the object unchanged."""
    import dataclasses
    if mass is not None and density is not None:
        raise OpgraspError("give --mass or --density, not both")
    for flag, value in (("--mass", mass), ("--density", density)):
        if value is not None and not (np.isfinite(value) and value > 0):
            raise OpgraspError(f"{flag} must be a positive number, got {value}")
    if mass is not None:
        return dataclasses.replace(obj, density=float(mass) / float(obj.mesh.volume),
                                   mass_source=source or f"--mass {mass:g} kg")
    if density is not None:
        return dataclasses.replace(obj, density=float(density), mass_source=source or f"--density {density:g} kg/m^3")
    return dataclasses.replace(obj, mass_source=source) if source else obj


def part_mesh(part: dict) -> trimesh.Trimesh:
    """One primitive part as a watertight mesh placed at `part['pos']`."""
    kind = part["type"]
    pos = np.asarray(part.get("pos", (0.0, 0.0, 0.0)), dtype=float)
    if kind == "box":
        mesh = trimesh.creation.box(extents=part["size"])
    elif kind == "cylinder":
        mesh = trimesh.creation.cylinder(radius=part["radius"], height=part["height"], sections=128)
    elif kind == "sphere":
        mesh = trimesh.creation.icosphere(subdivisions=4, radius=part["radius"])
    elif kind == "dome":
        # Spherical cap (a quadric) of base radius a and height h <= a: sphere radius
        # R = (a^2 + h^2) / 2h; the profile (r, z) runs from the rim up to the apex.
        a, h = part["radius"], part["height"]
        if not 0 < h <= a:
            raise OpgraspError(f"dome height must be in (0, radius], got height {h} and radius {a}")
        big = (a * a + h * h) / (2 * h)
        rim = np.arcsin(a / big)
        t = np.linspace(rim, 0.0, 33)
        profile = np.column_stack([big * np.sin(t), h - big * (1 - np.cos(t))])
        profile = np.vstack([[0.0, 0.0], profile])
        mesh = trimesh.creation.revolve(profile, sections=128)
    else:
        raise OpgraspError(f"unknown part type '{kind}'; use box, cylinder, sphere or dome")
    mesh.apply_translation(pos)
    return mesh


def load_builtin(name: str) -> ObjectModel:
    """A builtin object by name (`opgrasp plan --object NAME`); only the asset folder's own files."""
    known = builtin_names()
    if name not in known:   # never a path: `builtin:../../x` must not reach outside the assets folder
        raise OpgraspError(f"unknown object '{name}'; builtin objects are: {', '.join(known)}")
    spec = json.loads(_builtin_text(name))
    obj = object_from_parts(name, spec["parts"], density=spec.get("density", DEFAULT_DENSITY),
                            points_count=spec.get("points_count"), source=f"builtin:{name}")
    return with_mass(obj, mass=spec.get("mass"), source=spec.get("mass_source", DEFAULT_MASS_SOURCE))


@lru_cache(maxsize=None)
def _builtin_text(name: str) -> str:
    return (_objects_dir() / f"{name}.json").read_text()


def object_from_parts(name: str, parts, *, density: float = DEFAULT_DENSITY,
                      points_count: int | None = None, source: str | None = None) -> ObjectModel:
    """An object made of primitive parts (their union), e.g. a cylinder of custom size in a test."""
    # Built once per distinct parts list and copied (with what trimesh has computed of it, which
    # the copy's own changes never write back): building the box's mesh was ~0.5 ms of every
    # `plan("box")` (issue 12); a union of parts costs far more.
    try:
        key = json.dumps(list(parts), sort_keys=True)
    except TypeError:                    # e.g. numpy arrays in the parts: built afresh
        key = None
    mesh = _merged_mesh(list(parts)) if key is None else _parts_mesh(key).copy(include_cache=True)
    return ObjectModel(name=name, source=source or f"parts:{name}", mesh=mesh, density=density,
                       parts=tuple(dict(p) for p in parts), points_count=points_count)


@lru_cache(maxsize=64)
def _parts_mesh(parts_json: str) -> trimesh.Trimesh:
    """The merged mesh of parts given as JSON; never handed out itself, only copies of it. Its mass
    properties are computed here, once, so every copy carries them (0.25 ms of every `plan("box")`)."""
    mesh = _merged_mesh(json.loads(parts_json))
    mesh.mass_properties
    return mesh


def _merged_mesh(parts: list) -> trimesh.Trimesh:
    meshes = [part_mesh(p) for p in parts]
    mesh = meshes[0] if len(meshes) == 1 else trimesh.boolean.union(meshes, engine="manifold")
    mesh.merge_vertices()
    return mesh


MESH_SUFFIXES = (".stl", ".obj", ".ply", ".off", ".glb", ".gltf")
MIN_EXTENT_M = 1e-3     # an object under 1 mm across is a unit mistake or a degenerate mesh


def check_mesh(mesh: trimesh.Trimesh, what: str) -> trimesh.Trimesh:
    """The one rule every object passes before planning or simulation: a closed solid in metres.

    Refuses (one line, with the fix): no triangles, non-finite vertices, fewer than 4 faces, not
    watertight (open, single triangle), no volume (flat or collinear), millimetre-sized extents.
    Returns the mesh, turned outward when its faces were wound inward.
    """
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise OpgraspError(f"{what} has no triangles; export it as a triangle mesh")
    if not np.isfinite(mesh.vertices).all():
        raise OpgraspError(f"{what} has non-finite (NaN or inf) vertices; repair it before planning")
    extent = float(np.max(mesh.extents))
    if extent > MAX_EXTENT_M:
        raise OpgraspError(f"{what} is {extent:g} m across, which looks like millimetres; "
                           "pass --scale 0.001 (or a smaller --scale) to convert it to metres")
    if extent < MIN_EXTENT_M:
        raise OpgraspError(f"{what} is {extent * 1000:.3g} mm across; it is degenerate or not in metres "
                           "(pass --scale to convert it)")
    if len(mesh.faces) < 4 or not mesh.is_watertight:
        raise OpgraspError(f"{what} is not a closed surface (open edges or holes); the planner and the "
                           "simulator need a watertight solid: repair it (e.g. trimesh's fill_holes, MeshLab)")
    with np.errstate(all="ignore"):      # trimesh divides by the volume for the centre of mass
        volume = float(mesh.volume)
    if not abs(volume) >= MIN_EXTENT_M ** 3:
        raise OpgraspError(f"{what} encloses no volume (flat or collinear triangles); give a solid mesh")
    if volume < 0:
        mesh.invert()
    return mesh


def load_mesh(path: str | Path, *, scale: float | None = None,
              density: float = DEFAULT_DENSITY) -> ObjectModel:
    """A mesh file trimesh can read, in metres (or scaled by `scale`), checked by `check_mesh`."""
    path = Path(path)
    if not path.is_file():
        raise OpgraspError(f"mesh file not found: {path}; check the path given to --mesh")
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise OpgraspError(f"{path} is not a mesh file (suffix {path.suffix or 'none'}); "
                           f"give one of {', '.join(MESH_SUFFIXES)}")
    if scale is not None and not (np.isfinite(scale) and scale > 0):
        raise OpgraspError(f"--scale must be a finite number > 0, got {scale}")
    if not (np.isfinite(density) and density > 0):
        raise OpgraspError(f"density must be a finite number > 0 (kg/m^3), got {density}")
    try:
        # Unprocessed first, so that NaN vertices are seen before trimesh's merge drops them.
        raw = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types for unreadable files
        raise OpgraspError(f"cannot read mesh {path}: {exc}; use a format trimesh reads (STL, OBJ, PLY, OFF, GLB)")
    if not isinstance(raw, trimesh.Trimesh) or len(raw.faces) == 0:
        raise OpgraspError(f"mesh {path} has no triangles; export it as a triangle mesh")
    if not np.isfinite(raw.vertices).all():
        raise OpgraspError(f"mesh {path} has non-finite (NaN or inf) vertices; repair it before planning")
    mesh = trimesh.Trimesh(raw.vertices, raw.faces, process=True)
    if scale is not None:
        mesh.apply_scale(scale)
    check_mesh(mesh, f"mesh {path}")
    source = str(path.resolve())   # absolute: the grasp file finds its object from any folder
    return ObjectModel(name=path.stem, source=source, mesh=mesh, density=density,
                       scale=1.0 if scale is None else float(scale))


def resolve_object(source, *, scale: float | None = None, density=None, base=None) -> ObjectModel:
    """The one resolver: a name, a path or a grasp file's `object` entry -> ObjectModel.

    source : an ObjectModel (returned as is); `builtin:NAME`; `everyday:NAME`; a bare builtin or
        everyday-set name; a mesh file path (STL, OBJ, PLY, OFF, GLB); or a grasp file's `object`
        dict (its source, scale and density)
    base : the grasp file's folder; a relative mesh path is also looked up there
    density : kg/m^3, replaces the object's own
    """
    import dataclasses

    if isinstance(source, ObjectModel):
        return source
    mass_source = None
    if isinstance(source, dict):
        if "source" not in source:
            raise OpgraspError("the grasp file's 'object' lacks 'source' (builtin:NAME or a mesh path); re-plan")
        scale = source.get("scale", scale)
        density = source.get("density", density)
        mass_source = source.get("mass_source")
        collision = source.get("collision")
        source = source["source"]
    else:
        collision = None
    for name, value in (("scale", scale), ("density", density)):
        if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))
                                  or not (np.isfinite(value) and value > 0)):
            raise OpgraspError(f"object {name} must be a finite number > 0, got {value!r}; fix the grasp file or flag")
    source = str(source)
    head, _, rest = source.partition(":")
    if head == "builtin" and rest:
        obj = load_builtin(rest)
    elif head == "everyday" and rest:
        from opgrasp.planner.everyday import load_everyday
        obj = load_everyday(rest)
    elif head in ("points", "cloud", "camera"):
        raise OpgraspError(f"object source '{source}' is a point cloud, not an object the simulator can "
                           "build; plan from the object's mesh (--mesh) to simulate its grasps")
    elif Path(source).suffix.lower() in MESH_SUFFIXES:
        path = Path(source)
        if base is not None and not path.is_absolute() and not path.exists():
            path = Path(base) / path
        obj = load_mesh(path, scale=None if scale in (None, 1.0) else float(scale))
    else:
        from opgrasp.planner.everyday import everyday_names, load_everyday
        if source in builtin_names():
            obj = load_builtin(source)
        elif source in everyday_names():
            obj = load_everyday(source)
        else:
            raise OpgraspError(f"unknown object '{source}'; use a builtin ({', '.join(builtin_names())}), "
                               f"an everyday-set name, builtin:NAME, everyday:NAME or a mesh file "
                               f"({', '.join(MESH_SUFFIXES)})")
    if density is not None and float(density) != obj.density:
        obj = dataclasses.replace(obj, density=float(density),
                                  mass_source=str(mass_source or f"density {float(density):g} kg/m^3"))
    if collision:      # a set's own convex pieces (load_indexed), as the file's trials used them
        path = Path(collision)
        if base is not None and not path.is_absolute() and not path.exists():
            path = Path(base) / path
        obj = dataclasses.replace(obj, parts=hull_parts(path), meta={**obj.meta, "collision": str(collision)})
    return obj
