"""experiments/noslip.py: reversal counting and its report, on outcomes set by hand."""
from opgrasp.experiments.noslip import render, reversals

TRIALS = [("a", 0, 0), ("a", 0, 1), ("b", 1, 0)]


def _outcome(low, high, n):
    return {(*t, k, n): res for t, lo, hi in zip(TRIALS, low, high) for k, res in (("lo", lo), ("hi", hi))}


def test_a_reversal_is_a_lift_lost_to_more_friction():
    outcome = _outcome(["lifted", "lifted", "lifted"], ["slipped", "lifted", "collision"], 0)   # collision: set apart
    outcome.update(_outcome(["lifted", "dropped", "lifted"], ["lifted", "slipped", "dropped"], 3))  # noslip 3
    assert reversals(outcome, TRIALS, "lo", "hi", 0) == {"lifted_at_lower": 3, "failed_at_higher": 1}
    assert reversals(outcome, TRIALS, "lo", "hi", 3) == {"lifted_at_lower": 2, "failed_at_higher": 1}


def test_report_gives_counts_success_and_cost():
    r = {"machine": {"mujoco": "4.1.0", "cpu": "x"}, "force": 5.0, "mass_scale": 1.0, "frictions": [0.6, 1.0],
         "noslip": 3, "stride": 1, "trials_per_regime": 10, "seconds_per_trial": {"0": 0.05, "3": 0.1},
         "reproduced": {"lo": 10, "hi": 9}, "success": {"0": {"lo": 0.5, "hi": 0.4}, "3": {"lo": 0.6, "hi": 0.6}},
         "reversals": {"lo -> hi": {"0": {"lifted_at_lower": 5, "failed_at_higher": 2},
                                    "3": {"lifted_at_lower": 6, "failed_at_higher": 0}}}}
    text = "\n".join(render(r))
    assert "| lo -> hi | 5 / 2 | 6 / 0 |" in text
    assert "9 of 10 recorded outcomes (hi)" in text and "50 ms" in text and "2.00x" in text


def test_finding_sums_every_run_and_says_whether_reversals_remain():
    from opgrasp.experiments.noslip import finding
    run = {"noslip": 3, "force": 5.0, "mass_scale": 1.0, "seconds_per_trial": {"0": 0.05, "3": 0.06},
           "reversals": {"x": {"0": {"lifted_at_lower": 50, "failed_at_higher": 9},
                               "3": {"lifted_at_lower": 60, "failed_at_higher": 4}}}}
    text, = finding([run, dict(run, force=10.0)])
    assert "of 100 trials" in text and "18 fail" in text and "8 of 120" in text and "does not remove" in text
    assert "1.20-1.20x" in text
    assert finding([]) == []
    twenty = dict(run, noslip=20, seconds_per_trial={"0": 0.05, "20": 0.1},
                  reversals={"x": {"0": {"lifted_at_lower": 50, "failed_at_higher": 9},
                                   "20": {"lifted_at_lower": 55, "failed_at_higher": 0}}})
    three, other = finding([twenty, run])                  # one sentence per iteration count, fewest first
    assert three.startswith("Noslip (3 iterations") and "removes the reversals" in other and "2.00-2.00x" in other
