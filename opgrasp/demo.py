"""`opgrasp demo`: plan the builtin box, simulate its best grasps, write a small report with pictures.

The report shows the plate pairs coloured by outcome (matplotlib) and, rendered in MuJoCo, the
trial of the best-ranked grasp that lifted and of the best-ranked one that failed (if any).
"""
from __future__ import annotations

import sys
import warnings
from collections import Counter
from pathlib import Path

from opgrasp.errors import OpgraspError, OpgraspWarning


def pick_trials(trials: list[dict]) -> dict:
    """{"best": index of the best-ranked lifted trial (else the best-ranked one), "failed": the
    best-ranked trial that did not lift, or None}; trials are in rank order."""
    lifted = [t["index"] for t in trials if t["success"]]
    failed = [t["index"] for t in trials if not t["success"]]
    return {"best": lifted[0] if lifted else (trials[0]["index"] if trials else None),
            "failed": failed[0] if failed else None}


def render_trials(grasps_path: Path, out_dir: Path, picks: dict, protocol: str) -> dict:
    """GIFs of the picked trials, {kind: (file name, outcome)}; {} where no GL context opens (one line)."""
    from opgrasp.figures import render_grasp_file
    out = {}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", OpgraspWarning)
        for kind, index in picks.items():
            if index is None:
                continue
            path = out_dir / f"{grasps_path.name.split('.')[0]}-{kind}.gif"
            rendering = render_grasp_file(grasps_path, index, path, protocol=protocol)
            if rendering is None:
                break
            out[kind] = (path.name, index, rendering.result["outcome"])
    for w in caught[:1]:
        print(f"opgrasp: {w.message}", file=sys.stderr)
    return out


def run_demo(out_dir: Path, *, top: int = 20, workers: int = 1, seed: int = 0, protocol: str = "table",
             object_name: str = "box", gripper: str = "plate", render: bool = True) -> dict:
    """Plan + simulate + report; returns the results dict. Prints a short summary (CLI layer).

    render : also write GIFs of the best and of a failed trial (skipped in one line without GL).
    """
    from tqdm import tqdm

    from opgrasp.figures import plot_grasps
    from opgrasp.planner.pipeline import plan
    from opgrasp.results import simulate_file

    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise OpgraspError(f"{out_dir} exists and is not a folder; choose another -o")
    out_dir.mkdir(parents=True, exist_ok=True)
    job = plan(object_name, seed=seed, gripper=gripper, support_below=protocol == "table")   # the table rule (README)
    grasps_path = out_dir / f"{object_name}.grasps.json"
    job.write(grasps_path)
    s = job.stats
    print(f"planned {object_name}: {s['points']} points -> {s['voxels_occupied']} voxels -> "
          f"{s['voxels_pruned']} after pruning -> {s['candidates']} candidates "
          f"({s['seconds']['total'] * 1000:.0f} ms)")
    if len(job.grasps) == 0:
        raise OpgraspError(f"the planner found no candidate on {object_name} for the {job.gripper.name} gripper "
                           f"({job.gripper.max_opening * 1000:.0f} mm opening); try another --object, e.g. cylinder")
    k = min(top, len(job.grasps))
    results_path = out_dir / f"{object_name}.results.json"
    with tqdm(total=k, desc=f"simulating top {k} ({protocol})", unit="trial", leave=False, file=sys.stderr) as bar:
        results = simulate_file(grasps_path, protocol=protocol, top=k, workers=workers,
                                out_path=results_path, progress=bar.update)
    outcomes = [t["outcome"] for t in results["trials"]]
    picture = plot_grasps(_mesh(object_name), job.grasps.poses[:k], job.grasps.widths[:k],
                          job.gripper, out_dir / f"{object_name}.png", outcomes,
                          title=f"{object_name}: top {k} grasps, {protocol} protocol")
    counts = Counter(outcomes)
    clips = render_trials(grasps_path, out_dir, pick_trials(results["trials"]), protocol) if render else {}
    lines = [f"# opgrasp demo: {object_name}, {job.gripper.name} gripper", "",
             f"Planned with the paper's sampling ({s['points']} oriented points, normal noise up to 10 deg, "
             f"position noise up to 5 mm, seed {seed}) and simulated in MuJoCo ({protocol} protocol).", "",
             "| stage | count |", "|---|---|",
             f"| oriented points | {s['points']} |", f"| occupied 10 mm voxels | {s['voxels_occupied']} |",
             f"| voxels after opposing-voxel pruning | {s['voxels_pruned']} |",
             f"| candidate poses | {s['candidates']} |", "",
             f"**Lift success of the top {k}: {results['success_rate'] * 100:.0f} %** "
             f"({', '.join(f'{o} {c}' for o, c in sorted(counts.items()))}).", "",
             f"![grasps]({picture.name})", ""]
    for kind, caption in (("best", "The best-ranked grasp that lifted"), ("failed", "The best-ranked grasp that failed")):
        if kind in clips:
            name, index, outcome = clips[kind]
            lines += [f"{caption} (rank {index}, `{outcome}`), simulated and rendered in MuJoCo:", "",
                      f"![{kind} trial]({name})", ""]
    if render and not clips:
        lines += ["(No OpenGL context: the trials were not rendered.)", ""]
    lines += [f"Files: `{grasps_path.name}` (grasp file), `{results_path.name}` (results file).", "",
              "Next, your own object (a mesh in metres; `--scale 0.001` for millimetres): "
              "`opgrasp run --mesh PATH.stl -o PATH.grasps.json` plans, validates in MuJoCo and executes "
              "the grasps; `--mass KG`, `--friction MU` and `--grip-force N` tell it the object and the pads.", ""]
    (out_dir / "report.md").write_text("\n".join(lines))
    print(f"lift success of the top {k}: {results['success_rate'] * 100:.0f} % "
          f"({', '.join(f'{o} {c}' for o, c in sorted(counts.items()))})")
    shown = "".join(f", {out_dir / name}" for name, _, _ in clips.values())
    print(f"wrote {out_dir / 'report.md'}, {picture}{shown}")
    print("next: your own object with 'opgrasp run --mesh PATH.stl -o PATH.grasps.json' (metres; --scale 0.001 "
          "for millimetres)")
    return results


def _mesh(name):
    from opgrasp.planner.objects import load_builtin
    return load_builtin(name).mesh
