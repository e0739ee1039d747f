"""Issue 9: acceptance by predicted hold (planner/accept.py) on known margins and a known hammer."""
import dataclasses

import numpy as np
import pytest

from opgrasp.errors import OpgraspError
from opgrasp.planner.config import PlannerConfig
from opgrasp.planner.accept import hold_filter
from opgrasp.planner.gripper import Gripper
from opgrasp.planner.hand import Reason
from opgrasp.planner.rank import com_distance
from opgrasp.planner.search import Candidates

GRIPPER = Gripper()
TABLE = (0.0, 0.0, 1.0, 0.0)


def _cands(reason, fallback=None):
    k = len(reason)
    return Candidates(poses=np.tile(np.eye(4), (k, 1, 1)), widths=np.zeros(k), areas=np.zeros((k, 2)),
                      voxel=np.zeros(k, int), reason=np.asarray(reason), backoff=np.zeros(k),
                      openings=np.zeros(k), fallback=np.zeros(k, bool) if fallback is None else np.asarray(fallback))


def test_hold_filter_rejects_weak_grasps_where_enough_pass():
    c = _cands([0, 0, 0, 0, 1])
    hold = np.array([5.0, 0.5, 3.0, 1.9, 9.0])             # the last was rejected for its area
    out = hold_filter(c, hold, PlannerConfig(min_hold_margin=2.0, hold_keep=2))
    assert out.reason.tolist() == [0, Reason.HOLD, 0, Reason.HOLD, 1]
    assert not out.fallback.any()


def test_hold_filter_keeps_the_best_predicted_where_too_few_pass():
    c = _cands([0, 0, 0, 0, 0], fallback=[False, False, False, False, True])
    hold = np.array([0.5, 3.0, 1.5, 1.9, 0.1])
    out = hold_filter(c, hold, PlannerConfig(min_hold_margin=2.0, hold_keep=3))
    # one passes; the two best of the others (1.9, 1.5) stay, flagged fallback; 0.5 and 0.1 go
    assert out.reason.tolist() == [Reason.HOLD, 0, 0, 0, Reason.HOLD]
    assert out.fallback.tolist() == [False, False, True, True, False]


def test_hold_filter_off_changes_nothing():
    c = _cands([0, 0, 2])
    out = hold_filter(c, np.array([0.0, 0.0, 0.0]), PlannerConfig(min_hold_margin=None))
    assert out is c


def test_hold_settings_are_checked():
    with pytest.raises(OpgraspError, match="hold margin"):
        PlannerConfig(min_hold_margin=-1.0)
    with pytest.raises(OpgraspError, match="hold keep"):
        PlannerConfig(hold_keep=-1)


def test_paper_preset_has_no_hold_test():
    assert PlannerConfig.paper().min_hold_margin is None
    assert PlannerConfig().min_hold_margin is not None    # the everyday default has it


def _hammer(density=3000.0):
    """tests/test_thin.py's hammer: an 18 mm handle along y (200 mm), a 110 x 35 x 30 mm head at
    +y with 64 % of the mass; the centre of mass sits on the handle 25 mm from the head."""
    from opgrasp.planner.objects import object_from_parts
    return object_from_parts("hammer", [
        {"type": "box", "size": [0.018, 0.20, 0.018], "pos": [0.0, 0.0, 0.009]},
        {"type": "box", "size": [0.11, 0.035, 0.03], "pos": [0.0, 0.1175, 0.015]}], density=density)


def _plan(obj, config=PlannerConfig()):
    from opgrasp.planner.cloud import sample_cloud
    from opgrasp.planner.config import SamplingConfig
    from opgrasp.planner.pipeline import plan_cloud
    cloud = sample_cloud(obj.mesh, SamplingConfig(), seed=0)
    return plan_cloud(cloud, GRIPPER, dataclasses.replace(config, support_plane=TABLE),
                      center_of_mass=obj.center_of_mass, mass=obj.mass, keep_rejected=True)


@pytest.fixture(scope="module")
def hammer_plan():
    hammer = _hammer()
    return hammer, _plan(hammer)


def test_hammer_handle_end_is_rejected_for_its_hold_and_the_grasps_near_the_mass_stay(hammer_plan):
    hammer, result = hammer_plan
    g, threshold = result.grasps, PlannerConfig().min_hold_margin
    dist = com_distance(g.poses, hammer.center_of_mass)
    held = g.reasons == "hold"
    assert held.any() and (result.hold[held] < threshold).all()
    passing = g.accepted & (result.hold >= threshold)
    kept = g.accepted & (result.hold < threshold)          # fewer than hold_keep pass: the best others stay
    assert kept.sum() == max(PlannerConfig().hold_keep - passing.sum(), 0)
    assert not kept.any() or result.hold[kept].min() >= result.hold[held].max()
    assert dist[held].max() > 0.1                         # out at the handle's end
    assert g.accepted.sum() >= PlannerConfig().hold_keep and dist[passing].min() < 0.03


def test_without_the_hold_test_the_handle_end_is_accepted(hammer_plan):
    hammer, result = hammer_plan
    off = _plan(hammer, PlannerConfig(min_hold_margin=None))
    assert off.grasps.accepted.sum() == result.grasps.accepted.sum() + (result.grasps.reasons == "hold").sum()
    assert (off.grasps.reasons != "hold").all() and "hold" not in off.stats["rejected"]


@pytest.mark.slow
def test_hammer_grasp_the_hold_test_rejects_drops_and_its_best_kept_grasp_lifts(hammer_plan):
    from opgrasp.sim import simulate
    hammer, result = hammer_plan
    g = result.grasps
    dist = com_distance(g.poses, hammer.center_of_mass)
    far = int(np.flatnonzero(g.reasons == "hold")[np.argmax(dist[g.reasons == "hold"])])
    trials = simulate(g.subset(np.array([0, far])), hammer, GRIPPER, protocol="table")
    assert trials[0]["outcome"] == "lifted", trials[0]
    assert trials[1]["outcome"] != "lifted", trials[1]


def test_a_cloud_without_the_objects_mass_is_ranked_but_not_rejected_by_hold(hammer_plan):
    from opgrasp.planner.pipeline import plan_cloud
    hammer, result = hammer_plan
    blind = plan_cloud(result.cloud, GRIPPER, dataclasses.replace(PlannerConfig(), support_plane=TABLE),
                       center_of_mass=hammer.center_of_mass, keep_rejected=True)    # mass: estimated
    assert blind.stats["rejected"]["hold"] == 0 and "candidates_hold_kept" not in blind.stats
    assert blind.grasps.accepted.sum() > result.grasps.accepted.sum()


def test_without_a_support_plane_the_hold_margin_only_ranks(hammer_plan):
    from opgrasp.planner.pipeline import plan_cloud
    hammer, result = hammer_plan
    free = plan_cloud(result.cloud, GRIPPER, PlannerConfig(), center_of_mass=hammer.center_of_mass,
                      mass=hammer.mass, keep_rejected=True)
    assert free.stats["rejected"]["hold"] == 0 and free.grasps.accepted.sum() > result.grasps.accepted.sum()


def test_paper_stats_have_no_hold_entry():
    from opgrasp.planner.cloud import sample_cloud
    from opgrasp.planner.config import SamplingConfig
    from opgrasp.planner.objects import load_builtin
    from opgrasp.planner.pipeline import plan_cloud
    box = load_builtin("box")
    cloud = sample_cloud(box.mesh, SamplingConfig(points_count=box.points_count), seed=0)
    res = plan_cloud(cloud, config=PlannerConfig.paper(support_plane=TABLE), center_of_mass=box.center_of_mass,
                     mass=box.mass)
    assert "hold" not in res.stats["rejected"] and "candidates_hold_kept" not in res.stats
