"""Frame-level detection metrics as pure functions (arrays in, numbers out): ROC AUC, AP,
FAR / FRR at theta, and theta at a target FAR.

A frame is *flagged* at theta when ``score > theta`` (strictly), the same rule as
``cornermine export --threshold``, so a theta chosen here on validation data
selects exactly the frames it was measured on:

* FAR(theta) = fraction of negative frames with score > theta;
* FRR(theta) = fraction of positive frames with score <= theta.

ROC AUC and average precision come from scikit-learn (``roc_auc_score``,
``average_precision_score``, ``roc_curve``); both depend only on the ranking,
so for ``normalize="corpus"`` they equal those of the raw eps'. Per-video
normalisation changes the ranking across videos, and so do the numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cornermine.errors import UsageError


def _xy(scores: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    s, t = np.asarray(scores, dtype=np.float64), np.asarray(y, dtype=bool)
    if s.shape != t.shape or s.ndim != 1:
        raise ValueError(f"scores and labels must be (N,) arrays, got {s.shape} and {t.shape}")
    return s, t


def roc_auc(scores: np.ndarray, y: np.ndarray) -> float:
    """Frame-level ROC AUC; NaN when only one class is present."""
    from sklearn.metrics import roc_auc_score

    s, t = _xy(scores, y)
    if t.all() or not t.any():
        return math.nan
    return float(roc_auc_score(t, s))


def average_precision(scores: np.ndarray, y: np.ndarray) -> float:
    """Frame-level average precision (area under the precision-recall steps); NaN
    without positives."""
    from sklearn.metrics import average_precision_score

    s, t = _xy(scores, y)
    if not t.any():
        return math.nan
    return float(average_precision_score(t, s))


def far_frr(scores: np.ndarray, y: np.ndarray, theta: float) -> tuple[float, float]:
    """(FAR, FRR) at ``theta``: negatives with score > theta, positives with score <= theta.

    Each is NaN when its class is empty.
    """
    s, t = _xy(scores, y)
    neg, pos = s[~t], s[t]
    far = float(np.mean(neg > theta)) if len(neg) else math.nan
    frr = float(np.mean(pos <= theta)) if len(pos) else math.nan
    return far, frr


@dataclass(frozen=True)
class OperatingPoint:
    """A threshold and the FAR and FRR it gives (fractions of frames)."""

    theta: float
    far: float
    frr: float


def theta_at_far(scores: np.ndarray, y: np.ndarray, target_far: float) -> OperatingPoint:
    """The smallest theta whose FAR does not exceed ``target_far``.

    With m = floor(target_far * n_negative), that is the (m+1)-th largest
    negative score: at most m negatives lie strictly above it, and any smaller
    theta lets m+1 through. Being the smallest such theta, it has the lowest
    FRR. With m >= n_negative every theta works, and the lowest score is used.
    """
    s, t = _xy(scores, y)
    if not (0.0 <= target_far < 1.0):
        raise UsageError(f"--target-far must lie in [0, 1), got {target_far}")
    neg = np.sort(s[~t])[::-1]
    if not len(neg):
        return OperatingPoint(math.nan, math.nan, math.nan)
    m = int(math.floor(target_far * len(neg) + 1e-9))
    theta = float(neg[m]) if m < len(neg) else float(s.min())
    return OperatingPoint(theta, *far_frr(s, t, theta))
