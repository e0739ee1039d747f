"""A simulated depth camera (issue 5): rays cast in a MuJoCo scene of the object -> a partial point cloud.

No GPU or display is needed: every pixel is one ray of `mujoco.mj_multiRay` from the camera
centre (a pinhole camera, square pixels). The scene holds the object's *true* triangle mesh (not
the simulator's convex parts: MuJoCo's ray-mesh test intersects the triangles, so a mug's cavity
is seen as a cavity; vertices are stored in float32, ~1e-8 m) as a static, non-colliding geom in
`OBJECT_GROUP`, and a table slab with its top at z = 0 in `TABLE_GROUP`. Rays see only those two groups (`geomgroup`), so nothing else in the model can
enter the cloud; a ray that first hits the table is dropped (the table occludes, as a real one
does, but is not part of the object's cloud).

Viewpoints: `views` cameras on a circle around the object's bounding-box centre, at
`distance` and `elevation` above the horizontal, evenly spaced in azimuth starting at `azimuth`,
each looking at that centre (world up = +z). The object frame is the world frame (builtins and
the everyday set rest on z = 0 with z up).

Noise: Gaussian range noise of `depth_noise_sigma` along each ray (seeded), as a time-of-flight
or stereo sensor errs along its line of sight; no pixel dropout, no lateral noise.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from opgrasp.errors import OpgraspError
from opgrasp.planner.cloud import as_generator

from .scene import compile_spec

DEG = math.pi / 180.0
OBJECT_GROUP = 1          # geom group of the object's ray-only mesh
TABLE_GROUP = 2           # geom group of the table plane


@dataclass(frozen=True)
class CameraConfig:
    """Pinhole depth camera and view layout (SI units: m, rad)."""

    width: int = 160                    # pixels; 3.4 mm per pixel at 0.5 m, about the paper's point density
    height: int = 120                   # pixels
    fovy: float = 45.0 * DEG            # rad, vertical field of view (MuJoCo's camera default)
    distance: float = 0.5               # m, camera centre to the object's bounding-box centre
    elevation: float = 30.0 * DEG       # rad above the horizontal plane through that centre
    azimuth: float = 0.0                # rad about +z from +x, of the first view
    depth_noise_sigma: float = 0.001    # m, Gaussian along each ray (RGB-D cameras: ~1 mm at 0.5 m)
    max_range: float = 3.0              # m, rays see nothing farther
    occlude_table: bool = True          # the table (top at z = 0) hides what is behind it

    def __post_init__(self):
        for name in ("width", "height"):
            value = getattr(self, name)
            if int(value) != value or value < 2:
                raise OpgraspError(f"camera {name} must be a whole number of pixels >= 2, got {value}")
        if not 0 < self.fovy < math.pi:
            raise OpgraspError(f"camera fovy must be in (0, 180) degrees, got {self.fovy / DEG:g}")
        if not self.distance > 0 or not self.max_range > self.distance:
            raise OpgraspError("camera distance must be > 0 m and below max_range; "
                               f"got distance {self.distance} m, max_range {self.max_range} m")
        if not -math.pi / 2 < self.elevation < math.pi / 2:
            raise OpgraspError(f"camera elevation must be in (-90, 90) degrees, got {self.elevation / DEG:g}")
        if not self.depth_noise_sigma >= 0:
            raise OpgraspError(f"depth noise must be >= 0 m, got {self.depth_noise_sigma}")


@dataclass(frozen=True)
class PartialCloud:
    """What the cameras saw of the object.

    points : (n, 3) float, m, object frame, noisy surface points
    viewpoints : (n, 3) float, m, object frame, the camera centre that saw each point
    view : (n,) int, index of that camera
    true_normals : (n, 3) float, unit, the surface normal MuJoCo reports at the noise-free hit
        (for evaluation only; a real camera gives none)
    cameras : (v, 3) float, m, camera centres; target : (3,) m, the point they look at
    ranges : (v, height, width) float, m, noisy range along each pixel's ray, NaN where the ray
        missed the object (or hit the table first)
    """

    points: np.ndarray
    viewpoints: np.ndarray
    view: np.ndarray
    true_normals: np.ndarray
    cameras: np.ndarray
    target: np.ndarray
    ranges: np.ndarray

    def __len__(self) -> int:
        return len(self.points)


def camera_positions(target, views: int, config: CameraConfig = CameraConfig()) -> np.ndarray:
    """(views, 3) camera centres on the circle of `config` around `target` (m, object frame)."""
    if int(views) != views or views < 1:
        raise OpgraspError(f"--views must be a whole number >= 1, got {views}")
    az = config.azimuth + 2.0 * math.pi * np.arange(int(views)) / int(views)
    el = config.elevation
    offset = np.column_stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.full(len(az), np.sin(el))])
    return np.asarray(target, dtype=float) + config.distance * offset


def pixel_rays(camera, target, config: CameraConfig = CameraConfig()) -> np.ndarray:
    """(height * width, 3) unit ray directions of a pinhole camera at `camera` looking at `target`.

    Row-major pixel order (row 0 at the top of the image); world up is +z (a camera looking
    straight down uses +y as its image up).
    """
    forward = np.asarray(target, dtype=float) - np.asarray(camera, dtype=float)
    forward /= np.linalg.norm(forward)
    up = np.array([0.0, 0.0, 1.0]) if abs(forward[2]) < 0.999 else np.array([0.0, 1.0, 0.0])
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)             # image rows grow downward
    focal = 0.5 * config.height / math.tan(0.5 * config.fovy)   # pixels
    u = (np.arange(config.width) + 0.5 - 0.5 * config.width) / focal
    v = (np.arange(config.height) + 0.5 - 0.5 * config.height) / focal
    uu, vv = np.meshgrid(u, v)                  # (height, width)
    rays = forward + uu.reshape(-1, 1) * right + vv.reshape(-1, 1) * down
    return rays / np.linalg.norm(rays, axis=1, keepdims=True)


def build_camera_scene(obj) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """Compile the ray-casting scene of `obj` (an ObjectModel): its mesh and the table plane."""
    mesh = obj.mesh
    spec = mujoco.MjSpec()
    spec.modelname = f"opgrasp_camera_{obj.name}"
    spec.add_mesh(name="object_mesh", uservert=np.asarray(mesh.vertices, dtype=float).ravel().tolist(),
                  userface=np.asarray(mesh.faces, dtype=np.int32).ravel().tolist(),
                  inertia=mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL)
    body = spec.worldbody.add_body(name="object")      # no joint: static, welded to the world
    g = body.add_geom(name="object_view", type=mujoco.mjtGeom.mjGEOM_MESH, meshname="object_mesh")
    g.group, g.contype, g.conaffinity, g.density = OBJECT_GROUP, 0, 0, 0.0
    g.rgba = [0.8, 0.5, 0.2, 1.0]
    # A slab, not a plane: MuJoCo's ray-plane test ignores rays from below the plane.
    table = spec.worldbody.add_geom(name="table", type=mujoco.mjtGeom.mjGEOM_BOX, size=[2.0, 2.0, 0.01],
                                    pos=[0.0, 0.0, -0.01])
    table.group, table.contype, table.conaffinity = TABLE_GROUP, 0, 0
    model = compile_spec(spec, f"the camera scene of {obj.name}", "check that the mesh has valid triangles")
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


def render_partial_cloud(obj, *, views: int = 1, config: CameraConfig = CameraConfig(), seed=0,
                         cameras=None) -> PartialCloud:
    """Depth images of `obj` from `views` cameras (or the given `cameras` centres) -> a PartialCloud.

    seed : int or numpy Generator for the depth noise; the same seed gives the same cloud.
    """
    rng = as_generator(seed)
    model, data = build_camera_scene(obj)
    target = np.asarray(obj.mesh.bounds, dtype=float).mean(axis=0)
    cams = camera_positions(target, views, config) if cameras is None else np.asarray(cameras, dtype=float).reshape(-1, 3)
    object_geom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "object_view")
    groups = np.zeros(6, dtype=np.uint8)
    groups[OBJECT_GROUP] = 1
    groups[TABLE_GROUP] = 1 if config.occlude_table else 0
    nray = config.width * config.height
    ranges = np.full((len(cams), config.height, config.width), np.nan)
    out_p, out_v, out_i, out_n = [], [], [], []
    for k, cam in enumerate(cams):             # one mj_multiRay call per view
        rays = pixel_rays(cam, target, config)
        geomid = np.full(nray, -1, dtype=np.int32)
        dist = np.full(nray, -1.0)
        normal = np.zeros(3 * nray)
        mujoco.mj_multiRay(model, data, np.ascontiguousarray(cam, dtype=float), rays.ravel(), groups, 1, -1,
                           geomid, dist, normal, nray, config.max_range)
        hit = (geomid == object_geom) & (dist >= 0)
        noisy = dist[hit] + rng.normal(scale=config.depth_noise_sigma, size=int(hit.sum())) \
            if config.depth_noise_sigma > 0 else dist[hit]
        ranges[k].reshape(-1)[hit] = noisy
        out_p.append(cam + noisy[:, None] * rays[hit])
        out_v.append(np.broadcast_to(cam, (int(hit.sum()), 3)))
        out_i.append(np.full(int(hit.sum()), k))
        out_n.append(normal.reshape(-1, 3)[hit])
    return PartialCloud(points=np.concatenate(out_p), viewpoints=np.concatenate(out_v).copy(),
                        view=np.concatenate(out_i), true_normals=np.concatenate(out_n), cameras=cams,
                        target=target, ranges=ranges)
