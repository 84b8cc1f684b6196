"""Prediction quality metrics (paper section IV.B): MSE, PSNR and SSIM.

Pure functions on greyscale frames on the 0-255 scale, shaped (N, H, W) for a
batch of N frames; each returns one value per frame. ``psnr_capped`` is
:func:`cornermine.score.psnr` with a cap for exact predictions. No I/O,
logging or global state.
"""

from __future__ import annotations

import cv2
import numpy as np

from cornermine.score import PIXEL_MAX, gaussian_kernel, psnr

SSIM_WINDOW = 11  # Gaussian window side, pixels (Wang et al. 2004)
SSIM_SIGMA = 1.5  # its standard deviation, pixels
SSIM_K1, SSIM_K2 = 0.01, 0.03
PSNR_CAP_DB = 100.0  # the value given to a frame predicted exactly (MSE 0)


def _batch(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    if x.ndim == 2:
        x = x[None]
    if x.ndim != 3:
        raise ValueError(f"expected (N, H, W) or (H, W) frames, got shape {x.shape}")
    return x


def mse(predicted: np.ndarray, actual: np.ndarray) -> np.ndarray:
    """(N,) float64 mean squared error per frame (paper eq. 3), 0-255 scale."""
    p, a = _batch(predicted), _batch(actual)
    if p.shape != a.shape:
        raise ValueError(f"shape mismatch: {p.shape} vs {a.shape}")
    return ((p - a) ** 2).mean(axis=(1, 2))


def psnr_capped(mse_values: np.ndarray, cap_db: float = PSNR_CAP_DB) -> np.ndarray:
    """(N,) PSNR in dB (paper eq. 4, max 255) with exact predictions set to ``cap_db``.

    The cap keeps averages finite when a frame repeats its predecessor exactly.
    """
    return np.minimum(psnr(mse_values), cap_db)


def gaussian_window(size: int = SSIM_WINDOW, sigma: float = SSIM_SIGMA) -> np.ndarray:
    """(size,) float64 Gaussian taps summing to 1, centred on the middle tap."""
    return gaussian_kernel(size, sigma)


def ssim_map(x: np.ndarray, y: np.ndarray, size: int = SSIM_WINDOW,
             sigma: float = SSIM_SIGMA) -> np.ndarray:
    """Local SSIM of two (H, W) images -> (H - size + 1, W - size + 1) float64.

    Wang, Bovik, Sheikh, Simoncelli, "Image Quality Assessment: From Error
    Visibility to Structural Similarity", IEEE TIP 2004, eq. 13, with a
    ``size`` x ``size`` Gaussian window of std ``sigma``, K1 = 0.01, K2 = 0.03
    and L = 255. Only windows lying wholly inside the image are kept.
    """
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if x.shape != y.shape or x.ndim != 2:
        raise ValueError(f"expected two (H, W) images of one shape, got {x.shape}, {y.shape}")
    h, w = x.shape
    if h < size or w < size:
        raise ValueError(f"SSIM needs images of at least {size}x{size}, got {w}x{h}")
    g = gaussian_window(size, sigma)
    r = size // 2

    def filt(img: np.ndarray) -> np.ndarray:
        full = cv2.sepFilter2D(img, cv2.CV_64F, g, g, borderType=cv2.BORDER_REFLECT_101)
        return full[r:h - r, r:w - r]

    c1 = (SSIM_K1 * PIXEL_MAX) ** 2
    c2 = (SSIM_K2 * PIXEL_MAX) ** 2
    mu_x, mu_y = filt(x), filt(y)
    var_x = filt(x * x) - mu_x * mu_x
    var_y = filt(y * y) - mu_y * mu_y
    cov = filt(x * y) - mu_x * mu_y
    num = (2.0 * mu_x * mu_y + c1) * (2.0 * cov + c2)
    den = (mu_x * mu_x + mu_y * mu_y + c1) * (var_x + var_y + c2)
    return num / den


def ssim(predicted: np.ndarray, actual: np.ndarray) -> np.ndarray:
    """(N,) float64 mean SSIM per frame of (N, H, W) (or (H, W)) images, 0-255 scale."""
    p, a = _batch(predicted), _batch(actual)
    if p.shape != a.shape:
        raise ValueError(f"shape mismatch: {p.shape} vs {a.shape}")
    return np.array([ssim_map(pi, ai).mean() for pi, ai in zip(p, a)], dtype=np.float64)
