"""Input benchmark: normal estimation's accuracy (issue 5) and the inputs' speed (issue 12).

    python -m opgrasp.experiments.bench_normals [-o experiments/results/bench_normals.json] [--part accuracy|speed|all]

Speed (`--part speed`): a raw cloud of 1M points (the box's surface, 0.5 mm position noise) to
oriented normals, on every core and on one; and sampling 8,400 and 1M oriented points from a
~2M-face mesh (a fresh mesh per run: trimesh caches face areas). The current tree and the baseline
revision (`experiments/legacy.py`, default `legacy.PREVIOUS`: `--baseline REV`) run the same worker
in fresh interpreters, alternating rounds; min and median of wall and process CPU time over the
runs, with the load average; `same_normals` compares the two sides' normals. The JSON keeps the other part's rows.

Accuracy:
For the builtin box, cylinder and sphere, sampled at the paper's point counts without and with
2.5 mm position noise (the paper's sigma), for several k: the error angle between each estimated
normal and its sample's true face normal (degrees, at the report edge), over all points and over
points at least 1 cm from a sharp edge; the share of normals oriented inward (sign wrong); the time.
Rows `everyday:mug / bowl / banana` show where the centroid orientation fails (hollow and concave
shapes: inner walls come out inward; thin walls also mix both faces at small k).
The paper's own normal noise (5 deg sigma per tangent axis) gives a mean error of about 6.3 deg,
listed as the reference.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from opgrasp.machine import machine_info
from opgrasp.planner.cloud import sample_cloud
from opgrasp.planner.config import SamplingConfig
from opgrasp.planner.grasps import write_json_atomic
from opgrasp.planner.normals import NormalConfig, estimate_normals
from opgrasp.planner.objects import load_builtin

OBJECTS = ("box", "cylinder", "sphere")
NON_CONVEX = ("mug", "bowl", "banana")   # everyday set: where the centroid rule is known to fail
NOISES = (0.0, 0.0025)      # m, position noise sigma per axis
KS = (8, 16, 32, 64, 128)
SHARP = math.radians(30.0)  # a mesh edge whose faces meet at more than this is sharp
EDGE_BAND = 0.01            # m


def sharp_edge_distance(mesh, points: np.ndarray) -> np.ndarray:
    """(n,) m, each point's distance to the nearest sharp mesh edge (inf when there is none)."""
    edges = mesh.face_adjacency_edges[mesh.face_adjacency_angles > SHARP]
    if len(edges) == 0:
        return np.full(len(points), np.inf)
    a, b = mesh.vertices[edges[:, 0]], mesh.vertices[edges[:, 1]]
    ab = b - a
    out = np.full(len(points), np.inf)
    for start in range(0, len(points), 2048):       # blocks of points x all edges
        p = points[start:start + 2048, None, :]
        t = np.clip(np.einsum("nej,ej->ne", p - a, ab) / np.einsum("ej,ej->e", ab, ab), 0, 1)
        d = np.linalg.norm(p - (a + t[..., None] * ab), axis=2)
        out[start:start + 2048] = d.min(axis=1)
    return out


def _stats(angle_deg: np.ndarray) -> dict:
    if len(angle_deg) == 0:
        return {}
    return {"mean_deg": round(float(angle_deg.mean()), 3),
            "median_deg": round(float(np.median(angle_deg)), 3),
            "p90_deg": round(float(np.percentile(angle_deg, 90)), 3),
            "p95_deg": round(float(np.percentile(angle_deg, 95)), 3),
            "share_over_10deg": round(float(np.mean(angle_deg > 10)), 4)}


def bench(seed: int = 0) -> dict:
    rows = []
    for name in OBJECTS:
        obj = load_builtin(name)
        for noise in NOISES:
            sampling = SamplingConfig(points_count=obj.points_count or 8400, normal_noise_sigma=0.0,
                                      position_noise_sigma=noise)
            cloud = sample_cloud(obj.mesh, sampling, seed=seed)
            # The band is measured on the noise-free positions of the same samples.
            clean = sample_cloud(obj.mesh, SamplingConfig(points_count=sampling.points_count,
                                                          normal_noise_sigma=0.0, position_noise_sigma=0.0),
                                 seed=seed)
            interior = sharp_edge_distance(obj.mesh, clean.points) >= EDGE_BAND
            for k in KS:
                t = time.perf_counter()
                est = estimate_normals(cloud.points, config=NormalConfig(k=k))
                seconds = time.perf_counter() - t
                cos = np.einsum("ij,ij->i", est.normals, cloud.normals)
                line = np.degrees(np.arccos(np.clip(np.abs(cos), 0, 1)))   # PCA error, sign apart
                full = np.degrees(np.arccos(np.clip(cos, -1, 1)))          # with orientation
                rows.append({"object": name, "points": len(cloud), "position_noise_m": noise, "k": k,
                             "all": _stats(full), "interior": _stats(full[interior]),
                             "interior_share": round(float(interior.mean()), 4),
                             "unsigned_all_median_deg": round(float(np.median(line)), 3),
                             "inward_share": round(float(np.mean(cos < 0)), 5),
                             "seconds": round(seconds, 4)})
    for name in NON_CONVEX:
        from opgrasp.planner.everyday import load_everyday
        mesh = load_everyday(name).mesh
        for noise in NOISES:
            cloud = sample_cloud(mesh, SamplingConfig(points_count=8400, normal_noise_sigma=0.0,
                                                      position_noise_sigma=noise), seed=seed)
            for k in (16, 64):
                est = estimate_normals(cloud.points, config=NormalConfig(k=k))
                cos = np.einsum("ij,ij->i", est.normals, cloud.normals)
                line = np.degrees(np.arccos(np.clip(np.abs(cos), 0, 1)))
                rows.append({"object": f"everyday:{name}", "points": len(cloud), "position_noise_m": noise,
                             "k": k, "all": _stats(np.degrees(np.arccos(np.clip(cos, -1, 1)))),
                             "interior": {}, "unsigned_all_median_deg": round(float(np.median(line)), 3),
                             "inward_share": round(float(np.mean(cos < 0)), 5)})
    ref = np.random.default_rng(0).normal(scale=math.radians(5.0), size=(200_000, 2))
    paper_mean = float(np.degrees(np.arctan(np.linalg.norm(ref, axis=1))).mean())
    return {"format": "opgrasp.bench_normals/1", "units": "deg (angles), m (noise), s",
            "method": "local PCA over k nearest neighbours (cKDTree), outward by centroid prior + neighbour vote",
            "normal_config": {"ambiguous_cos": NormalConfig().ambiguous_cos,
                              "propagation_rounds": NormalConfig().propagation_rounds},
            "edge_band_m": EDGE_BAND, "sharp_edge_deg": math.degrees(SHARP), "seed": seed,
            "paper_normal_noise_mean_error_deg": round(paper_mean, 3),
            "rows": rows, "machine": machine_info()}


def _big_mesh():
    """~2M faces (1,966,080): an icosphere of 8 subdivisions and two of 7, side by side."""
    import trimesh
    parts = [trimesh.creation.icosphere(subdivisions=8, radius=0.05)]
    parts += [trimesh.creation.icosphere(subdivisions=7, radius=0.03).apply_translation([dx, 0, 0]) for dx in (0.1, -0.1)]
    return trimesh.util.concatenate(parts)


def speed_worker(args: dict) -> dict:
    """Times with whichever `opgrasp` this interpreter imports (current or legacy)."""
    import inspect

    import trimesh

    from opgrasp.planner import normals as normals_module
    from opgrasp.planner.cloud import sample_cloud
    from opgrasp.planner.config import SamplingConfig
    from opgrasp.planner.normals import estimate_normals
    from opgrasp.planner.objects import load_builtin
    out = {"opgrasp_file": __import__("opgrasp").__file__}
    raw = sample_cloud(load_builtin("box").mesh, SamplingConfig(points_count=args["points"], normal_noise_sigma=0.0,
                                                                position_noise_sigma=0.0005), seed=0)
    kinds = {"all_cores": {}}
    if "workers" in inspect.signature(estimate_normals).parameters:     # the baseline has neither
        kinds = {"all_cores": {"progress": False}, "one_core": {"workers": 1, "progress": False}}
    for kind, kw in kinds.items():
        times, cpu = [], []
        for _ in range(args["repeat"]):
            t, c = time.perf_counter(), time.process_time()
            est = estimate_normals(raw.points, **kw)
            times.append(time.perf_counter() - t)
            cpu.append(time.process_time() - c)
        cos = np.einsum("ij,ij->i", est.normals, raw.normals)
        out[f"normals_{kind}"] = {"times_s": times, "cpu_s": cpu,
                                  "median_error_deg": float(np.degrees(np.median(np.arccos(np.clip(cos, -1, 1))))),
                                  "inward_share": float(np.mean(cos < 0)),
                                  "digest": float(np.abs(est.normals).sum())}
    mesh = _big_mesh()
    out["mesh_faces"] = len(mesh.faces)
    for count in args["samples"]:
        times = []
        for _ in range(args["repeat"]):
            fresh = trimesh.Trimesh(mesh.vertices.copy(), mesh.faces.copy(), process=False)
            t = time.perf_counter()
            cloud = sample_cloud(fresh, SamplingConfig(points_count=count), seed=0)
            times.append(time.perf_counter() - t)
        out[f"sample_{count}"] = {"times_s": times, "digest": float(np.abs(cloud.points).sum() + np.abs(cloud.normals).sum())}
    out["kernel"] = hasattr(normals_module, "_pca_kernel")
    return out


def open3d_speed(points: int = 1_000_000, repeat: int = 2, k: int = 16) -> dict:
    """open3d's kNN normal estimation on the same raw cloud, against ours without orientation
    (open3d's estimate_normals orients nothing by default); in this interpreter, if open3d imports."""
    try:
        import open3d as o3d
    except Exception as exc:          # not a dependency: measured only where it is installed
        return {"available": False, "why": f"{type(exc).__name__}: {exc}"}
    from opgrasp.planner.cloud import sample_cloud
    from opgrasp.planner.config import SamplingConfig
    from opgrasp.planner.normals import neighbours, pca_normals
    from opgrasp.planner.objects import load_builtin
    raw = sample_cloud(load_builtin("box").mesh, SamplingConfig(points_count=points, normal_noise_sigma=0.0,
                                                                position_noise_sigma=0.0005), seed=0)
    out = {"available": True, "version": o3d.__version__, "k": k, "points": points}
    times = {"open3d": [], "opgrasp_unoriented": []}
    for _ in range(repeat):
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(raw.points))
        t = time.perf_counter()
        pcd.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(knn=k))
        times["open3d"].append(time.perf_counter() - t)
        t = time.perf_counter()
        normals, _ = pca_normals(raw.points, neighbours(raw.points, k, progress=False))
        times["opgrasp_unoriented"].append(time.perf_counter() - t)
    theirs = np.asarray(pcd.normals)
    out["times_s"] = times
    out["median_angle_between_deg"] = float(np.degrees(np.median(np.arccos(np.clip(
        np.abs(np.einsum("ij,ij->i", theirs, normals)), 0, 1)))))
    return out


def speed(repeat: int = 3, rounds: int = 2, points: int = 1_000_000, samples=(8400, 1_000_000),
          baseline: str | None = None) -> dict:
    from opgrasp.experiments.legacy import (PREVIOUS, current_package, git_revision, legacy_package, run_worker,
                                            summary)
    baseline = baseline or PREVIOUS
    sides = {"current": current_package(), "baseline": legacy_package(baseline)}
    args = {"repeat": max(1, repeat // rounds), "points": points, "samples": list(samples)}
    load = [os.getloadavg()]
    pooled = {side: [] for side in sides}
    for _ in range(rounds):
        for side, package in sides.items():
            pooled[side].append(run_worker(Path(__file__), args, package))
        load.append(os.getloadavg())
    out = {"revisions": {"current": git_revision("HEAD"), "baseline": git_revision(baseline)},
           "raw_points": points, "cpu_count": os.cpu_count(), "loadavg_1_5_15": [list(x) for x in load]}
    for side, rounds_ in pooled.items():
        row = {"opgrasp_file": rounds_[0]["opgrasp_file"], "mesh_faces": rounds_[0]["mesh_faces"]}
        for key in rounds_[0]:
            if key.startswith(("normals_", "sample_")):
                row[key] = {**summary([t for r in rounds_ for t in r[key]["times_s"]]),
                            **({"cpu": summary([t for r in rounds_ for t in r[key]["cpu_s"]])} if "cpu_s" in rounds_[0][key] else {}),
                            **{k: v for k, v in rounds_[0][key].items() if k not in ("times_s", "cpu_s")}}
        out[side] = row
    out["same_samples"] = {k: out["current"][k]["digest"] == out["baseline"][k]["digest"]
                           for k in out["current"] if k.startswith("sample_")}
    out["same_normals"] = {k: out["current"][k].get("digest") == out["baseline"][k].get("digest")
                           for k in out["current"] if k.startswith("normals_") and k in out["baseline"]}
    out["goals"] = {"normals_1M_s": 2.0, "sample_2M_faces_s": 2.0}
    out["goals_met"] = {"normals_1M_all_cores": out["current"]["normals_all_cores"]["min_s"] <= 2.0,
                        **{f"sample_{c}": out["current"][f"sample_{c}"]["min_s"] <= 2.0 for c in samples}}
    return out


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--worker"]:
        print(json.dumps(speed_worker(json.loads(argv[1]))))
        return 0
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", type=Path,
                    default=Path(__file__).resolve().parent / "results" / "bench_normals.json")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--part", choices=("accuracy", "speed", "all"), default="all")
    ap.add_argument("--repeat", type=int, default=4, help="speed: runs per case and side, over all rounds")
    ap.add_argument("--open3d", action="store_true", help="only the open3d comparison (needs open3d importable)")
    ap.add_argument("--baseline", default=None, help="speed: git revision to compare with (default: legacy.PREVIOUS)")
    args = ap.parse_args(argv)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    result = json.loads(args.output.read_text()) if args.output.is_file() else {}
    if args.open3d:
        result["open3d"] = {**open3d_speed(), "loadavg_1_5_15": list(os.getloadavg()), "cpu_count": os.cpu_count()}
        write_json_atomic(args.output, result)
        print(result["open3d"])
        return 0
    if args.part in ("accuracy", "all"):
        result.update(bench(args.seed))
    if args.part in ("speed", "all"):
        result["speed"] = speed(args.repeat, baseline=args.baseline)
        result["machine"] = machine_info()
    write_json_atomic(args.output, result)
    if args.part in ("accuracy", "all"):
        _print_accuracy(result)
    if "speed" in result:
        sp = result["speed"]
        for side in ("current", "baseline"):
            print(side, ", ".join(f"{k}: min {v['min_s']:.3f} s median {v['median_s']:.3f} s"
                                  for k, v in sp[side].items() if isinstance(v, dict)))
        print("load", sp["loadavg_1_5_15"], "same samples", sp["same_samples"], "same normals", sp.get("same_normals"),
              "goals met", sp.get("goals_met"))
    return 0


def _print_accuracy(result: dict) -> None:
    for r in result["rows"]:
        print(f"{r['object']:17s} noise {r['position_noise_m'] * 1000:3.1f} mm  k {r['k']:2d}  "
              f"median {r['all']['median_deg']:6.2f}  p95 {r['all']['p95_deg']:6.2f}  "
              f"interior median {r['interior'].get('median_deg', float('nan')):6.2f} "
              f"p95 {r['interior'].get('p95_deg', float('nan')):6.2f}  inward {r['inward_share']:.4f}  "
              f"unsigned median {r['unsigned_all_median_deg']:6.2f}  {r.get('seconds', 0) * 1000:6.1f} ms")
    print(f"reference: the paper's 5 deg normal noise has mean error {result['paper_normal_noise_mean_error_deg']} deg")


if __name__ == "__main__":
    raise SystemExit(main())
