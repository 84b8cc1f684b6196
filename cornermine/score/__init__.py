"""The paper's scoring maths (Bolte et al. 2019, eqs. 2-7) as pure functions.

All images are greyscale on a 0-255 scale, shaped (N, H, W) for a batch of N
frames. Rows are indexed top-down in memory; the paper's h_i counts from the
bottom, so the row weight 1 - h_i/(H-1) equals r/(H-1) for the top-down row r:
the bottom row weighs 1, the top row 0. No I/O, logging or global state here.

Rooms: ``pixels`` (blur, row weights, weighted and patch sums, PSNR), ``exposure``
(the per-frame gain and offset fit), ``frames`` (:func:`score_frames`: a batch of
predictions scored into every stored column), ``normalize`` (min-max, quantile,
robust and causal robust scores, the causal moving average), ``quantiles`` (order
statistics over chunked data in flat memory). Every name is importable from here.
"""

from cornermine.score.exposure import GAIN_LIMITS, exposure_corrected_error, exposure_eps, fit_gain_offset
from cornermine.score.frames import FrameScores, RelevanceMaps, score_frames
from cornermine.score.normalize import (
    CAUSAL_ROBUST_MIN_PAST,
    CAUSAL_ROBUST_WINDOW,
    MAD_TO_SIGMA,
    MEAN_AD_TO_SIGMA,
    causal_moving_average,
    causal_robust_standardize,
    floored_sigma,
    minmax_normalize,
    quantile_normalize,
    robust_center_scale,
    robust_spread,
    robust_standardize,
    sigma_floor,
)
from cornermine.score.pixels import (
    PIXEL_MAX,
    blur,
    gaussian_kernel,
    patch_grid,
    patch_sums,
    psnr,
    row_weights,
    weighted_eps,
)
from cornermine.score.quantiles import kth_values, streaming_percentile

__all__ = [
    "CAUSAL_ROBUST_MIN_PAST",
    "CAUSAL_ROBUST_WINDOW",
    "GAIN_LIMITS",
    "MAD_TO_SIGMA",
    "MEAN_AD_TO_SIGMA",
    "PIXEL_MAX",
    "FrameScores",
    "RelevanceMaps",
    "blur",
    "causal_moving_average",
    "causal_robust_standardize",
    "exposure_corrected_error",
    "exposure_eps",
    "fit_gain_offset",
    "gaussian_kernel",
    "kth_values",
    "minmax_normalize",
    "patch_grid",
    "patch_sums",
    "psnr",
    "quantile_normalize",
    "floored_sigma",
    "robust_center_scale",
    "robust_spread",
    "sigma_floor",
    "robust_standardize",
    "row_weights",
    "score_frames",
    "streaming_percentile",
    "weighted_eps",
]
