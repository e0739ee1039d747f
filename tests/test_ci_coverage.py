"""What CI claimed but never ran (issue 11): the viewer's scene-building path without a display,
and a fixed seeded subset of the `slow` physics sweep in the default suite."""
import numpy as np

from opgrasp.cli import main


class FakeViewer:
    """Stands in for `mujoco.viewer.launch_passive`'s handle: records syncs, closes at once."""

    def __init__(self, model, data):
        self.model, self.data, self.syncs = model, data, 0

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def sync(self):
        self.syncs += 1

    def is_running(self):
        return False


def test_view_builds_the_scene_and_runs_the_trial_without_a_display(tmp_path, monkeypatch, capsys):
    import mujoco.viewer

    import opgrasp.sim.viewer as viewer
    opened = []

    def launch_passive(model, data):
        opened.append(FakeViewer(model, data))
        return opened[-1]
    monkeypatch.setattr(viewer, "has_display", lambda: True)
    monkeypatch.setattr(mujoco.viewer, "launch_passive", launch_passive)
    grasps = tmp_path / "box.grasps.json"
    assert main(["plan", "--object", "box", "-o", str(grasps)]) == 0
    from opgrasp.planner.grasps import read_grasp_file
    from opgrasp.planner.gripper import gripper_from_dict
    from opgrasp.planner.objects import resolve_object
    data, g = read_grasp_file(grasps)
    result = viewer.view_trial(resolve_object(data["object"]), gripper_from_dict(data["gripper"]), g.poses[0],
                               protocol="table", realtime=1e6)
    assert len(opened) == 1 and opened[0].model.nbody >= 4 and opened[0].syncs > 10
    assert result["outcome"] == "lifted"
    assert main(["view", str(grasps), "--index", "0"]) == 0 and len(opened) == 2     # the command, same path


SLOW_SUBSET_SEED = 0


def test_seeded_subset_of_the_slow_offset_sweep():
    """One seeded offset per (object, protocol) of test_sim_outcomes' slow 2 x 2 x 18 sweep: all lift."""
    from opgrasp.planner.gripper import load_gripper
    from opgrasp.planner.objects import load_builtin
    from opgrasp.sim import build_scene, trial_result
    rng = np.random.default_rng(SLOW_SUBSET_SEED)
    offsets = [(dx, dy, dz) for dx in (-0.005, 0.0, 0.005) for dy in (-0.005, 0.0, 0.005) for dz in (0.0, 0.01)]
    cases = [(name, protocol, offsets[k]) for name in ("box", "cylinder") for protocol in ("table", "float")
             for k in rng.choice(len(offsets), size=1)]
    gripper = load_gripper()
    for name, protocol, (dx, dy, dz) in cases:
        obj = load_builtin(name)
        pose = np.eye(4)
        pose[:3, :3] = [[1, 0, 0], [0, -1, 0], [0, 0, -1]]            # from above, closing along x
        pose[:3, 3] = [dx, dy, float(obj.mesh.bounds[1, 2]) - gripper.finger_length / 2 + dz]
        res = trial_result(build_scene(obj, gripper, None, protocol), pose)
        assert res["outcome"] == "lifted", (name, protocol, (dx, dy, dz), res)
