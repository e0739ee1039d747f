"""Analytic slip rig: where do two flat pads pressed on flat faces start to slip (issue 10 item 5)?

Gravity off, the pads close on the object with `grip_force` F each and squeeze; then a known load
on the object ramps linearly from zero: a torque about the closing axis, or a force along the pad.
The slip load is the load at the first sample where the object's speed relative to the hand
exceeds `slip_speed` (for torsion, the angular speed times the patch's mean radius).

Analytic capacities (Coulomb friction, uniform pressure p = F / A on the contact patch A):
- a pull along the pads: each pad resists mu F, so 2 mu F;
- a torque about the closing axis: each pad resists mu * integral of p |r| dA = mu F r_bar, with
  r_bar the mean distance of the patch from its centre, so 2 mu F r_bar. This is the pivot-free
  maximum friction moment of a flat contact (Goyal, Ruina & Papadopoulos, "Planar sliding with dry
  friction, part 1: limit surface and moment function", Wear 143 (1991), eq. for M_max).
  For a 25 x 50 mm pad r_bar = 14.8 mm, so 20 N per pad at mu 1 gives 0.593 N m.

Loading rate (why 0.5 s): MuJoCo's soft friction creeps under any load below the limit (notes
§1: ~0.13 mm/s at impratio 10), and a slow ramp integrates that creep into millimetres long
before the limit (issue 10: 3 mm at 12.7 N over 8 s against 40 N). A 0.5 s ramp to twice the
capacity is > 100 contact time constants (solref 4 ms), so quasi-static, and keeps creep below
0.1 mm; past the limit the excess load accelerates the object at metres per second squared, so
the speed threshold separates slip from creep cleanly.

    python -m opgrasp.experiments.slip [-o experiments/results/contact/slip.json]
    python -m opgrasp.experiments.slip --sweep noslip_iterations=0,1,3 --sweep impratio=10,30,100
        [-o experiments/results/contact/stiff_friction.json]
    python -m opgrasp.experiments.slip --sweep torsional=0.001,0.002,0.003,0.005 -o experiments/results/contact/torsional.json

`--sweep FIELD=V,V,...`: the same rig, square and at a 2 deg tilt (`tilted`), under each value of a
numeric PhysicsConfig field, or of `torsional` (the pads' torsional coefficient, friction[1], m):
why noslip and impratio stay as they are (both remove creep, and both leave a tilted pad about
half its friction in MuJoCo 4.1.0) and why the torsional coefficient is 0.002 m
(experiments/results/contact/README.md).
"""
from __future__ import annotations

import mujoco
import numpy as np

from opgrasp.sim.config import PhysicsConfig, with_torsional
from opgrasp.sim.scene import build_scene, set_hand_orientation

SIZE = (0.06, 0.08, 0.056)   # test box: closing x 60 mm; 80 x 56 mm faces hold the whole pad; palm clears
GRASP = np.array([[1.0, 0, 0, 0], [0, -1, 0, 0], [0, 0, -1, 0], [0, 0, 0, 1]])   # from above, pads on the x faces
RAMP_TIME = 0.5          # s, zero to `overload` x capacity
OVERLOAD = 2.0           # the ramp ends at this multiple of the analytic capacity
SLIP_SPEED = 0.01        # m/s relative to the hand; creep below the limit stays under 1 mm/s


def mean_radius(a: float, b: float, n: int = 400) -> float:
    """Mean distance from the centre of an a x b rectangle (m), midpoint rule on an n x n grid."""
    u = (np.arange(n) + 0.5) / n - 0.5
    x, y = np.meshgrid(a * u, b * u)
    return float(np.mean(np.hypot(x, y)))


def torsion_capacity(mu: float, force: float, a: float, b: float, pads: int = 2) -> float:
    """N m: pads x mu x F x r_bar of an a x b patch under uniform pressure."""
    return pads * mu * force * mean_radius(a, b)


def _quat_mat(q) -> np.ndarray:
    out = np.empty(9)
    mujoco.mju_quat2Mat(out, np.asarray(q, dtype=float))
    return out.reshape(3, 3)


def _turn_about_x(turn: np.ndarray) -> float:
    """rad, the rotation of a (3, 3) relative rotation about the gripper's closing axis x."""
    return float(np.arctan2(turn[2, 1] - turn[1, 2], turn[1, 1] + turn[2, 2]))


def slip_load(obj, gripper, pose, load: str, capacity: float, physics: PhysicsConfig | None = None,
              axis=(0.0, 1.0, 0.0), r_bar: float = 0.015, ramp_time: float = RAMP_TIME,
              slip_speed: float = SLIP_SPEED) -> dict:
    """Ramp a `load` ('torque' about the closing axis, or 'pull' along the gripper-frame `axis`) on
    `obj` held at `pose` (4x4, gripper -> object frame) until it slips; returns the load at slip
    (None if it never slipped), the pad contact counts and the motion before slip."""
    scene = build_scene(obj, gripper, physics, protocol="float")
    m, d, p = scene.model, scene.data, scene.physics
    rot = np.asarray(pose, dtype=float)[:3, :3]
    set_hand_orientation(scene, rot)
    mujoco.mj_resetData(m, d)
    m.opt.gravity[:] = 0.0
    q = rot.T @ np.asarray(pose, dtype=float)[:3, 3]
    d.qpos[scene.hand_qpos] = q
    d.act[m.actuator_actadr[scene.hand_act]] = q
    d.qpos[scene.object_qpos:scene.object_qpos + 7] = [0, 0, 0, 1, 0, 0, 0]
    d.ctrl[scene.pad_act] = scene.pad_close_target / p.close_time
    mujoco.mj_step(m, d, nstep=p.steps(p.close_time + p.squeeze_time))
    pads = [np.count_nonzero(np.any(scene.geom_role[d.contact.geom[:d.ncon]] == r, axis=1))
            for r in (1, 2)]   # ROLE_PAD_NEG, ROLE_PAD_POS

    direction = rot @ (np.array([1.0, 0, 0]) if load == "torque" else np.asarray(axis, dtype=float))
    rate = OVERLOAD * capacity / ramp_time
    chunk = 5
    dt = chunk * p.timestep
    x0 = rot.T @ (d.xpos[scene.object_body] - d.xpos[scene.hand_body])
    r0 = rot.T @ _quat_mat(d.xquat[scene.object_body])
    prev_x, prev_r, t_load = x0, r0, 0.0
    creep = 0.0
    while t_load < ramp_time:
        t_load += dt
        lo = rate * t_load
        if load == "torque":
            d.xfrc_applied[scene.object_body] = np.r_[0.0, 0.0, 0.0, lo * direction]
        else:   # xfrc acts at the centre of mass: add the couple that moves it to the patch centre
            arm = d.xpos[scene.hand_body] - d.xipos[scene.object_body]
            d.xfrc_applied[scene.object_body] = np.r_[lo * direction, np.cross(arm, lo * direction)]
        mujoco.mj_step(m, d, nstep=chunk)
        x = rot.T @ (d.xpos[scene.object_body] - d.xpos[scene.hand_body])
        r = rot.T @ _quat_mat(d.xquat[scene.object_body])
        if load == "torque":
            speed = abs(_turn_about_x(r @ prev_r.T)) / dt * r_bar
            moved = abs(_turn_about_x(r @ r0.T)) * r_bar
        else:
            speed = np.linalg.norm(x - prev_x) / dt
            moved = float(np.linalg.norm(x - x0))
        if speed > slip_speed:
            return {"slip_load": float(lo - rate * dt), "capacity": capacity,
                    "ratio": float((lo - rate * dt) / capacity), "pad_contacts": pads, "creep_m": creep}
        creep = moved
        prev_x, prev_r = x, r
    return {"slip_load": None, "capacity": capacity, "ratio": None, "pad_contacts": pads, "creep_m": creep}


def tilted(deg_y: float, deg_x: float = 0.0, grasp: np.ndarray = GRASP) -> np.ndarray:
    """`grasp` turned about the hand's own y (the pads' faces tilt along their length), then x."""
    cy, sy = np.cos(np.radians(deg_y)), np.sin(np.radians(deg_y))
    cx, sx = np.cos(np.radians(deg_x)), np.sin(np.radians(deg_x))
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    out = grasp.copy()
    out[:3, :3] = grasp[:3, :3] @ ry @ rx
    return out


def sweep_rows(gripper, field: str, values, tilts=(0.0, 2.0),
               objects=("primitive box", "scanned box 0.5 mm", "holed box")) -> list[dict]:
    """Slip loads (torque and pull, as ratios of the analytic capacities; None: held to twice the
    capacity) per value of PhysicsConfig's `field`, object and tilt."""
    mu, force = 1.0, float(gripper.max_grip_force)
    a, b = gripper.finger_width, gripper.finger_length
    caps = {"torque": torsion_capacity(mu, force, a, b), "pull": 2 * mu * force}
    rigs, rows = rig_objects(), []
    for value in values:
        physics = with_torsional(PhysicsConfig(), value) if field == "torsional" else PhysicsConfig(**{field: value})
        for name in objects:
            for deg in tilts:
                row = {field: value, "object": name, "tilt_deg": deg}
                for load, cap in caps.items():
                    r = slip_load(rigs[name], gripper, tilted(deg), load, cap, physics,
                                  r_bar=mean_radius(a, b) if load == "torque" else None)
                    row[f"{load}_ratio"] = r["ratio"]
                rows.append(row)
                print(row, flush=True)
    return rows


def rig_objects() -> dict:
    """The rig's objects: the box as a primitive, as a scanned mesh (seeded normal noise on a 4 mm
    triangulation; 0.2 mm stays one hull, 0.5 mm goes to coacd), and with a 30 mm hole along the
    approach axis (non-convex: coacd splits the pads' faces into several parts)."""
    import trimesh

    from opgrasp.planner.objects import ObjectModel, object_from_parts
    out = {"primitive box": object_from_parts("slip-box", [{"type": "box", "size": list(SIZE)}], density=500.0)}
    for noise in (0.0002, 0.0005):
        box = trimesh.creation.box(SIZE).subdivide_to_size(0.004)
        box.merge_vertices()
        rng = np.random.default_rng(0)
        box.vertices = box.vertices + box.vertex_normals * rng.normal(0.0, noise, (len(box.vertices), 1))
        out[f"scanned box {noise * 1000:g} mm"] = ObjectModel(name="scanned-box", source="slip", mesh=box, density=500.0)
    hole = trimesh.creation.cylinder(radius=0.015, height=0.1)
    holed = trimesh.boolean.difference([trimesh.creation.box(SIZE), hole], engine="manifold")
    out["holed box"] = ObjectModel(name="holed-box", source="slip", mesh=holed, density=500.0)
    return out


def main(argv=None) -> dict:
    import argparse
    import json

    from opgrasp.machine import machine_info
    from opgrasp.planner.gripper import load_gripper
    from opgrasp.sim.scene import convex_parts
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--out", default=None)
    ap.add_argument("--sweep", action="append", default=[], metavar="FIELD=V,V",
                    help="a PhysicsConfig field and its values (e.g. noslip_iterations=0,3): the tilt sweep only")
    args = ap.parse_args(argv)
    gripper = load_gripper()
    if args.sweep:
        from opgrasp.planner.grasps import write_json_atomic
        sweeps = {}
        for item in args.sweep:
            field, _, values = item.partition("=")
            kind = float if field == "torsional" else type(getattr(PhysicsConfig(), field, None))
            if kind not in (int, float) or not values:
                raise SystemExit(f"error: --sweep takes a numeric PhysicsConfig field (or torsional) and values, e.g. "
                                 f"noslip_iterations=0,3; got {item!r}")
            try:
                sweeps[field] = sweep_rows(gripper, field, [kind(v) for v in values.split(",")])
            except ValueError:
                raise SystemExit(f"error: --sweep {field} takes {kind.__name__} values, got {values!r}") from None
        result = {"sweeps": sweeps, "mujoco": mujoco.__version__, "machine": machine_info()}
        write_json_atomic(args.out or "experiments/results/contact/stiff_friction.json", result)
        return result
    args.out = args.out or "experiments/results/contact/slip.json"
    mu, force = 1.0, float(gripper.max_grip_force)
    a, b = gripper.finger_width, gripper.finger_length
    torque, pull = torsion_capacity(mu, force, a, b), 2 * mu * force
    rows = []
    for points in ((0, 0), (2, 2)):
        for torsional in (0.001, 0.005, 0.02):
            physics = PhysicsConfig(pad_points=points, friction=(mu, torsional, 1e-4))
            for name, obj in rig_objects().items():
                t = slip_load(obj, gripper, GRASP, "torque", torque, physics, r_bar=mean_radius(a, b))
                p = slip_load(obj, gripper, GRASP, "pull", pull, physics)
                rows.append({"pad_points": list(points), "torsional": torsional, "object": name,
                             "parts": 0 if obj.parts else len(convex_parts(obj.mesh, physics)),
                             "pad_contacts": [int(c) for c in t["pad_contacts"]],
                             "torque_slip_nm": t["slip_load"], "torque_ratio": t["ratio"],
                             "pull_slip_n": p["slip_load"], "pull_ratio": p["ratio"]})
                print(rows[-1])
    result = {"capacity": {"torque_nm": torque, "pull_n": pull, "r_bar_m": mean_radius(a, b)},
              "ramp_time_s": RAMP_TIME, "overload": OVERLOAD, "slip_speed_m_s": SLIP_SPEED,
              "ratio_resolution": OVERLOAD * 5 * PhysicsConfig().timestep / RAMP_TIME,
              "rows": rows, "machine": machine_info()}
    from pathlib import Path
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=1))
    return result


if __name__ == "__main__":
    main()
