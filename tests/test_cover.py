"""Issue 9 coverage: partners for tilted rim voxels (opposing.py) and the offered-area test's touch
band (offer.py). pebble_4 (a faceted 103 x 66 x 33 mm stone) had no candidate and the phone
(a 9 mm slab with rounded edges) two; the paper preset keeps neither change."""
import dataclasses

import numpy as np
import pytest

import opgrasp
from opgrasp.planner.config import DEG, PlannerConfig
from opgrasp.planner.contact import contact_grid
from opgrasp.planner.gripper import Gripper
from opgrasp.planner.objects import resolve_object
from opgrasp.planner.offer import area_accepted, band_areas
from opgrasp.planner.opposing import find_opposing

MAIN = PlannerConfig(opposing_fallback_angle=None, offer_tolerance=None)   # main before this change


@pytest.fixture(scope="module")
def pebble():
    return resolve_object("everyday:pebble_4")


@pytest.fixture(scope="module")
def phone():
    return resolve_object("everyday:phone")


def _plan(obj, config=PlannerConfig(), **kw):
    return opgrasp.plan(obj, config=config, seed=0, support_below=True, **kw)


def test_paper_preset_keeps_neither_change():
    paper = PlannerConfig.paper()
    assert paper.opposing_fallback_angle is None and not paper.offer_criterion


def test_fallback_partners_keep_every_strict_partner(pebble):
    res = _plan(pebble, keep_rejected=True).result
    strict = find_opposing(res.voxels, Gripper(), MAIN)
    wide = find_opposing(res.voxels, Gripper(), PlannerConfig())
    had = strict.keep
    np.testing.assert_array_equal(wide.partner[had], strict.partner[had])   # nothing paired changes
    new = np.flatnonzero(wide.keep & ~had)
    assert len(new) >= 20                                   # 93 -> 128 kept voxels on pebble_4
    n = res.voxels.normals
    angle = np.degrees(np.arccos(-np.einsum("ij,ij->i", n[new], n[wide.partner[new]])))
    assert (angle > 20.0 - 1e-6).all() and (angle <= 30.0 + 1e-6).all()


def test_pebble_4_is_grasped_across_its_width_from_above(pebble):
    assert _plan(pebble, MAIN).stats["candidates"] == 0
    g = _plan(pebble).grasps
    assert len(g) >= 2
    elevation = np.degrees(np.arcsin(np.abs(g.poses[:, 2, 0])))       # closing axis vs the table
    assert (elevation < 10.0).all()
    assert (g.poses[:, 2, 2] < -0.95).all()                          # from above
    assert ((g.widths > 0.040) & (g.widths < 0.066)).all()           # across the 66 mm, not the 103 mm


def test_band_reads_a_face_4mm_off_the_pad_plane():
    # a 60 x 60 mm face of points at x = +/- 14 mm; the pads (25 x 50 mm) placed 4 mm inside it
    y, z = np.meshgrid(np.arange(-0.03, 0.03, 0.001), np.arange(-0.03, 0.03, 0.001))
    face = np.column_stack([np.zeros(y.size), y.ravel(), z.ravel()])
    pts = np.vstack([face + [0.014, 0, 0], face - [0.014, 0, 0]])
    nrm = np.repeat([[1.0, 0, 0], [-1.0, 0, 0]], len(face), axis=0)
    pose, width = np.eye(4)[None], np.array([0.020])
    gripper = Gripper()
    grid = contact_grid(pts, nrm, gripper, PlannerConfig())
    narrow = band_areas(pose, width, pts, nrm, grid, gripper, PlannerConfig(offer_tolerance=0.0025))
    wide = band_areas(pose, width, pts, nrm, grid, gripper, PlannerConfig())
    np.testing.assert_allclose(narrow, 0.0)                            # 4 mm is outside 2.5 mm
    np.testing.assert_allclose(wide, gripper.pad_area)                # inside 5 mm: the whole pad
    areas = np.zeros((1, 2))                                          # what the 2.5 mm contact test read
    strict, loose = area_accepted(areas, pose, width, pts, grid, gripper, PlannerConfig(), band=True)
    assert not strict[0] and loose[0]                                 # only the band accepts it
    assert not area_accepted(areas, pose, width, pts, grid, gripper, MAIN, band=True)[1][0]


def test_phone_gets_tip_grasps_at_the_table(phone):
    assert _plan(phone, MAIN).stats["candidates"] == 2
    job = _plan(phone)
    g = job.grasps
    assert len(g) >= 10
    tips = g.poses[:, 2, 3] - Gripper().finger_length / 2              # the plates' tips, m above the table
    assert (tips >= 0.002 - 1e-9).all() and (tips < 0.008).all()     # held at the plates' very tips
    assert (job.result.candidates.backoff[job.result.candidates.accepted] > 0.02).all()


def test_pebble_4_and_phone_grasps_lift_on_the_table(pebble, phone):
    """Real masses (210 g granite, 171 g phone), table protocol, the planner's order."""
    for obj, top, least in ((pebble, 2, 2), (phone, 10, 5)):
        job = _plan(obj)
        trials = opgrasp.simulate(job.grasps, obj, job.gripper, protocol="table", top=top)
        lifted = sum(t["outcome"] == "lifted" for t in trials)
        assert lifted >= least, (obj.name, [t["outcome"] for t in trials])


@pytest.mark.parametrize("name", ["phone", "rock_cluster"])
def test_main_grasps_come_first_unchanged_and_the_additions_after(name):
    # the coverage additions alone: the hold test (planner/accept.py) also flags fallbacks
    obj, cover = resolve_object(f"everyday:{name}"), PlannerConfig(min_hold_margin=None)
    before = _plan(obj, dataclasses.replace(MAIN, min_hold_margin=None)).grasps
    job = _plan(obj, cover)
    g, n = job.grasps, len(before)
    assert len(g) > n and job.stats["candidates_fallback"] == len(g) - n
    np.testing.assert_allclose(g.poses[:n], before.poses, atol=1e-12)   # main's list, in main's order
    np.testing.assert_allclose(g.scores[:n], before.scores, atol=1e-12)
    no_tier = _plan(obj, dataclasses.replace(cover, rank_fallback_last=False)).grasps
    assert len(no_tier) == len(g) and (np.diff(no_tier.scores) <= 1e-12).all()


def test_bad_coverage_settings_are_refused():
    from opgrasp.errors import OpgraspError
    with pytest.raises(OpgraspError, match="offer tolerance must be > 0"):
        PlannerConfig(offer_tolerance=0.0)
    with pytest.raises(OpgraspError, match="opposing fallback angle"):
        PlannerConfig(opposing_fallback_angle=120 * DEG)
