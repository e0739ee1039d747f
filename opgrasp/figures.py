"""Figures (matplotlib, headless Agg): labelled points, Hough space, plate pairs by outcome, success vs area."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

LABEL_COLOURS = {0: "tab:blue", 1: "tab:orange", 2: "tab:green"}
LABEL_NAMES = ("plane", "cylinder", "other")
OUTCOME_COLOURS = {"lifted": "tab:green", "slipped": "tab:orange", "dropped": "tab:red",
                   "missed": "tab:gray", "collision": "tab:purple", "unstable": "black", None: "tab:blue"}


def _equal_axes(ax, points):
    centre = (points.max(axis=0) + points.min(axis=0)) / 2
    half = (points.max(axis=0) - points.min(axis=0)).max() / 2 + 1e-3
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")


def _save(fig, path) -> Path:
    path = Path(path)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_labels(points, labels, path, title="") -> Path:
    """Oriented points coloured by shape label."""
    fig = plt.figure(figsize=(5, 5))
    ax = fig.add_subplot(projection="3d")
    for lab, colour in LABEL_COLOURS.items():
        sel = labels == lab
        if sel.any():
            ax.scatter(*points[sel].T, s=1, c=colour, label=f"{LABEL_NAMES[lab]} ({sel.sum()})")
    _equal_axes(ax, points)
    ax.legend(loc="upper left", markerscale=6, fontsize=8)
    ax.set_title(title)
    return _save(fig, path)


def plot_hough(normals, points, labels, hough, path, title="") -> Path:
    """Hough space (theta, phi, rho) of every point in the cloud's Hough frame, coloured by label."""
    from opgrasp.planner.hough import hough_coordinates
    theta, phi = hough_coordinates(normals, hough.frame)
    rho = np.einsum("ij,ij->i", points - hough.centroid, normals)
    fig = plt.figure(figsize=(9, 4))
    ax = fig.add_subplot(1, 2, 1)
    for lab, colour in LABEL_COLOURS.items():
        sel = labels == lab
        if sel.any():
            ax.scatter(np.degrees(phi[sel]), np.degrees(theta[sel]), s=1, c=colour, label=LABEL_NAMES[lab])
    ax.set_xlabel("phi [deg]")
    ax.set_ylabel("theta [deg]")
    ax.set_xlim(-180, 180)
    ax.set_ylim(180, 0)
    ax.legend(markerscale=6, fontsize=8)
    ax3 = fig.add_subplot(1, 2, 2, projection="3d")
    for lab, colour in LABEL_COLOURS.items():
        sel = labels == lab
        if sel.any():
            ax3.scatter(np.degrees(phi[sel]), np.degrees(theta[sel]), rho[sel] * 1000, s=1, c=colour)
    ax3.set_xlabel("phi [deg]")
    ax3.set_ylabel("theta [deg]")
    ax3.set_zlabel("rho [mm]")
    fig.suptitle(title)
    return _save(fig, path)


def pad_corners(pose, width, gripper) -> np.ndarray:
    """(2, 4, 3) corners of both pads' contact faces in the object frame."""
    w, l = gripper.finger_width / 2, gripper.finger_length / 2
    out = []
    for sign in (-1.0, 1.0):
        local = np.array([[sign * width / 2, y, z] for y, z in ((-w, -l), (w, -l), (w, l), (-w, l))])
        out.append(local @ pose[:3, :3].T + pose[:3, 3])
    return np.array(out)


def plot_grasps(mesh, poses, widths, gripper, path, outcomes=None, title="", max_grasps=40) -> Path:
    """The object and plate pairs of the first grasps, coloured by simulated outcome."""
    fig = plt.figure(figsize=(6, 6))
    ax = fig.add_subplot(projection="3d")
    ax.plot_trisurf(mesh.vertices[:, 0], mesh.vertices[:, 1], mesh.vertices[:, 2], triangles=mesh.faces,
                    color=(0.8, 0.8, 0.85, 0.35), linewidth=0)
    n = min(max_grasps, len(poses))
    seen = set()
    for i in range(n):
        outcome = None if outcomes is None else outcomes[i]
        colour = OUTCOME_COLOURS.get(outcome, "tab:blue")
        pads = pad_corners(poses[i], widths[i], gripper)
        ax.add_collection3d(Poly3DCollection(list(pads), facecolor=colour, edgecolor="k", linewidths=0.3, alpha=0.7))
        ax.plot(*np.array([pads[0].mean(0), pads[1].mean(0)]).T, color=colour, lw=0.6)
        if outcome not in seen:
            ax.plot([], [], color=colour, lw=4, label=outcome or "candidate")
            seen.add(outcome)
    _equal_axes(ax, np.vstack([mesh.vertices, poses[:n, :3, 3]]) if n else mesh.vertices)
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(title)
    return _save(fig, path)


def plot_success_vs_area(areas, success, pad_area, threshold, path, title="", bins=8) -> Path:
    """Binned lift success against the smaller pad's contact area, with counts."""
    frac = np.asarray(areas) / pad_area
    success = np.asarray(success, dtype=float)
    edges = np.linspace(0, 1, bins + 1)
    idx = np.clip(np.digitize(frac, edges) - 1, 0, bins - 1)
    rate = np.array([success[idx == b].mean() if (idx == b).any() else np.nan for b in range(bins)])
    count = np.bincount(idx, minlength=bins)
    fig, ax = plt.subplots(figsize=(6, 4))
    centres = (edges[:-1] + edges[1:]) / 2
    ax.bar(centres, np.nan_to_num(rate), width=0.9 / bins, color="tab:green", alpha=0.7)
    for c, r, k in zip(centres, rate, count):
        if k:
            ax.text(c, (0 if np.isnan(r) else r) + 0.02, f"n={k}", ha="center", fontsize=7)
    ax.axvline(threshold, color="k", ls="--", lw=1, label="threshold")
    ax.set_xlabel("contact area of the smaller pad / pad area")
    ax.set_ylabel("lift success rate")
    ax.set_ylim(0, 1.1)
    ax.set_xlim(0, 1)
    ax.legend(fontsize=8)
    ax.set_title(title)
    return _save(fig, path)


def render_grasp_file(grasps_path, index: int, out_path, *, protocol: str | None = None, config=None, physics=None):
    """Simulate grasp `index` of a grasp file and render its trial to `out_path` (.gif, .mp4, .png).

    Returns the `opgrasp.sim.render.Rendering` (frames, outcome), or None where no OpenGL context
    opens (an OpgraspWarning says so). The object and gripper come from the grasp file; the
    protocol defaults to the table rule (`table` when the file records a support, else `float`), the
    physics to the friction the file was planned for (`results.file_physics`).
    """
    from opgrasp.errors import OpgraspError
    from opgrasp.planner.grasps import read_grasp_file
    from opgrasp.planner.gripper import gripper_from_dict
    from opgrasp.planner.objects import resolve_object
    from opgrasp.results import default_protocol, file_physics
    from opgrasp.sim.render import render_trial

    data, grasps = read_grasp_file(grasps_path)
    if not 0 <= int(index) < len(grasps):
        raise OpgraspError(f"--index {index} is out of range: {grasps_path} holds {len(grasps)} grasps")
    obj = resolve_object(data["object"], base=Path(grasps_path).parent)
    return render_trial(obj, gripper_from_dict(data["gripper"]), grasps.poses[int(index)], out_path,
                        protocol=protocol or default_protocol(data), physics=physics or file_physics(data), config=config,
                        title=f"{obj.name} #{int(index)}",
                        opening=float(grasps.openings[int(index)]))


def render_still(obj, gripper, pose, path, *, protocol: str = "table", title: str = "", size=(320, 240)):
    """The trial's last frame (held or not, outcome written in) as a PNG; None without GL.

    Only the first and last frames are drawn, so it costs about one trial. Without an OpenGL
    context the one-line reason goes to stderr, once per process.
    """
    import sys
    import warnings

    from opgrasp.errors import OpgraspWarning
    from opgrasp.sim.render import RenderConfig, render_trial

    config = RenderConfig(width=int(size[0]), height=int(size[1]), fps=1e-3)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", OpgraspWarning)
        rendering = render_trial(obj, gripper, pose, path, protocol=protocol, config=config, title=title)
    if caught and not _STILL_WARNED:
        _STILL_WARNED.append(True)
        print(f"opgrasp: {caught[0].message}", file=sys.stderr)
    return None if rendering is None else rendering.path


_STILL_WARNED: list = []
