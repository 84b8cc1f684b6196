"""Exposure-robust error and robust (median/MAD) normalisation, with hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

from cornermine.evaluation.ablations import minmax_by_video
from cornermine.score import (
    exposure_corrected_error,
    fit_gain_offset,
    robust_center_scale,
    robust_standardize,
    score_frames,
)

P = np.array([[[0.0, 1.0], [2.0, 3.0]]])  # mean 1.5, variance 1.25


def test_gain_and_offset_are_the_least_squares_fit():
    a, b = fit_gain_offset(P, 2 * P + 5)
    assert a == pytest.approx([2.0]) and b == pytest.approx([5.0])
    assert np.abs(exposure_corrected_error(P, 2 * P + 5)).max() == pytest.approx(0.0, abs=1e-12)


def test_the_gain_is_clipped_and_a_flat_prediction_keeps_gain_one():
    a, b = fit_gain_offset(P, 10 * P)  # true gain 10 -> 3; b = 15 - 3 * 1.5
    assert a == pytest.approx([3.0]) and b == pytest.approx([10.5])
    flat = np.full((1, 2, 2), 4.0)
    a, b = fit_gain_offset(flat, np.array([[[1.0, 2.0], [3.0, 4.0]]]))
    assert a == pytest.approx([1.0]) and b == pytest.approx([2.5 - 4.0])


def _scene(h=64, w=64, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(40, 200, (1, h, w))


def test_a_uniform_exposure_change_scores_zero_but_a_new_object_does_not():
    x_hat = _scene()
    relevant = np.ones(x_hat.shape, dtype=bool)
    brighter = np.clip(x_hat * 1.2 + 15, 0, 255)
    s = score_frames(x_hat, brighter, relevant, blur_kernel=10, patch=32)
    assert s.eps_prime[0] > 1e5 and s.eps_prime_exposure[0] == pytest.approx(0.0, abs=1e-6)
    obj = x_hat.copy()
    obj[0, 40:56, 20:36] = 250.0  # a bright object low in the image
    s = score_frames(x_hat, obj, relevant, blur_kernel=10, patch=32)
    assert s.eps_prime_exposure[0] > 0.5 * s.eps_prime[0] > 0


def test_robust_center_and_scale():
    # median 3; |dev| = 2 1 0 1 97 -> MAD 1 -> sigma 1.4826
    assert robust_center_scale(np.array([1, 2, 3, 4, 100, np.nan])) == pytest.approx((3.0, 1.4826))
    # MAD 0 (most values equal): mean absolute deviation 1 -> 1.2533
    assert robust_center_scale(np.array([5.0, 5, 5, 9])) == pytest.approx((5.0, 1.2533))
    assert robust_center_scale(np.array([2.0, 2.0])) == (2.0, 1.0)
    c, s = robust_center_scale(np.array([np.nan]))
    assert np.isnan(c) and np.isnan(s)
    np.testing.assert_allclose(robust_standardize(np.array([3.0, 6.0, np.nan]), 3.0, 1.5),
                               [0.0, 2.0, np.nan])


def test_robust_normalisation_ranks_within_each_video():
    # a: 1 2 3 4 100 -> z = (v - 3) / 1.4826; b: 10 20 30 -> z = (v - 20) / 14.826
    v = np.array([1, 2, 3, 4, 100, 10, 20, 30], dtype=float)
    video = np.array(list("aaaaabbb"))
    z = np.array([-2, -1, 0, 1, 97]) / 1.4826
    zb = np.array([-10, 0, 10]) / 14.826
    lo, hi = z.min(), z.max()
    expected = (np.concatenate([z, zb]) - lo) / (hi - lo)
    np.testing.assert_allclose(minmax_by_video(v, video, "robust"), expected)
    # b's peak (30, a third of a's level) ranks above a's ordinary frame 4 only per video:
    out = minmax_by_video(v, video, "robust")
    assert out[7] == pytest.approx(out[3])  # both one robust sigma-step above their median
