"""Statistics of the contact-area criterion against simulated lift success: ROC AUC, precision/recall."""
from __future__ import annotations

import numpy as np
from scipy.stats import rankdata


def roc_auc(score, positive) -> float | None:
    """Area under the ROC curve (Mann-Whitney U / (n_pos n_neg)); None when one class is empty."""
    score = np.asarray(score, dtype=float)
    positive = np.asarray(positive, dtype=bool)
    n_pos, n_neg = int(positive.sum()), int((~positive).sum())
    if n_pos == 0 or n_neg == 0:
        return None
    ranks = rankdata(score)
    return float((ranks[positive].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def precision_recall(score, positive, threshold: float) -> dict:
    """Precision and recall of 'score >= threshold' as a prediction of `positive`."""
    score, positive = np.asarray(score, dtype=float), np.asarray(positive, dtype=bool)
    predicted = score >= threshold
    tp = int((predicted & positive).sum())
    return {"threshold": float(threshold), "predicted": int(predicted.sum()), "true_positive": tp,
            "precision": tp / predicted.sum() if predicted.any() else None,
            "recall": tp / positive.sum() if positive.any() else None}


def best_precision_threshold(score, positive, min_recall: float = 0.8) -> dict | None:
    """The threshold with the highest precision among those keeping recall >= `min_recall`."""
    score, positive = np.asarray(score, dtype=float), np.asarray(positive, dtype=bool)
    best = None
    for t in np.unique(score):
        pr = precision_recall(score, positive, t)
        if pr["recall"] is None or pr["recall"] < min_recall or pr["precision"] is None:
            continue
        if best is None or pr["precision"] > best["precision"] + 1e-12:
            best = pr
    return best


def binned_success(fraction, success, bins: int = 8) -> list[dict]:
    """Success rate per equal-width bin of `fraction` in [0, 1], with counts."""
    fraction, success = np.asarray(fraction, dtype=float), np.asarray(success, dtype=float)
    edges = np.linspace(0, 1, bins + 1)
    idx = np.clip(np.digitize(fraction, edges) - 1, 0, bins - 1)
    return [{"from": float(edges[b]), "to": float(edges[b + 1]), "count": int((idx == b).sum()),
             "success": float(success[idx == b].mean()) if (idx == b).any() else None} for b in range(bins)]


def bootstrap_auc(score, positive, groups, resamples: int, rng: np.random.Generator,
                  level: float = 0.95) -> tuple[float | None, float | None]:
    """Percentile interval of the ROC AUC under a cluster bootstrap: whole groups (objects) are
    resampled with replacement, so trials of one object count as one piece of evidence."""
    score, positive, groups = np.asarray(score, float), np.asarray(positive, bool), np.asarray(groups)
    names, inverse = np.unique(groups, return_inverse=True)
    members = [np.flatnonzero(inverse == g) for g in range(len(names))]
    values = []
    for _ in range(int(resamples)):
        idx = np.concatenate([members[g] for g in rng.integers(0, len(names), len(names))])
        auc = roc_auc(score[idx], positive[idx])
        if auc is not None:
            values.append(auc)
    if len(values) < max(10, resamples // 10):
        return None, None
    tail = (1 - level) / 2 * 100
    return float(np.percentile(values, tail)), float(np.percentile(values, 100 - tail))


# ---------------------------------------------------------------- dimensionless holding predictors (issue 10)

GRAVITY = 9.81          # m/s^2
TORQUE_FLOOR = 1e-6     # N m: gravity torque of a grasp through the centre of mass (d = 0) counts as this


def torque_ratio(mu, force, radius_sum, mass, lever):
    """The pads' friction torque about the closing axis over gravity's torque about it,
    mu F (r0 + r1) / (m g d): > 1 where friction can hold the object from turning (a
    dimensionless form of the torque margin; d = 0 is floored at `TORQUE_FLOOR`)."""
    grav = np.maximum(np.asarray(mass, float) * GRAVITY * np.asarray(lever, float), TORQUE_FLOOR)
    return np.asarray(mu, float) * np.asarray(force, float) * np.asarray(radius_sum, float) / grav


def pull_ratio(mu, force, mass):
    """The pads' friction force over the weight, 2 mu F / (m g): > 1 where friction can carry it."""
    return 2 * np.asarray(mu, float) * np.asarray(force, float) / (np.asarray(mass, float) * GRAVITY)


def pose_ceiling_auc(pose_keys, positive, leave_one_out: bool = False) -> float | None:
    """ROC AUC of each trial's pose success rate: what a predictor that knows only the nominal
    pose could reach when the trials of one pose share their outcomes. In sample (the trial's own
    outcome counted in its score) this is optimistic; `leave_one_out` scores each trial by the
    other trials of its pose only (trials alone in their pose are left out)."""
    pose_keys, positive = np.asarray(pose_keys), np.asarray(positive, bool)
    _, inverse = np.unique(pose_keys, return_inverse=True)
    count, lifted = np.bincount(inverse)[inverse], np.bincount(inverse, positive)[inverse]
    if not leave_one_out:
        return roc_auc(lifted / count, positive)
    keep = count > 1
    return roc_auc(((lifted - positive) / np.maximum(count - 1, 1))[keep], positive[keep])


def pose_agreement(pose_keys, positive) -> float:
    """Fraction of poses whose trials all share one outcome."""
    pose_keys, positive = np.asarray(pose_keys), np.asarray(positive, bool)
    _, inverse = np.unique(pose_keys, return_inverse=True)
    rate = np.bincount(inverse, positive) / np.bincount(inverse)
    return float(np.mean((rate == 0) | (rate == 1)))


def leave_one_group_out(x, positive, groups, fit, predict) -> np.ndarray:
    """Held-out scores: each group's rows scored by a model fitted on the other groups only
    (NaN where the other groups hold one class). fit(x, y) -> model; predict(model, x) -> scores."""
    x, positive, groups = np.asarray(x, float), np.asarray(positive, bool), np.asarray(groups)
    out = np.full(len(positive), np.nan)
    for g in np.unique(groups):
        test = groups == g
        if positive[~test].all() or not positive[~test].any():
            continue
        out[test] = predict(fit(x[~test], positive[~test]), x[test])
    return out
