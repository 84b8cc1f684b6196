"""Per-pixel building blocks of the paper's eqs. 2-6: the Gaussian blur, the row weights,
relevance-weighted sums, patch sums and PSNR.

Images are greyscale on a 0-255 scale, shaped (N, H, W); rows are indexed top-down.
"""

from __future__ import annotations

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
    import cv2  # here, not at import: reading a corpus needs this package's maths, not OpenCV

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


def weighted_eps(sq: np.ndarray, weight: np.ndarray, row_w: np.ndarray) -> np.ndarray:
    """(N,) eq. 6 with a per-pixel relevance weight: sum over rows of row_w * sum_x sq * weight.

    sq: (N, H, W) squared errors; weight: (N, H, W) or (H, W), bool or float in [0, 1];
    row_w: (H,) :func:`row_weights`. Sums run in float64.
    """
    return ((sq * weight).sum(axis=2, dtype=np.float64) * row_w).sum(axis=1)
