"""Scoring a batch of predictions against its frames: :func:`score_frames` and the columns
it returns (:class:`FrameScores`), with the relevance maps of its ablation columns."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cornermine.score.exposure import exposure_corrected_error, exposure_eps
from cornermine.score.pixels import blur, patch_sums, psnr, row_weights, weighted_eps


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
    def hard(cls, relevant: np.ndarray) -> RelevanceMaps:
        """The paper's hard mask in every role: no soft, consistency or ignore information."""
        soft = relevant.astype(np.float32)
        return cls(soft=soft, consistent=relevant, consistent_soft=soft)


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
