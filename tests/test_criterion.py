"""ROC AUC and precision/recall against hand-computed values."""
import numpy as np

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
