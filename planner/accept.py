"""Acceptance by predicted hold (issue 9): reject candidates the pads cannot hold at the object's mass.

A candidate passes when its hold margin (`rank.hold_margin`: the pads' friction torque about the
closing axis against the weight's torque, and their friction along the pads against the weight)
is at least `config.min_hold_margin`. Coverage first: when fewer than `config.hold_keep`
candidates pass, the best-predicted of the others (highest margin) stay, up to `hold_keep` in all,
flagged `fallback` so the pipeline ranks them after every passing one (`rank_fallback_last`).
The pipeline applies it only with the object's own mass (an object or mesh, not a bare cloud) and
a support plane (the table: its threshold was measured with gravity's lever as the object is lifted).
"""
from __future__ import annotations

import dataclasses

import numpy as np

from opgrasp.planner.config import PlannerConfig
from opgrasp.planner.hand import Reason
from opgrasp.planner.search import Candidates


def hold_filter(cands: Candidates, hold: np.ndarray, config: PlannerConfig) -> Candidates:
    """`cands` with accepted poses below `min_hold_margin` rejected (reason "hold"), keeping the
    best-predicted ones where fewer than `hold_keep` pass; unchanged when the rule is off."""
    if config.min_hold_margin is None:
        return cands
    accepted = cands.accepted
    weak = accepted & (hold < config.min_hold_margin)
    short = max(int(config.hold_keep) - int((accepted & ~weak).sum()), 0)
    rescued = np.zeros(len(hold), bool)
    if short:
        idx = np.flatnonzero(weak)
        best = idx[np.argsort(-hold[idx], kind="stable")[:short]]
        rescued[best] = True
    reason = np.where(weak & ~rescued, int(Reason.HOLD), cands.reason)
    return dataclasses.replace(cands, reason=reason, fallback=(cands.fallback | rescued) & (reason == Reason.ACCEPTED))
