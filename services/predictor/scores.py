"""Slip-class scores (§3.5, eq. 12-14), one rule for both the model cards and the evaluation.

Undefined scores (no slip frame in the test set, or no frame at all) are NaN here; a model card
stores them as None (JSON has no NaN) and tables show them as "-".
"""

from __future__ import annotations

import math

import numpy as np


def confusion_counts(y_true: np.ndarray, y_pred: np.ndarray) -> dict[str, int]:
    """tp, fp, fn, tn of the slip class (1)."""
    t, p = np.asarray(y_true) == 1, np.asarray(y_pred) == 1
    if t.shape != p.shape:
        raise ValueError(f"y_true {t.shape} and y_pred {p.shape} differ in shape")
    return {
        "tp": int(np.sum(t & p)),
        "fp": int(np.sum(~t & p)),
        "fn": int(np.sum(t & ~p)),
        "tn": int(np.sum(~t & ~p)),
    }


def slip_scores(tp: int, fp: int, fn: int, tn: int) -> dict[str, float]:
    """Precision (eq. 13), recall (eq. 14), F-score (eq. 12), accuracy and slip fraction.

    With no slip frame in the test set, recall, precision and F are undefined (NaN). A classifier
    that never says slip on a set with slip gets precision 0 and F 0 (the paper's point about
    accuracy: labelling everything not-slip scores 1 - slip fraction).
    """
    n, pos = tp + fp + fn + tn, tp + fn
    nan = math.nan
    return {
        "precision": nan if pos == 0 else (tp / (tp + fp) if tp + fp else 0.0),
        "recall": nan if pos == 0 else tp / pos,
        "f1": nan if pos == 0 else 2 * tp / (2 * tp + fp + fn),
        "accuracy": nan if n == 0 else (tp + tn) / n,
        "slip_fraction": nan if n == 0 else pos / n,
    }


def scores_of(y_true: np.ndarray, y_pred: np.ndarray) -> dict[str, float]:
    """`slip_scores` of the confusion counts of labels against predictions."""
    return slip_scores(**confusion_counts(y_true, y_pred))


def card_value(score: float) -> float | None:
    """A score as a model card stores it: None where it is undefined (NaN)."""
    return None if math.isnan(score) else score


def shown(score: float | None, digits: int = 3) -> str:
    """A score for a table: fixed digits, "-" where undefined."""
    return "-" if score is None or math.isnan(score) else f"{score:.{digits}f}"
