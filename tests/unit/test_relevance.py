"""Soft, temporally consistent relevance and ignored pixels: the maths, hand-computed."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from cornermine.relevance.maps import (
    consistent,
    frame_change,
    ignored_now,
    labels_and_relevant_probability,
    relevant_probability,
    scene_moves,
    static_pixels,
    update_change_rate,
    warp_to_current,
)
from cornermine.score import (
    RelevanceMaps,
    exposure_corrected_error,
    row_weights,
    score_frames,
    weighted_eps,
)


def test_relevant_probability_is_the_softmax_mass_on_the_relevant_outputs():
    # pixel 0: logits 0, 0, 0 -> 1/3 each; pixel 1: 0, ln 2, ln 5 -> 1/8, 2/8, 5/8
    logits = np.array([[0.0, 0.0], [0.0, math.log(2)], [0.0, math.log(5)]]).reshape(1, 3, 1, 2)
    p = relevant_probability(logits, np.array([False, True, True]))
    assert p.shape == (1, 1, 2) and p.dtype == np.float32
    np.testing.assert_allclose(p[0, 0], [2 / 3, 7 / 8], rtol=1e-6)
    # huge logits do not overflow: 1000, 1000, 0 -> 1/2, 1/2, ~0
    big = np.array([1000.0, 1000.0, 0.0]).reshape(1, 3, 1, 1)
    assert relevant_probability(big, np.array([True, False, False]))[0, 0, 0] == pytest.approx(0.5)


def test_labels_are_the_first_maximum_as_torch_argmax_gives():
    # pixel 0: outputs 1 and 2 tie at 3 -> 1 (the first); pixel 1: output 0 alone at 5
    scores = np.array([[1.0, 5.0], [3.0, 0.0], [3.0, 2.0]], np.float32).reshape(1, 3, 1, 2)
    idx, prob = labels_and_relevant_probability(scores, None)
    assert idx.dtype == np.uint8 and idx.tolist() == [[[1, 0]]] and prob is None
    rng = np.random.default_rng(0)
    many = rng.integers(-3, 4, size=(2, 19, 8, 16)).astype(np.float32)  # many ties
    idx, prob = labels_and_relevant_probability(many, np.arange(19) >= 11)
    np.testing.assert_array_equal(idx, torch.from_numpy(many).argmax(dim=1).numpy())
    softmax = torch.softmax(torch.from_numpy(many), dim=1).numpy()
    np.testing.assert_allclose(prob, softmax[:, 11:].sum(axis=1), rtol=1e-5)


def test_summed_softmax_maps_of_several_scales_are_averaged():
    summed = np.array([0.5, 1.0, 0.5]).reshape(1, 3, 1, 1)  # two scales' softmax maps added
    p = relevant_probability(summed, np.array([False, True, True]), logits=False, n_summed=2)
    assert p[0, 0, 0] == pytest.approx(0.75)


def test_warp_carries_masks_by_nearest_and_probabilities_bilinearly():
    values = np.tile(np.array([0.0, 1.0, 2.0, 3.0], np.float32), (2, 1))
    flow = np.zeros((2, 4, 2), np.float32)
    flow[..., 0] = -0.5  # every pixel was half a pixel to the left a frame ago
    np.testing.assert_allclose(warp_to_current(values, flow, nearest=False)[0],
                               [0.0, 0.5, 1.5, 2.5])  # x = 0 samples the replicated border
    mask = np.zeros((2, 4), bool)
    mask[:, 1] = True
    flow[..., 0] = -1.0
    out = warp_to_current(mask, flow, nearest=True)
    assert out.dtype == bool and out[0].tolist() == [False, False, True, False]


def test_consistency_is_and_for_masks_and_min_for_probabilities():
    a, b = np.array([True, True, False]), np.array([True, False, False])
    assert consistent(a, b).tolist() == [True, False, False]
    np.testing.assert_allclose(consistent(np.array([0.9, 0.6]), np.array([0.1, 0.6])), [0.1, 0.6])


def _err_frames():
    """3 rows x 2 columns, x_hat = 0 and x = 2 everywhere, no blur: e^2 = 4 per pixel;
    row weights (top-down) 0, 0.5, 1."""
    return np.zeros((1, 3, 2)), np.full((1, 3, 2), 2.0)


def test_the_new_columns_by_hand():
    pred, act = _err_frames()
    hard = np.zeros((1, 3, 2), bool)
    hard[0, 2] = True  # the bottom row is relevant
    cons = np.zeros((1, 3, 2), bool)
    cons[0, 2, 0] = True  # only its left pixel was relevant a frame ago as well
    user = np.zeros((3, 2), bool)
    user[2, 1] = True  # the user ignores the bottom right pixel
    auto = np.zeros((1, 3, 2), bool)
    auto[0, 2, 0] = True  # and the estimate the bottom left one
    maps = RelevanceMaps(soft=np.full((1, 3, 2), 0.5, np.float32), consistent=cons,
                         consistent_soft=np.full((1, 3, 2), 0.5, np.float32),
                         ignore_user=user, ignore_auto=auto)
    s = score_frames(pred, act, hard, blur_kernel=0, patch=2, maps=maps)
    assert s.eps_prime[0] == pytest.approx(4 * 2 * 1.0)  # the paper's: 2 bottom pixels
    assert s.eps_prime_soft[0] == pytest.approx(4 * 0.5 * 2 * (0 + 0.5 + 1))  # = 6
    assert s.eps_prime_consistent[0] == pytest.approx(4.0)
    assert s.eps_prime_ignore[0] == pytest.approx(4.0)  # bottom left is left
    assert s.eps_prime_auto_ignore[0] == pytest.approx(0.0)  # nothing is left
    assert s.ignore_frac[0] == pytest.approx(2 / 6)
    # x = 2 is x_hat + 2 exactly: the exposure fit removes the whole error
    assert s.eps_prime_exposure[0] == pytest.approx(0.0) == s.eps_prime_combined[0]


def test_combined_uses_exposure_error_soft_consistent_weights_and_the_ignore_masks():
    rng = np.random.default_rng(0)
    pred, act = rng.uniform(0, 255, (2, 8, 8)), rng.uniform(0, 255, (2, 8, 8))
    hard = np.ones((2, 8, 8), bool)
    plain = score_frames(pred, act, hard, blur_kernel=0, patch=4)
    # without maps every new column is the paper's (or, combined, the exposure-corrected) eps'
    for col in ("eps_prime_soft", "eps_prime_consistent", "eps_prime_ignore",
                "eps_prime_auto_ignore"):
        np.testing.assert_array_equal(getattr(plain, col), plain.eps_prime)
    np.testing.assert_allclose(plain.eps_prime_combined, plain.eps_prime_exposure)
    half = np.full((2, 8, 8), 0.5, np.float32)
    auto = np.zeros((2, 8, 8), bool)
    auto[:, 4:] = True  # the bottom half
    for on in (True, False):
        maps = RelevanceMaps(soft=half, consistent=hard, consistent_soft=half, ignore_auto=auto,
                             auto_in_combined=on)
        s = score_frames(pred, act, hard, blur_kernel=0, patch=4, maps=maps)
        e = exposure_corrected_error(pred, act)
        keep = ~auto if on else np.ones_like(auto)
        np.testing.assert_allclose(s.eps_prime_combined, weighted_eps(e * e, 0.5 * keep,
                                                                      row_weights(8)))
    # off: half of every pixel's exposure-corrected error counts, i.e. half of that column
    np.testing.assert_allclose(s.eps_prime_combined, 0.5 * plain.eps_prime_exposure)


def test_weighted_eps_by_hand():
    sq = np.array([[[1.0, 2.0], [3.0, 4.0]]])
    # rows weigh 0 (top) and 1 (bottom): 3 * 1 + 4 * 0.5
    assert weighted_eps(sq, np.array([[1.0, 1.0], [1.0, 0.5]]), np.array([0.0, 1.0]))[0] == 5.0


def test_frame_change_threshold_is_strict():
    prev = np.full((1, 3), 100, np.uint8)
    cur = np.array([[104, 105, 95]], np.uint8)
    assert frame_change(prev, cur).tolist() == [[False, True, True]]


def test_scene_moves_counts_changed_cells():
    changed = np.zeros((4, 4), bool)
    changed[:2, :2] = True  # one of four 2x2 cells fully changed
    assert not scene_moves(changed, grid=(2, 2), cell_share=0.2, moving_share=0.5)
    changed[2:, 2:] = True  # two of four
    assert scene_moves(changed, grid=(2, 2), cell_share=0.2, moving_share=0.5)
    assert not scene_moves(np.zeros((8, 16), bool))  # ego car stopped: nothing changes


def test_change_rate_is_an_exponential_average():
    rate = np.ones((1, 2), np.float32)
    rate = update_change_rate(rate, np.array([[False, True]]), alpha=0.1)
    np.testing.assert_allclose(rate, [[0.9, 1.0]])
    rate = update_change_rate(rate, np.array([[False, False]]), alpha=0.1)
    np.testing.assert_allclose(rate, [[0.81, 0.9]])


def test_static_pixels_drops_speckles_and_small_regions():
    rate = np.ones((20, 20), np.float32)
    rate[14:, :] = 0.0  # a 6 x 20 static band at the bottom (a hood)
    rate[3, 3] = 0.0  # one static pixel of textureless sky: removed by the opening
    rate[5:8, 10:13] = 0.0  # 9 pixels: kept at min_region 0.02 (8 px), dropped at 0.03
    got = static_pixels(rate, max_rate=0.2, min_region=0.02)
    assert got[14:].all() and not got[3, 3] and got[5:8, 10:13].all() and got.sum() == 129
    assert static_pixels(rate, max_rate=0.2, min_region=0.03).sum() == 120


def test_ignored_now_keeps_whatever_changes_and_its_neighbours():
    static = np.ones((5, 5), bool)
    changed = np.zeros((5, 5), bool)
    changed[2, 2] = True  # something appears over the static region
    got = ignored_now(static, changed)
    assert not got[1:4, 1:4].any() and got.sum() == 25 - 9
