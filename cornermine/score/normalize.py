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


def robust_spread(values: np.ndarray) -> tuple[float, float, float]:
    """(median, MAD sigma, robust sigma) of the finite values; NaN x 3 when there are none.

    MAD sigma = 1.4826 * MAD, 0 when more than half the values are equal. The robust
    sigma is the MAD sigma, or where that is 0, 1.2533 * mean absolute deviation, and 1
    when all values are equal, so that standardising never divides by zero.
    """
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    if not len(v):
        return np.nan, np.nan, np.nan
    med = float(np.median(v))
    dev = np.abs(v - med)
    mad_sigma = MAD_TO_SIGMA * float(np.median(dev))
    scale = mad_sigma if mad_sigma > 0 else MEAN_AD_TO_SIGMA * float(dev.mean())
    return med, mad_sigma, scale if scale > 0 else 1.0


def robust_center_scale(values: np.ndarray) -> tuple[float, float]:
    """(median, robust sigma) of the finite values (:func:`robust_spread`); NaN, NaN
    when there are none."""
    med, _, scale = robust_spread(values)
    return med, scale


def sigma_floor(mad_sigmas: np.ndarray) -> float:
    """The corpus' typical spread: the median of the MAD sigmas (K,) of its videos (or
    groups) that have one (finite, > 0); NaN when none has.

    A video whose MAD is 0 (more than half its frames alike: a static camera) has no
    spread of its own to measure change against; its mean-absolute-deviation fallback
    can turn one codec blip into a large z. Its sigma is at least this floor
    (:func:`floored_sigma`), so that it cannot rank a blip above a change as large as
    the typical variation of the other videos.
    """
    s = np.asarray(mad_sigmas, dtype=np.float64)
    s = s[np.isfinite(s) & (s > 0)]
    return float(np.median(s)) if len(s) else np.nan


def floored_sigma(mad_sigma: float, scale: float, floor: float) -> float:
    """The sigma to standardise with: ``scale`` (:func:`robust_spread`), raised to
    ``floor`` (:func:`sigma_floor`) where the MAD sigma is 0 and the floor is larger."""
    if mad_sigma == 0 and np.isfinite(floor) and floor > scale:
        return float(floor)
    return scale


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
