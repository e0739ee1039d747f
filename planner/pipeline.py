"""The whole planner (paper section 3): oriented points -> ranked plate-grasp candidates."""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

from pathlib import Path

import numpy as np

from opgrasp.errors import OpgraspError
from opgrasp.planner.cloud import OrientedCloud, reuse_freed_memory
from opgrasp.planner.config import PlannerConfig, config_to_dict
from opgrasp.planner.grasps import GraspSet
from opgrasp.planner.gripper import Gripper
from opgrasp.planner.hough import LABEL_NAMES, HoughResult, classify_shapes
from opgrasp.planner.objects import MAX_EXTENT_M, MIN_EXTENT_M
from opgrasp.planner.opposing import Opposing, find_opposing
from opgrasp.planner.accept import hold_filter
from opgrasp.planner.rank import estimated_mass, hold_margin, score_grasps
from opgrasp.planner.contact import contact_grid
from opgrasp.planner.search import REASONS, Candidates, raise_for_tilt, search_candidates
from opgrasp.planner.voxels import VoxelGrid, thin_per_voxel, voxelize

MIN_POINTS = 10


@dataclass(frozen=True)
class PlanResult:
    """Everything one planning run produced; `grasps` sorted best first."""

    grasps: GraspSet
    cloud: OrientedCloud
    hough: HoughResult
    voxels: VoxelGrid
    opposing: Opposing
    candidates: Candidates
    stats: dict = field(default_factory=dict)
    index: np.ndarray | None = None   # (k,) each grasp's row in `candidates`
    hold: np.ndarray | None = None    # (k,) each grasp's hold margin (rank.hold_margin); None without a mass


def plan_cloud(cloud: OrientedCloud, gripper: Gripper = Gripper(), config: PlannerConfig = PlannerConfig(), *,
               center_of_mass=None, from_pose=None, keep_rejected: bool = False, mass: float | None = None) -> PlanResult:
    """Run Hough labels, voxels, pruning, search and ranking on oriented points.

    center_of_mass : (3,) m, object frame; the cloud's centroid when not given
    from_pose : (4, 4) current hand pose in the object frame, for the reach term of the ranking
    keep_rejected : also return the rejected poses (accepted = False, with their reason)
    mass : kg, for the torque-aware ranking and the hold test; when not given, `config.density` x
        the cloud's hull volume ranks, and the hold test (`min_hold_margin`) is skipped (as it is
        without `config.support_plane`)
    """
    if len(cloud) < MIN_POINTS:
        raise OpgraspError(f"the cloud has {len(cloud)} points; the planner needs at least {MIN_POINTS}")
    extent = float(_extents(cloud.points).max())
    if not extent >= MIN_EXTENT_M:   # all points (nearly) identical; also catches NaN
        raise OpgraspError(f"the cloud spans {extent * 1000:.3g} mm: its points are (nearly) identical or not "
                           "finite; give points sampled over the object's surface, in metres")
    if extent > MAX_EXTENT_M:
        raise OpgraspError(f"the cloud is {extent:g} m across, which looks like millimetres; "
                           "scale the points to metres (or use --scale with --mesh)")
    reuse_freed_memory(len(cloud))   # large clouds: big temporaries reuse the heap (cloud.py, issue 12)
    seconds = {}
    t0 = time.perf_counter()
    hough = classify_shapes(cloud.points, cloud.normals, config)
    t1 = time.perf_counter()
    voxels = voxelize(cloud.points, cloud.normals, hough.labels, hough.cluster, hough.cluster_axes,
                      hough.centroid, config)
    t2 = time.perf_counter()
    opposing = find_opposing(voxels, gripper, config)
    t3 = time.perf_counter()
    keep = thin_per_voxel(cloud.points, hough.centroid, config.voxel_size, config.contact_max_points_per_voxel)
    # nothing thinned (the paper's density): the cloud itself, not a copy of it (0.2 ms at 8,400 points)
    pts, nrm = (cloud.points, cloud.normals) if len(keep) == len(cloud) else (cloud.points[keep], cloud.normals[keep])
    grid = contact_grid(pts, nrm, gripper, config)
    cands = search_candidates(voxels, opposing, pts, nrm, hough.frame, gripper, config, tree=grid)
    t4 = time.perf_counter()
    com = hough.centroid if center_of_mass is None else np.asarray(center_of_mass, dtype=float)
    # The hold test needs what its threshold was measured with (config.py): the object's own mass
    # (a cloud's default-density estimate, e.g. a camera's partial view of the 0.29 kg box, reads
    # 1.5 kg) and a support plane (gravity's lever as the object is lifted; without one the margin
    # takes the worst direction's lever). Otherwise the margin only ranks.
    weighed = mass is not None and config.support_plane is not None and config.min_hold_margin is not None
    if mass is None and config.rank_torque:
        mass = estimated_mass(cloud.points, config)
    radius = _torque_radius(cands, pts, nrm, gripper, config) if mass is not None and config.hold_curvature else None
    # The margins and scores of rejected poses are never read unless they are kept (`keep_rejected`):
    # computed for the accepted ones only (a search rejects most of its ~2,600 box poses). Every
    # step below reads them only where a pose is accepted, and acceptance only shrinks.
    need = slice(None) if keep_rejected else np.flatnonzero(cands.accepted)
    hold = None if mass is None else _on(len(cands.poses), need, lambda i: hold_margin(
        cands.poses[i], cands.areas[i], com, mass, gripper, config, cands.backoff[i],
        None if radius is None else radius[i]))
    raised = 0
    if config.support_tilt is not None and config.support_plane is not None:
        cands, hold, raised = _raise(cands, hold, pts, nrm, grid, voxels.occupied_centers, com, mass, gripper, config,
                                     weighed)
    if weighed:
        cands = hold_filter(cands, hold, config)
    select = np.ones(len(cands.poses), bool) if keep_rejected else cands.accepted
    scores = _on(len(cands.poses), slice(None) if keep_rejected else np.flatnonzero(select), lambda i: score_grasps(
        cands.poses[i], cands.areas[i], com, gripper, config, from_pose, mass=mass, backoff=cands.backoff[i],
        hold=None if hold is None else hold[i]))
    # Best first: accepted before rejected, then (`rank_fallback_last`, issue 9) the strict tests'
    # grasps before those only the coverage additions accept, then by score; stable so ties keep
    # search order.
    order = np.flatnonzero(select)
    late = cands.fallback[order] & config.rank_fallback_last
    order = order[np.lexsort((-scores[order], late, ~cands.accepted[order]))]
    grasps = GraspSet(poses=cands.poses[order], widths=cands.widths[order], contact_areas=cands.areas[order],
                      scores=scores[order], shapes=np.array(LABEL_NAMES, dtype=object)[voxels.labels[cands.voxel[order]]],
                      accepted=cands.accepted[order],
                      reasons=np.array(REASONS, dtype=object)[cands.reason[order]], openings=cands.openings[order])
    t5 = time.perf_counter()
    seconds.update(hough=t1 - t0, voxels=t2 - t1, pruning=t3 - t2, search=t4 - t3, rank=t5 - t4, total=t5 - t0)
    accepted = cands.accepted
    stats = {
        "points": len(cloud),
        "voxels_occupied": len(voxels.occupied_centers),
        "voxels": len(voxels),
        "voxels_pruned": int(opposing.keep.sum()),
        "poses_searched": len(accepted),
        "candidates": int(accepted.sum()),
        "candidate_voxels": int(len(np.unique(cands.voxel[accepted]))),
        "candidates_backed_off": int((accepted & (cands.backoff > 0)).sum()),   # the rest: the paper's own poses
        "rejected": {name: int((cands.reason == i).sum()) for i, name in enumerate(REASONS)
                     if name and (name != "hold" or config.min_hold_margin is not None)},   # the paper's stats as before
        "labels": {name: int((hough.labels == i).sum()) for i, name in enumerate(LABEL_NAMES)},
        "seconds": {k: round(v, 6) for k, v in seconds.items()},
    }
    if config.opposing_fallback_angle is not None or (config.offer_criterion and config.offer_tolerance is not None):
        stats["candidates_fallback"] = int(cands.fallback.sum())   # issue 9: coverage additions and hold-test keeps
    if config.pregrasp_margin is not None:     # issue 9: accepted only at the pre-grasp opening
        stats["candidates_pregrasp"] = int((accepted & (cands.openings < gripper.max_opening)).sum())
    if config.support_tilt is not None and config.support_plane is not None:   # issue 9: raised for the hand's tilt
        stats["candidates_raised"] = raised
    if weighed:     # issue 9: kept below the hold margin so the object keeps grasps
        stats["candidates_hold_kept"] = int((cands.accepted & (hold < config.min_hold_margin)).sum())
    return PlanResult(grasps=grasps, cloud=cloud, hough=hough, voxels=voxels, opposing=opposing,
                      candidates=cands, stats=stats, index=order, hold=None if hold is None else hold[order])


def _raise(cands: Candidates, hold, points, normals, grid, obstacles, com, mass, gripper: Gripper,
           config: PlannerConfig, weighed: bool):
    """`search.raise_for_tilt`, keeping a raise only where it costs no hold: under the hold test a
    raised pose must still pass it, or (one that failed it) hold no less than before. Returns the
    candidates, their hold margins (None without a mass) and how many poses were raised."""
    up = raise_for_tilt(cands, points, normals, grid, obstacles, gripper, config)
    moved = np.flatnonzero(up.backoff != cands.backoff)
    if hold is not None and len(moved):
        part = Candidates(**{f.name: getattr(up, f.name)[moved] for f in dataclasses.fields(Candidates)})
        radius = _torque_radius(part, points, normals, gripper, config) if config.hold_curvature else None
        new = hold_margin(part.poses, part.areas, com, mass, gripper, config, part.backoff, radius)
        keep = new >= (np.minimum(hold[moved], config.min_hold_margin) if weighed else -np.inf)
        back = moved[~keep]
        poses, areas, backoff = up.poses.copy(), up.areas.copy(), up.backoff.copy()
        poses[back], areas[back], backoff[back] = cands.poses[back], cands.areas[back], cands.backoff[back]
        up = dataclasses.replace(up, poses=poses, areas=areas, backoff=backoff)
        hold = hold.copy()
        hold[moved[keep]] = new[keep]
        moved = moved[keep]
    return up, hold, len(moved)


def _on(n: int, index, compute) -> np.ndarray:
    """(n,) values of a per-pose computation `compute(index)` at `index` (a slice: all), NaN
    elsewhere: each pose's value depends on that pose alone, so a part gives the same values."""
    if isinstance(index, slice):
        return compute(index)
    out = np.full(n, np.nan)
    out[index] = compute(index)
    return out


def _torque_radius(cands: Candidates, points, normals, gripper: Gripper, config: PlannerConfig) -> np.ndarray:
    """(k,) the hold margin's torque radius: the curvature-aware patch (planner/patch.py) for the
    accepted poses (the only ones the margin is used for: hundreds, not the whole search), the
    area model's sqrt(area / pi) for the rest."""
    from opgrasp.planner.patch import pad_shapes, torque_radius
    radius = np.sqrt(cands.areas.min(axis=1) / np.pi)
    idx = np.flatnonzero(cands.accepted)
    if len(idx):
        shapes = pad_shapes(cands.poses[idx], cands.widths[idx], points, normals, gripper, config)
        radius[idx] = torque_radius(shapes["curvature"], shapes["extent"], cands.areas[idx], config)
    return radius


@dataclass(frozen=True)
class Plan:
    """A planning job's result with what produced it; `to_dict()` is the grasp file's content."""

    result: PlanResult
    object_info: dict
    gripper: Gripper
    config: PlannerConfig
    sampling: dict | None
    seed: int

    @property
    def grasps(self) -> GraspSet:
        return self.result.grasps

    @property
    def stats(self) -> dict:
        return self.result.stats

    def to_dict(self) -> dict:
        """The grasp file's content: no timings (they stay in `stats`), so the bytes depend on inputs and seed."""
        from opgrasp.planner.grasps import grasp_file_dict
        planner = {"seed": self.seed, **config_to_dict(self.config)}
        if self.sampling is not None:
            planner["sampling"] = self.sampling
        return grasp_file_dict(self.grasps, self.object_info, self.gripper.to_dict(), planner, self.stats,
                               self.config.support_plane)

    def write(self, path) -> dict:
        from opgrasp.planner.grasps import write_json_atomic
        data = self.to_dict()
        write_json_atomic(path, data)
        return data


def plan(object=None, *, mesh=None, points=None, raw=None, cloud: OrientedCloud | None = None,
         scale: float | None = None, gripper: Gripper | str = "plate",
         config: PlannerConfig = PlannerConfig(), sampling=None, seed: int = 0,
         from_pose=None, keep_rejected: bool = False, support_below: bool = False,
         normal_k: int | None = None, viewpoint=None, object_info: dict | None = None,
         cloud_info: dict | None = None) -> Plan:
    """Plan plate grasps for one object: the one planning function every command uses.

    Exactly one input:
      object : a builtin or everyday-set name, `builtin:NAME`, `everyday:NAME`, or an ObjectModel
      mesh : a mesh file path (metres, or times `scale`)
      points : an oriented-points file (.npy/.npz N x 6, PLY with normals)
      raw : a raw cloud file without normals; normals are estimated (`normal_k`, `viewpoint`)
      cloud : an OrientedCloud already in memory (e.g. seen by cameras); `object_info` names the
        true object and `cloud_info` how the cloud was made (both go into the grasp file)
    `sampling` (SamplingConfig) applies to objects and meshes; by default the paper's noise and
    the object's paper point count. `seed` drives the sampling and the LMedS subsets.
    `support_below`: the object stands on the plane z = (lowest point) with normal +z (a table);
    an explicit `config.support_plane` wins. The grasp file records the support either way.
    """
    import dataclasses

    from opgrasp.planner.cloud import load_points, sample_cloud
    from opgrasp.planner.config import SamplingConfig
    from opgrasp.planner.gripper import load_gripper
    from opgrasp.planner.objects import load_mesh, resolve_object

    given = [v is not None for v in (object, mesh, points, raw, cloud)]
    if sum(given) != 1:
        raise OpgraspError("give exactly one input: --object NAME, --mesh PATH, --points PATH or --cloud PATH")
    if isinstance(gripper, str):
        gripper = load_gripper(gripper)
    if config.seed != seed:            # the replace validates every field again (75 us)
        config = dataclasses.replace(config, seed=seed)
    sampling_info = cloud_info
    com = None
    mass = None
    model = None
    if object is not None or mesh is not None:
        model = resolve_object(object) if object is not None else load_mesh(mesh, scale=scale)
        if sampling is None:
            sampling = SamplingConfig(points_count=model.points_count or SamplingConfig().points_count)
        cloud = sample_cloud(model.mesh, sampling, seed=seed)
        com = model.center_of_mass
        mass = model.mass
        object_info = model.to_dict()
        sampling_info = config_to_dict(sampling)
    elif points is not None:
        cloud = _read(load_points, points)
        object_info = {"name": str(points), "source": f"points:{points}", "frame": "object"}
        sampling_info = {"source": "points", "file": str(points)}
    elif raw is not None:
        from opgrasp.planner.normals import NormalConfig, estimate_normals, load_raw_cloud
        normals = NormalConfig() if normal_k is None else NormalConfig(k=int(normal_k))
        cloud = estimate_normals(_read(load_raw_cloud, raw, scale=scale), k=normals.k, viewpoint=viewpoint,
                                 config=normals)
        object_info = {"name": Path(str(raw)).stem, "source": f"cloud:{raw}", "frame": "object"}
        sampling_info = {"source": "raw cloud", "file": str(raw), "scale": scale,
                         "viewpoint": None if viewpoint is None else [float(v) for v in viewpoint],
                         "normals": config_to_dict(normals)}
    elif object_info is None:
        object_info = {"name": "cloud", "source": "cloud", "frame": "object"}
    if support_below and config.support_plane is None:
        # The model's own base when there is one; for measured points a low percentile, since the
        # lowest noisy point lies several sigma below the real support.
        base = float(model.mesh.bounds[0, 2]) if model is not None else float(np.percentile(cloud.points[:, 2], 0.5))
        config = dataclasses.replace(config, support_plane=(0.0, 0.0, 1.0, base))
    result = plan_cloud(cloud, gripper, config, center_of_mass=com, from_pose=from_pose,
                        keep_rejected=keep_rejected, mass=mass)
    if len(result.grasps) == 0:
        # Nothing to grasp: say so when the object cannot fit the hand. The true mesh's oriented
        # box where there is one (the noisy cloud reads several mm thicker, refusing a 91 mm
        # object for a 100 mm hand); else the cloud's extents.
        thickness = (model.mesh.bounding_box_oriented.primitive.extents if model is not None
                     else _extents(cloud.points))
        check_fits(thickness, gripper)
    return Plan(result=result, object_info=object_info, gripper=gripper, config=config,
                sampling=sampling_info, seed=seed)


def _read(loader, path, **kw):
    """A points file through its loader; a file numpy or trimesh cannot read is one OpgraspError."""
    try:
        return loader(path, **kw)
    except OpgraspError:
        raise
    except (ValueError, TypeError, OSError, KeyError, IndexError) as exc:
        raise OpgraspError(f"cannot read points from {path} ({type(exc).__name__}: {exc}); give a float "
                           "N x 6 (oriented) or N x 3 (raw) array, a PLY or an ASCII PCD/xyz file")


def _extents(points: np.ndarray) -> np.ndarray:
    """(3,) m, `np.ptp(points, axis=0)` column by column (~20x faster on a million rows of three)."""
    return np.array([np.ptp(points[:, i]) for i in range(points.shape[1])])


def check_fits(extents, gripper: Gripper) -> None:
    """Refuse an object with no opposing pair that is wider than the hand's opening every way."""
    if float(np.min(extents)) > gripper.max_opening:
        raise OpgraspError(f"the object is at least {np.min(extents) * 1000:.0f} mm thick in every direction, "
                           f"more than the hand's {gripper.max_opening * 1000:.0f} mm opening; "
                           "use a larger gripper (--gripper) or check the mesh scale (--scale)")
