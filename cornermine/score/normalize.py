"""Normalising a video's or a corpus' scores: min-max (the paper's eq. 7), quantile, and the
robust (median / MAD) standardisations, whole or causal; and the causal moving average."""

from __future__ import annotations

import warnings

import numpy as np


def minmax_normalize(values: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """(v - lo) / (hi - lo) (paper eq. 7); NaN stays NaN.

    When hi == lo every finite value maps to 0.0: nothing stands out.
    """
    values = np.asarray(values, dtype=np.float64)
    if not np.isfinite(hi - lo) or hi <= lo:
        return np.where(np.isnan(values), np.nan, 0.0)
    return (values - lo) / (hi - lo)


def quantile_normalize(values: np.ndarray, lo: float, q_hi: float) -> np.ndarray:
    """(v - lo) / (q_hi - lo) clipped to [0, 1]: the Q-th percentile ``q_hi`` maps to 1.

    Robust to a few extreme frames: everything at or above the percentile is 1
    and the rest keeps its spread. NaN stays NaN; q_hi <= lo maps to 0.0.
    """
    return np.clip(minmax_normalize(values, lo, q_hi), 0.0, 1.0)


MAD_TO_SIGMA = 1.4826  # MAD of a normal distribution times this is its standard deviation
MEAN_AD_TO_SIGMA = 1.2533  # the same for the mean absolute deviation, sqrt(pi / 2)


def robust_center_scale(values: np.ndarray) -> tuple[float, float]:
    """(median, robust sigma) of the finite values; NaN, NaN when there are none.

    sigma = 1.4826 * MAD; when more than half the values are equal (MAD 0) it falls
    back to 1.2533 * mean absolute deviation, and to 1 when all are equal, so that
    standardising never divides by zero.
    """
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    if not len(v):
        return np.nan, np.nan
    med = float(np.median(v))
    dev = np.abs(v - med)
    scale = MAD_TO_SIGMA * float(np.median(dev))
    if scale <= 0:
        scale = MEAN_AD_TO_SIGMA * float(dev.mean())
    return med, scale if scale > 0 else 1.0


def robust_standardize(values: np.ndarray, center: float, scale: float) -> np.ndarray:
    """(v - center) / scale: how many robust sigmas above its video's typical level
    each frame lies. NaN stays NaN."""
    return (np.asarray(values, dtype=np.float64) - center) / scale


CAUSAL_ROBUST_WINDOW = 750  # frames of past a causal robust score compares with: 30 s at 25 fps
CAUSAL_ROBUST_MIN_PAST = 2  # fewer scored frames before t: nothing is known to be unusual yet


def causal_robust_standardize(values: np.ndarray, window: int = CAUSAL_ROBUST_WINDOW,
                              min_past: int = CAUSAL_ROBUST_MIN_PAST, block: int = 2048,
                              context: int = 0) -> np.ndarray:
    """(v_t - median(P_t)) / sigma(P_t) per frame, P_t = the finite values among the
    ``window`` frames *before* t (t itself excluded), sigma as in
    :func:`robust_center_scale`. Only looks back, so an online scan can compute it.

    values: (T,) one video in frame order. NaN stays NaN; a frame with fewer than
    ``min_past`` finite values before it gets 0.0. ``context``: the first values are
    only the past of the others (not standardised, not returned): (T - context,).
    Memory: ``block`` x ``window`` floats at a time.
    """
    v = np.asarray(values, dtype=np.float64)
    n = len(v)
    out = np.zeros(n - context)
    if n == context:
        return out
    past = np.lib.stride_tricks.sliding_window_view(np.concatenate([np.full(window, np.nan), v]), window)[context:n]
    for b0 in range(0, n - context, block):
        w = past[b0:b0 + block]
        count = np.isfinite(w).sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN windows
            med = np.nanmedian(w, axis=1)
            dev = np.abs(w - med[:, None])
            scale = MAD_TO_SIGMA * np.nanmedian(dev, axis=1)
            scale = np.where(scale > 0, scale, MEAN_AD_TO_SIGMA * np.nanmean(dev, axis=1))
            scale = np.where(scale > 0, scale, 1.0)
            z = (v[context + b0:context + b0 + block] - med) / scale
        out[b0:b0 + block] = np.where(count >= min_past, z, 0.0)
    return np.where(np.isnan(v[context:]), np.nan, out)


def causal_moving_average(values: np.ndarray, window: int) -> np.ndarray:
    """Mean of the last ``window`` values (inclusive), ignoring NaN.

    values: (T,) float; window: frames (>= 1). Positions with no finite value
    in their window are NaN. Only looks back, as an online detector must.
    """
    values = np.asarray(values, dtype=np.float64)
    if window <= 1:
        return values.copy()
    finite = np.isfinite(values)
    csum = np.concatenate([[0.0], np.cumsum(np.where(finite, values, 0.0))])
    ccnt = np.concatenate([[0], np.cumsum(finite)])
    idx = np.arange(1, len(values) + 1)
    lo = np.maximum(idx - window, 0)
    total, count = csum[idx] - csum[lo], ccnt[idx] - ccnt[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        out = total / count
    return np.where(count > 0, out, np.nan)
