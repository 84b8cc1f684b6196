"""The paper's scoring maths (Bolte et al. 2019, eqs. 2-7) as pure functions.

All images are greyscale on a 0-255 scale, shaped (N, H, W) for a batch of N
frames. Rows are indexed top-down in memory; the paper's h_i counts from the
bottom, so the row weight 1 - h_i/(H-1) equals r/(H-1) for the top-down row r:
the bottom row weighs 1, the top row 0. No I/O, logging or global state here.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import cv2
import numpy as np

PIXEL_MAX = 255.0


def gaussian_kernel(k: int, sigma: float | None = None) -> np.ndarray:
    """(k,) float64 Gaussian taps summing to 1, symmetric about the kernel's middle.

    Without ``sigma`` (pixels) it follows OpenCV's default for a kernel of size k,
    sigma = 0.3 * ((k - 1) / 2 - 1) + 0.8 (k = 10: sigma = 1.85), extended to even k.
    """
    if sigma is None:
        sigma = 0.3 * ((k - 1) * 0.5 - 1) + 0.8
    x = np.arange(k, dtype=np.float64) - (k - 1) / 2.0
    g = np.exp(-(x * x) / (2 * sigma * sigma))
    return g / g.sum()


def blur(frames: np.ndarray, k: int) -> np.ndarray:
    """Separable k x k Gaussian blur of (N, H, W) frames -> float32 (N, H, W).

    k <= 1 returns the frames unchanged. For an even k (the paper uses 10) the
    kernel has no centre pixel: output pixel x averages source pixels
    x-k/2 .. x+k/2-1 (OpenCV's anchor k//2), i.e. around x-0.5, so the blurred
    image moves half a pixel down and right. Prediction and frame are blurred
    identically, so their difference is the same half-pixel-shifted error map.
    Borders reflect (OpenCV's BORDER_REFLECT_101).
    """
    frames = np.asarray(frames, dtype=np.float32)
    if k <= 1:
        return frames
    g = gaussian_kernel(k).astype(np.float32)
    out = np.empty_like(frames)
    for i, f in enumerate(frames):
        out[i] = cv2.sepFilter2D(f, cv2.CV_32F, g, g, borderType=cv2.BORDER_REFLECT_101)
    return out


def row_weights(height: int) -> np.ndarray:
    """(H,) float64 weights 1 - h/(H-1) with h counted from the bottom.

    Top row 0, bottom row 1, linear in between; a single-row image weighs 1.
    """
    if height == 1:
        return np.ones(1)
    return np.arange(height, dtype=np.float64) / (height - 1)


def patch_grid(height: int, width: int, patch: int) -> tuple[int, int]:
    """(rows, cols) of the patch grid: ceil(H/P) x ceil(W/P).

    When P does not divide a side, the last row/column of patches is smaller
    and covers only the pixels that remain; no pixel is dropped, so the patch
    sums add up to the frame sum.
    """
    return -(-height // patch), -(-width // patch)


def patch_sums(values: np.ndarray, patch: int) -> np.ndarray:
    """Sum (N, H, W) values over P x P tiles -> (N, ceil(H/P), ceil(W/P)) float64
    (accumulated in float64 whatever the input dtype)."""
    n, h, w = values.shape
    gh, gw = patch_grid(h, w, patch)
    padded = np.zeros((n, gh * patch, gw * patch), dtype=values.dtype)
    padded[:, :h, :w] = values
    return padded.reshape(n, gh, patch, gw, patch).sum(axis=(2, 4), dtype=np.float64)


def psnr(mse: np.ndarray) -> np.ndarray:
    """PSNR in dB from MSE on the 0-255 scale (paper eq. 4); inf where MSE is 0."""
    mse = np.asarray(mse, dtype=np.float64)
    with np.errstate(divide="ignore"):
        return 10.0 * np.log10(PIXEL_MAX**2 / mse)


@dataclass(frozen=True)
class FrameScores:
    """Per-frame scores for a batch of N frames (all float64 unless noted).

    eps_prime: (N,) eq. 6 on blurred frames: sum of e_rel^2 * row weight.
    patch_eps_prime: (N, gh, gw) the same sum per P x P patch.
    mse, mse_blur: (N,) D_MSE (eq. 3) without and with blur.
    psnr: (N,) dB, from the unblurred MSE.
    rel_frac: (N,) fraction of relevant pixels.
    sse_rel: (N,) sum of unblurred e^2 over relevant pixels (mask only).
    sse_rel_blur: (N,) the same on blurred frames (mask and blur, no row weight).
    eps_prime_noblur: (N,) eq. 6 without blur (mask and row weight).
    eps_prime_exposure: (N,) eq. 6 after removing a global gain and offset between
    the blurred prediction and frame (:func:`exposure_corrected_error`).
    eps_prime_soft: (N,) eq. 6 with e^2 weighted by the probability of a relevant class
    instead of the hard mask.
    eps_prime_consistent: (N,) eq. 6 on pixels relevant now and in the flow-carried
    previous frame.
    eps_prime_ignore: (N,) eq. 6 without the pixels of the user's ignore mask.
    eps_prime_auto_ignore: (N,) eq. 6 without those and the automatically found static pixels.
    eps_prime_combined: (N,) all of them: exposure-corrected e^2, consistent soft relevance,
    ignored pixels removed (the automatic ones only where ``auto_in_combined``).
    ignore_frac: (N,) fraction of pixels ignored (user mask or automatic estimate).
    eps_prime_splat: (N,) eq. 6 with the exposure correction, on the occlusion-aware flow
    prediction (``predict.splat_flow``) instead of x_hat; NaN when the predictor has none.
    The ablation columns exist so that ablations can be recomputed without a model.
    """

    eps_prime: np.ndarray
    patch_eps_prime: np.ndarray
    mse: np.ndarray
    mse_blur: np.ndarray
    psnr: np.ndarray
    rel_frac: np.ndarray
    sse_rel: np.ndarray
    sse_rel_blur: np.ndarray
    eps_prime_noblur: np.ndarray
    eps_prime_exposure: np.ndarray
    eps_prime_soft: np.ndarray
    eps_prime_consistent: np.ndarray
    eps_prime_ignore: np.ndarray
    eps_prime_auto_ignore: np.ndarray
    eps_prime_combined: np.ndarray
    ignore_frac: np.ndarray
    eps_prime_splat: np.ndarray


@dataclass(frozen=True)
class RelevanceMaps:
    """Relevance beyond the hard mask, for a batch of N frames (see :mod:`cornermine.relevance.maps`).

    soft: (N, H, W) float32 probability of a relevant class (the hard mask as 0/1 where the
    segmenter gives labels only). consistent: (N, H, W) bool, relevant now and in the
    flow-carried previous frame; consistent_soft: the same for ``soft`` (elementwise min).
    ignore_user: (H, W) or (N, H, W) bool, the ``--ignore-mask`` region, or None.
    ignore_auto: (N, H, W) bool, pixels found static relative to the camera, or None.
    auto_in_combined: whether eps_prime_combined leaves out ``ignore_auto`` (``--auto-mask``).
    """

    soft: np.ndarray
    consistent: np.ndarray
    consistent_soft: np.ndarray
    ignore_user: np.ndarray | None = None
    ignore_auto: np.ndarray | None = None
    auto_in_combined: bool = True

    @classmethod
    def hard(cls, relevant: np.ndarray) -> "RelevanceMaps":
        """The paper's hard mask in every role: no soft, consistency or ignore information."""
        soft = relevant.astype(np.float32)
        return cls(soft=soft, consistent=relevant, consistent_soft=soft)


def weighted_eps(sq: np.ndarray, weight: np.ndarray, row_w: np.ndarray) -> np.ndarray:
    """(N,) eq. 6 with a per-pixel relevance weight: sum over rows of row_w * sum_x sq * weight.

    sq: (N, H, W) squared errors; weight: (N, H, W) or (H, W), bool or float in [0, 1];
    row_w: (H,) :func:`row_weights`. Sums run in float64.
    """
    return ((sq * weight).sum(axis=2, dtype=np.float64) * row_w).sum(axis=1)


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


def score_frames(predicted: np.ndarray, actual: np.ndarray, relevant: np.ndarray,
                 blur_kernel: int, patch: int, maps: RelevanceMaps | None = None,
                 splat: np.ndarray | None = None) -> FrameScores:
    """Score predictions x_hat_t against frames x_t.

    predicted, actual: (N, H, W) grey values, 0-255 (any real dtype).
    relevant: (N, H, W) bool, True where the class is relevant (the paper's mask).
    blur_kernel: Gaussian size in pixels (0 or 1 = no blur). patch: P in pixels.
    maps: soft, consistent and ignore maps for the ablation columns; None uses the hard
    mask for each of them (their columns then equal eps_prime, or eps_prime_exposure for
    the combined one). eps_prime, its patches and the paper's other columns never use them.
    splat: (N, H, W) the occlusion-aware flow prediction for ``eps_prime_splat``, or None
    (the column is then NaN).
    """
    splat_is_prediction = splat is predicted  # --predictor flow-splat: one blur, one fit
    pred = np.asarray(predicted, dtype=np.float32)
    act = np.asarray(actual, dtype=np.float32)
    if pred.shape != act.shape or relevant.shape != act.shape or (splat is not None and splat.shape != act.shape):
        raise ValueError(f"shape mismatch: {pred.shape}, {act.shape}, {relevant.shape}")
    n, h, w = act.shape
    weights = row_weights(h)
    # Per-pixel maps are float32 (half the memory traffic of float64; a squared error of
    # at most 255^2 keeps 24 bits), every sum is accumulated in float64. Row weights are
    # applied to per-row float64 sums, so eps' itself carries no float32 weight rounding.
    # (Elementwise, not a matrix product: BLAS may sum in a batch-size-dependent order.)
    err = pred - act  # eq. 2
    pred_blur, act_blur = blur(pred, blur_kernel), blur(act, blur_kernel)
    err_blur = pred_blur - act_blur
    err_exposure = exposure_corrected_error(pred_blur, act_blur)
    sq_exposure = err_exposure * err_exposure
    sq, sq_blur = err * err, err_blur * err_blur
    rel_sq, rel_sq_blur = sq * relevant, sq_blur * relevant  # eq. 5, squared
    rows_blur = rel_sq_blur.sum(axis=2, dtype=np.float64)  # (N, H)
    rows_noblur = rel_sq.sum(axis=2, dtype=np.float64)
    mse = sq.mean(axis=(1, 2), dtype=np.float64)
    maps = maps or RelevanceMaps.hard(relevant)
    keep_user = ~maps.ignore_user if maps.ignore_user is not None else True
    keep_auto = ~maps.ignore_auto if maps.ignore_auto is not None else True
    keep_all = keep_user & keep_auto
    keep_combined = keep_all if maps.auto_in_combined else keep_user
    ignored = ~np.broadcast_to(keep_all, act.shape)
    eps_prime = (rows_blur * weights).sum(axis=1)
    return FrameScores(
        eps_prime=eps_prime,
        patch_eps_prime=patch_sums(rel_sq_blur * weights.astype(np.float32)[None, :, None], patch),
        mse=mse,
        mse_blur=sq_blur.mean(axis=(1, 2), dtype=np.float64),
        psnr=psnr(mse),
        rel_frac=relevant.mean(axis=(1, 2), dtype=np.float64),
        sse_rel=rows_noblur.sum(axis=1),
        sse_rel_blur=rows_blur.sum(axis=1),
        eps_prime_noblur=(rows_noblur * weights).sum(axis=1),
        eps_prime_exposure=weighted_eps(sq_exposure, relevant, weights),
        eps_prime_soft=weighted_eps(sq_blur, maps.soft, weights),
        eps_prime_consistent=weighted_eps(sq_blur, maps.consistent, weights),
        # Without a user mask this is eq. 6 itself, the same sums in the same order.
        eps_prime_ignore=(eps_prime.copy() if maps.ignore_user is None else
                          weighted_eps(sq_blur, relevant & keep_user, weights)),
        eps_prime_auto_ignore=weighted_eps(sq_blur, relevant & keep_all, weights),
        eps_prime_combined=weighted_eps(sq_exposure, maps.consistent_soft * keep_combined, weights),
        ignore_frac=ignored.mean(axis=(1, 2), dtype=np.float64),
        eps_prime_splat=(np.full(n, np.nan) if splat is None else
                         weighted_eps(sq_exposure, relevant, weights) if splat_is_prediction else
                         exposure_eps(blur(splat, blur_kernel), act_blur, relevant, weights)),
    )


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


def kth_values(chunks, ranks: tuple[int, ...], bins: int = 4096, max_exact: int = 1 << 20
               ) -> list[float]:
    """The order statistics ``ranks`` (0-based, ascending) of the finite values of ``chunks``.

    ``chunks()`` returns a fresh iterable of 1-D float arrays each time it is
    called (one pass over the data). Memory stays flat in the data size:
    histogram passes narrow a value range [a, b) that holds every wanted rank
    until at most ``max_exact`` values remain, which are then sorted.
    """
    ranks = tuple(sorted(ranks))
    lo, hi, n = math.inf, -math.inf, 0
    for c in chunks():
        f = np.asarray(c, dtype=np.float64)
        f = f[np.isfinite(f)]
        if len(f):
            lo, hi, n = min(lo, float(f.min())), max(hi, float(f.max())), n + len(f)
    if n == 0:
        return [math.nan] * len(ranks)
    a, b, closed, below, inside = lo, hi, True, 0, n

    def in_range(f: np.ndarray) -> np.ndarray:
        return f[(f >= a) & ((f <= b) if closed else (f < b))]

    while inside > max_exact and b > a:
        edges = np.linspace(a, b, bins + 1)
        counts = np.zeros(bins, dtype=np.int64)
        for c in chunks():
            f = np.asarray(c, dtype=np.float64)
            f = in_range(f[np.isfinite(f)])
            idx = np.clip(np.searchsorted(edges, f, side="right") - 1, 0, bins - 1)
            counts += np.bincount(idx, minlength=bins)
        cum = below + np.cumsum(counts)
        j0 = int(np.searchsorted(cum, ranks[0], side="right"))
        j1 = int(np.searchsorted(cum, ranks[-1], side="right"))
        below = below + (int(cum[j0 - 1] - below) if j0 > 0 else 0)
        inside = int(cum[j1] - below)
        closed = closed and j1 == bins - 1
        a, b = float(edges[j0]), float(edges[j1 + 1])
    vals = np.sort(np.concatenate([in_range(np.asarray(c, np.float64)) for c in chunks()] or [[]]))
    if len(vals) == 0:  # the range shrank below float resolution: one value
        return [a] * len(ranks)
    return [float(vals[min(max(r - below, 0), len(vals) - 1)]) for r in ranks]


def streaming_percentile(chunks, q: float) -> float:
    """The Q-th percentile (0..100, numpy's linear rule) of the finite values of ``chunks``
    (see :func:`kth_values`); NaN when there are none."""
    n = sum(int(np.isfinite(np.asarray(c, dtype=np.float64)).sum()) for c in chunks())
    if n == 0:
        return math.nan
    pos = q / 100.0 * (n - 1)
    k0 = int(math.floor(pos))
    k1 = min(k0 + 1, n - 1)
    v0, v1 = kth_values(chunks, (k0, k1))
    return v0 + (v1 - v0) * (pos - k0)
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
