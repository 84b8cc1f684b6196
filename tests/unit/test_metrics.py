"""MSE, PSNR and SSIM against values computed by hand."""

from __future__ import annotations

import numpy as np
import pytest

from cornermine.evaluation import image_metrics

C1 = (0.01 * 255) ** 2  # 6.5025
C2 = (0.03 * 255) ** 2  # 58.5225


def test_mse_by_hand():
    pred = np.array([[0, 0], [0, 4]], dtype=np.uint8)
    act = np.zeros((2, 2), dtype=np.uint8)
    # one error of 4 among 4 pixels: 16 / 4
    assert image_metrics.mse(pred, act).tolist() == [4.0]
    assert image_metrics.mse(np.stack([pred, act]), np.stack([act, act])).tolist() == [4.0, 0.0]


def test_psnr_capped_by_hand():
    # 255^2 / 65.025 = 1000 -> 30 dB; MSE 255^2 -> 0 dB; exact -> the cap
    got = image_metrics.psnr_capped(np.array([65.025, 255.0**2, 0.0]))
    assert got == pytest.approx([30.0, 0.0, image_metrics.PSNR_CAP_DB])


def test_gaussian_window_sums_to_one_and_is_symmetric():
    g = image_metrics.gaussian_window()
    assert g.shape == (11,)
    assert g.sum() == pytest.approx(1.0)
    assert np.allclose(g, g[::-1])
    assert g.argmax() == 5


def test_ssim_of_identical_images_is_one():
    rng = np.random.default_rng(0)
    x = rng.integers(0, 256, size=(2, 32, 40)).astype(np.uint8)
    assert image_metrics.ssim(x, x) == pytest.approx([1.0, 1.0])


def test_ssim_constant_shift_by_hand():
    # Two flat images a and b: every local variance and covariance is 0, so the
    # contrast-structure term is C2 / C2 = 1 and SSIM = (2ab + C1) / (a^2 + b^2 + C1).
    a, b = 100.0, 110.0
    expected = (2 * a * b + C1) / (a * a + b * b + C1)  # 22006.5025 / 22106.5025
    assert expected == pytest.approx(0.995476, abs=1e-6)
    x = np.full((20, 30), a)
    got = image_metrics.ssim_map(x, x + (b - a))
    assert got.shape == (10, 20)  # only windows wholly inside the image
    assert np.allclose(got, expected)
    # black against white: C1 / (255^2 + C1)
    assert image_metrics.ssim(np.zeros((11, 11)), np.full((11, 11), 255.0))[0] == pytest.approx(
        C1 / (255.0**2 + C1))


def test_ssim_matches_a_direct_weighted_sum_at_one_window():
    rng = np.random.default_rng(1)
    x = rng.uniform(0, 255, size=(11, 11))
    y = np.clip(x + rng.normal(0, 20, size=x.shape), 0, 255)
    g = image_metrics.gaussian_window()
    w = np.outer(g, g)  # the 11 x 11 weights of the only window
    mx, my = (w * x).sum(), (w * y).sum()
    vx, vy = (w * (x - mx) ** 2).sum(), (w * (y - my) ** 2).sum()
    cxy = (w * (x - mx) * (y - my)).sum()
    direct = (2 * mx * my + C1) * (2 * cxy + C2) / ((mx**2 + my**2 + C1) * (vx + vy + C2))
    assert image_metrics.ssim_map(x, y).shape == (1, 1)
    assert image_metrics.ssim_map(x, y)[0, 0] == pytest.approx(direct, rel=1e-9)
    assert image_metrics.ssim(x, y)[0] < 1.0


def test_ssim_rejects_small_or_mismatched_images():
    with pytest.raises(ValueError):
        image_metrics.ssim(np.zeros((10, 10)), np.zeros((10, 10)))
    with pytest.raises(ValueError):
        image_metrics.ssim(np.zeros((12, 12)), np.zeros((12, 13)))
