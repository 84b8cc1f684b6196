"""The paper's maths on hand-computed values."""

import numpy as np
import pytest

from cornermine.score import (
    blur,
    causal_moving_average,
    gaussian_kernel,
    kth_values,
    minmax_normalize,
    patch_grid,
    patch_sums,
    psnr,
    quantile_normalize,
    row_weights,
    score_frames,
    streaming_percentile,
)

ACTUAL = np.array([[1, 2], [3, 4], [5, 6]], dtype=np.float32)[None]  # (1, 3, 2)
MASK = np.array([[True, True], [False, True], [True, False]])[None]


def test_row_weights_bottom_one_top_zero():
    assert row_weights(3).tolist() == [0.0, 0.5, 1.0]
    assert row_weights(5).tolist() == [0.0, 0.25, 0.5, 0.75, 1.0]
    assert row_weights(1).tolist() == [1.0]


def test_eps_prime_hand_computed():
    # e = 0 - x, e^2 = [[1,4],[9,16],[25,36]]; relevant keeps 1,4,16,25;
    # weights by row (top->bottom) 0, .5, 1: 0*(1+4) + .5*16 + 1*25 = 33.
    s = score_frames(np.zeros_like(ACTUAL), ACTUAL, MASK, blur_kernel=0, patch=2)
    assert s.eps_prime.tolist() == [33.0]
    assert s.eps_prime_noblur.tolist() == [33.0]
    assert s.mse.tolist() == pytest.approx([91 / 6])
    assert s.sse_rel.tolist() == [46.0]
    assert s.rel_frac.tolist() == pytest.approx([4 / 6])
    assert s.psnr[0] == pytest.approx(10 * np.log10(255**2 / (91 / 6)))


def test_patch_grid_covers_remainder_and_sums_to_frame():
    # P=2 on a 3x2 image: a 2x1 grid; the second patch row holds only row 2.
    assert patch_grid(3, 2, 2) == (2, 1)
    s = score_frames(np.zeros_like(ACTUAL), ACTUAL, MASK, blur_kernel=0, patch=2)
    assert s.patch_eps_prime.shape == (1, 2, 1)
    assert s.patch_eps_prime[0, :, 0].tolist() == [8.0, 25.0]
    assert s.patch_eps_prime.sum() == s.eps_prime[0]


def test_patch_sums_exact_division():
    v = np.arange(16, dtype=np.float64).reshape(1, 4, 4)
    got = patch_sums(v, 2)[0]
    assert got.tolist() == [[0 + 1 + 4 + 5, 2 + 3 + 6 + 7], [8 + 9 + 12 + 13, 10 + 11 + 14 + 15]]


def test_gaussian_kernel_values():
    assert gaussian_kernel(2).tolist() == [0.5, 0.5]
    k3 = gaussian_kernel(3)  # sigma 0.8: taps exp(-1/1.28), 1, exp(-1/1.28)
    side = np.exp(-1 / 1.28)
    assert k3 == pytest.approx([side / (1 + 2 * side), 1 / (1 + 2 * side), side / (1 + 2 * side)])
    k10 = gaussian_kernel(10)
    assert k10.sum() == pytest.approx(1.0)
    assert k10 == pytest.approx(k10[::-1])


def test_blur_keeps_constants_and_mass():
    const = np.full((1, 20, 30), 77.0, dtype=np.float32)
    assert np.allclose(blur(const, 10), 77.0)
    impulse = np.zeros((1, 41, 41), dtype=np.float32)
    impulse[0, 20, 20] = 1000.0
    assert blur(impulse, 10).sum() == pytest.approx(1000.0, rel=1e-5)
    assert blur(impulse, 0) is not None and blur(impulse, 0)[0, 20, 20] == 1000.0


def test_blur_even_kernel_moves_content_half_a_pixel_down_right():
    impulse = np.zeros((1, 41, 41), dtype=np.float32)
    impulse[0, 20, 20] = 1.0
    b = blur(impulse, 10)[0]
    rows = b.sum(axis=1)
    centre = (rows * np.arange(41)).sum() / rows.sum()
    # output x reads source x-5..x+4, centred at x-0.5, so mass lands at 20.5
    assert centre == pytest.approx(20.5, abs=1e-4)


def test_blur_suppresses_high_frequency_error():
    rng = np.random.default_rng(0)
    noise = rng.normal(0, 20, size=(1, 64, 64)).astype(np.float32)
    base = np.full((1, 64, 64), 100, np.float32)
    raw = score_frames(base + noise, base, np.ones((1, 64, 64), bool), 0, 16)
    blurred = score_frames(base + noise, base, np.ones((1, 64, 64), bool), 10, 16)
    assert blurred.mse_blur[0] < 0.1 * raw.mse[0]
    assert blurred.mse[0] == raw.mse[0]  # D_MSE itself is always unblurred


def test_same_change_scores_higher_near_bottom():
    h, w = 64, 64
    base = np.zeros((1, h, w), np.float32)
    top, bottom = base.copy(), base.copy()
    top[0, 4:12, 20:40] = 100
    bottom[0, 52:60, 20:40] = 100
    mask = np.ones((1, h, w), bool)
    s_top = score_frames(top, base, mask, 10, 16)
    s_bottom = score_frames(bottom, base, mask, 10, 16)
    assert s_bottom.eps_prime[0] > 5 * s_top.eps_prime[0]
    assert s_bottom.mse[0] == s_top.mse[0]


def test_irrelevant_pixels_do_not_count():
    pred = np.full((1, 8, 8), 50, np.float32)
    act = np.zeros((1, 8, 8), np.float32)
    s = score_frames(pred, act, np.zeros((1, 8, 8), bool), 0, 4)
    assert s.eps_prime[0] == 0.0 and s.rel_frac[0] == 0.0 and s.mse[0] == 2500.0


def test_psnr():
    assert psnr(np.array([255.0**2]))[0] == pytest.approx(0.0)
    assert psnr(np.array([1.0]))[0] == pytest.approx(20 * np.log10(255))
    assert np.isinf(psnr(np.array([0.0]))[0])


def test_minmax_normalize():
    got = minmax_normalize(np.array([1.0, 3.0, 2.0, np.nan]), 1.0, 3.0)
    assert got[:3].tolist() == [0.0, 1.0, 0.5] and np.isnan(got[3])
    same = minmax_normalize(np.array([4.0, 4.0, np.nan]), 4.0, 4.0)
    assert same[:2].tolist() == [0.0, 0.0] and np.isnan(same[2])


def test_causal_moving_average():
    got = causal_moving_average(np.array([np.nan, 1.0, 3.0, 5.0]), 2)
    assert np.isnan(got[0]) and got[1:].tolist() == [1.0, 2.0, 4.0]
    assert causal_moving_average(np.array([1.0, 2.0]), 1).tolist() == [1.0, 2.0]


def test_shape_mismatch_is_an_error():
    with pytest.raises(ValueError):
        score_frames(np.zeros((1, 4, 4)), np.zeros((1, 4, 5)), np.ones((1, 4, 4), bool), 0, 2)


def test_quantile_normalize_maps_percentile_to_one_and_clips():
    v = np.array([0.0, 1.0, 2.0, 4.0, 100.0, np.nan])
    out = quantile_normalize(v, 0.0, 4.0)
    assert out[:5] == pytest.approx([0.0, 0.25, 0.5, 1.0, 1.0]) and np.isnan(out[5])
    assert quantile_normalize(v, 2.0, 2.0)[:5] == pytest.approx([0, 0, 0, 0, 0])


@pytest.mark.parametrize("max_exact", [1 << 20, 7])
def test_streaming_percentile_equals_numpy(max_exact):
    rng = np.random.default_rng(0)
    parts = [rng.lognormal(0, 2, n) for n in (1000, 1, 333, 0)]
    parts[1][0] = np.nan
    chunks = lambda: iter(parts)  # noqa: E731
    flat = np.concatenate(parts)
    flat = flat[np.isfinite(flat)]
    for q in (0, 50, 99, 99.9, 100):
        ks = (int(np.floor(q / 100 * (len(flat) - 1))),)
        assert kth_values(chunks, ks, bins=16, max_exact=max_exact) == [np.sort(flat)[ks[0]]]
        assert streaming_percentile(chunks, q) == pytest.approx(np.percentile(flat, q))
    # hand-computed: 99th percentile of 0..100 (101 values) is 99
    assert streaming_percentile(lambda: [np.arange(101.0)], 99) == pytest.approx(99.0)
    assert np.isnan(streaming_percentile(lambda: [np.array([np.nan])], 99))
    # many equal values: the range shrinks to one value
    assert kth_values(lambda: [np.full(50, 3.0)], (10, 20), bins=4, max_exact=2) == [3.0, 3.0]
