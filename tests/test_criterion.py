"""ROC AUC and precision/recall against hand-computed values."""
import numpy as np
import pytest

from opgrasp.experiments.criterion import best_precision_threshold, binned_success, precision_recall, roc_auc


def test_auc_of_a_perfect_a_reversed_and_a_tied_score():
    pos = np.array([0, 0, 1, 1], bool)
    assert roc_auc([1, 2, 3, 4], pos) == 1.0
    assert roc_auc([4, 3, 2, 1], pos) == 0.0
    assert roc_auc([1, 1, 1, 1], pos) == 0.5
    assert roc_auc([1, 3, 2, 4], pos) == 0.75          # 3 of 4 (pos, neg) pairs ordered
    assert roc_auc([1, 2], np.array([1, 1], bool)) is None


def test_precision_recall_and_best_threshold():
    score = np.array([0.1, 0.4, 0.5, 0.8, 0.9])
    pos = np.array([0, 1, 0, 1, 1], bool)
    pr = precision_recall(score, pos, 0.5)
    assert pr["predicted"] == 3 and pr["true_positive"] == 2
    assert abs(pr["precision"] - 2 / 3) < 1e-12 and abs(pr["recall"] - 2 / 3) < 1e-12
    best = best_precision_threshold(score, pos, min_recall=0.6)
    assert best["threshold"] == 0.8 and best["precision"] == 1.0


def test_binned_success_counts():
    rows = binned_success([0.05, 0.1, 0.95], [1, 0, 1], bins=2)
    assert [r["count"] for r in rows] == [2, 1]
    assert rows[0]["success"] == 0.5 and rows[1]["success"] == 1.0


def test_torque_and_pull_ratio_on_known_numbers():
    from opgrasp.experiments.criterion import GRAVITY, pull_ratio, torque_ratio
    # 0.5 * 10 N * (0.01 + 0.01) m over 0.2 kg * g * 0.05 m
    assert torque_ratio(0.5, 10.0, 0.02, 0.2, 0.05) == pytest.approx(0.1 / (0.2 * GRAVITY * 0.05))
    assert torque_ratio(0.5, 10.0, 0.02, 0.2, 0.0) == pytest.approx(0.1 / 1e-6)     # through the COM: floored
    assert pull_ratio(0.5, 10.0, 1.0) == pytest.approx(10.0 / GRAVITY)
    # doubling the mass halves both; the ratio is 1 exactly where the margin is 0
    assert torque_ratio(0.5, 10.0, 0.02, 0.4, 0.05) == pytest.approx(torque_ratio(0.5, 10.0, 0.02, 0.2, 0.05) / 2)
    assert torque_ratio(1.0, 1.0, GRAVITY, 1.0, 1.0) == pytest.approx(1.0)


def test_pose_ceiling_is_the_pose_success_rate():
    from opgrasp.experiments.criterion import pose_ceiling_auc
    poses = np.array(["a", "a", "b", "b", "c", "c"])
    assert pose_ceiling_auc(poses, np.array([1, 1, 0, 0, 1, 1], bool)) == 1.0      # trials of a pose agree
    # pose b half lifts: of the 9 (lifted, failed) pairs only b's own two trials tie (rate 0.5 each)
    assert pose_ceiling_auc(poses, np.array([1, 1, 1, 0, 0, 0], bool)) == pytest.approx(8.5 / 9)


def test_leave_one_group_out_never_sees_the_held_out_group():
    from opgrasp.experiments.criterion import leave_one_group_out
    groups = np.repeat(["a", "b", "c"], 4)
    x = np.arange(12.0)[:, None]
    y = np.array([0, 0, 1, 1] * 3, bool)
    seen = []

    def fit(xt, yt):
        seen.append(set(xt[:, 0].astype(int) // 4))
        return float(xt.mean())

    scores = leave_one_group_out(x, y, groups, fit, lambda mean, xs: xs[:, 0] - mean)
    assert seen == [{1, 2}, {0, 2}, {0, 1}]                        # each fit: the other two groups only
    assert scores[:4] == pytest.approx(np.arange(4.0) - 7.5)        # group a scored by the mean of b and c
    one = leave_one_group_out(x, np.array([1] * 8 + [0] * 4, bool), groups, fit, lambda m, xs: xs[:, 0])
    assert np.isnan(one[8:]).all() and not np.isnan(one[:8]).any()  # without c, a and b lift only
