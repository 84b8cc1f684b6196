"""The exposure correction: one least-squares gain and offset per frame between prediction
and frame, so that a global brightness or contrast change gives no error."""

from __future__ import annotations

import numpy as np

from cornermine.score.pixels import weighted_eps

GAIN_LIMITS = (1 / 3, 3.0)  # a fitted gain outside this range is not an exposure change


def _working_dtype(*arrays: np.ndarray) -> np.dtype:
    """float32 for float32 or integer images, float64 when any input is float64."""
    return np.result_type(*(np.asarray(a).dtype for a in arrays), np.float32)


def fit_gain_offset(predicted: np.ndarray, actual: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame least-squares gain a and offset b such that a * predicted + b ~ actual.

    predicted, actual: (N, H, W) grey values. Returns (N,) a and (N,) b, float64:
    a = cov(x_hat, x) / var(x_hat), b = mean(x) - a * mean(x_hat), with a clipped to
    GAIN_LIMITS (and 1 where the prediction is flat), so that a frame that is mostly a
    new object is not explained away by an absurd gain. Float32 images are worked on in
    float32 with every mean accumulated in float64 (a deviation of at most 255 squares to
    at most 65,025, within float32's 24 bits): the same a and b to about 1e-7, at half the
    memory traffic of a float64 copy.
    """
    n = predicted.shape[0]
    dtype = _working_dtype(predicted, actual)
    p = np.asarray(predicted, dtype=dtype).reshape(n, -1)
    x = np.asarray(actual, dtype=dtype).reshape(n, -1)
    pm, xm = p.mean(axis=1, dtype=np.float64), x.mean(axis=1, dtype=np.float64)
    dp = p - pm[:, None].astype(dtype)
    var = (dp * dp).mean(axis=1, dtype=np.float64)
    cov = (dp * (x - xm[:, None].astype(dtype))).mean(axis=1, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        a = np.where(var > 1e-12, cov / np.where(var > 1e-12, var, 1.0), 1.0)
    a = np.clip(a, *GAIN_LIMITS)
    return a, xm - a * pm


def exposure_corrected_error(predicted: np.ndarray, actual: np.ndarray) -> np.ndarray:
    """e_t after removing a global exposure change: a * x_hat + b - x, (N, H, W), float32
    for float32 (or integer) frames, float64 for float64 ones.

    A uniform brightness or contrast change between prediction and frame (tunnel
    exit, flare, auto-exposure) then gives no error; a new object still does,
    since one gain and offset cannot explain a local change.
    """
    a, b = fit_gain_offset(predicted, actual)
    dtype = _working_dtype(predicted, actual)
    p = np.asarray(predicted, dtype=dtype)
    err = a.astype(dtype)[:, None, None] * p
    err += b.astype(dtype)[:, None, None]
    err -= np.asarray(actual, dtype=dtype)
    return err


def exposure_eps(predicted_blur: np.ndarray, actual_blur: np.ndarray, weight: np.ndarray,
                 row_w: np.ndarray) -> np.ndarray:
    """(N,) eq. 6 on blurred (N, H, W) frames after the exposure correction
    (:func:`exposure_corrected_error`), with relevance ``weight`` as :func:`weighted_eps`."""
    err = exposure_corrected_error(predicted_blur, actual_blur)
    return weighted_eps(err * err, weight, row_w)
