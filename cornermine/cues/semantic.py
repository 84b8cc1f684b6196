"""Semantic prediction error: does frame t show the road users that frame t-1, carried
forward by the optical flow, predicts?

Per pixel, the segmenter's output is reduced to a distribution over R + 2 bins: one per
relevant class (the class of the argmax, holding the relevant-class probability), one
"relevant, but the argmax is not" (the relevant mass of a pixel whose argmax is a background
class) and "not relevant" (the rest). Frame t-1's labels and probability are warped to
frame t with the flow from x_t back to x_{t-1} (:func:`cornermine.relevance.maps.warp_to_current`)
and compared with frame t's by the Jensen-Shannon divergence (base 2, so in [0, 1]), summed
over the pixels that are relevant in either frame with the paper's row weight.

A road user that falls (its pixels become road), changes class (rider -> person) or appears
where none was predicted costs; a texture or lighting change, which moves grey values but
not the class map, costs little. Only the argmax class and the relevant-class mass are kept
(not all 19 class probabilities) because that is what the scan carries per frame already.
No I/O here; shapes: N frames, H x W analysis grid.
"""

from __future__ import annotations

import numpy as np

from cornermine.score import row_weights

_EPS = 1e-12


def _half_kl(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Elementwise 0.5 * p * log2(2p / (p + q)), 0 where p is 0 (the JS divergence's terms)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t = 0.5 * p * np.log2(2.0 * p / np.maximum(p + q, _EPS))
    return np.where(p > 0, t, 0.0)


def js_terms(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """The contribution of one bin to JS(P, Q) = 0.5 KL(P || M) + 0.5 KL(Q || M), M = (P + Q) / 2,
    elementwise for probabilities ``p`` and ``q`` of that bin (float arrays, base 2)."""
    return _half_kl(p, q) + _half_kl(q, p)


def semantic_bins(labels: np.ndarray, relevant_ids: tuple[int, ...]) -> np.ndarray:
    """(...) uint8 bin of each pixel's relevant mass: the position of its argmax trainId in
    ``relevant_ids`` (0..R-1), or R when the argmax is not a relevant class."""
    lut = np.full(256, len(relevant_ids), dtype=np.uint8)
    lut[list(relevant_ids)] = np.arange(len(relevant_ids), dtype=np.uint8)
    return lut[labels]


def pixel_divergence(bin_now: np.ndarray, soft_now: np.ndarray, bin_prev: np.ndarray,
                     soft_prev: np.ndarray) -> np.ndarray:
    """(...) float32 JS divergence per pixel between two reduced distributions.

    bin_*: :func:`semantic_bins`; soft_*: relevant-class probability in [0, 1]. Each
    distribution puts ``soft`` on its bin and 1 - soft on "not relevant": where both bins
    agree the divergence is that of two Bernoulli distributions, where they differ the
    relevant masses sit in different bins.
    """
    p = np.clip(np.asarray(soft_now, dtype=np.float64), 0.0, 1.0)
    q = np.clip(np.asarray(soft_prev, dtype=np.float64), 0.0, 1.0)
    same = bin_now == bin_prev
    rest = js_terms(1.0 - p, 1.0 - q)
    relevant = np.where(same, js_terms(p, q), js_terms(p, np.zeros_like(q)) + js_terms(np.zeros_like(p), q))
    return (relevant + rest).astype(np.float32)


def semantic_error(labels_now: np.ndarray, soft_now: np.ndarray, labels_prev: np.ndarray,
                   soft_prev: np.ndarray, relevant_ids: tuple[int, ...]) -> np.ndarray:
    """(N,) float64 row-weighted sum of the per-pixel JS divergence over the pixels whose argmax
    is relevant now or in the warped previous frame (0 when there are none).

    labels_*: (N, H, W) uint8 trainIds (``*_prev`` already warped to frame t); soft_*: (N, H, W)
    float32 relevant-class probability. A full one-frame flip of a relevant pixel (probability
    1 of car where 0 was predicted) costs 1 times its row weight, as one unit of e^2 in eps'.
    """
    b_now, b_prev = semantic_bins(labels_now, relevant_ids), semantic_bins(labels_prev, relevant_ids)
    region = (b_now < len(relevant_ids)) | (b_prev < len(relevant_ids))
    # Only the region's pixels (road users, a tenth of a frame or so) are worth the logarithms.
    d = np.zeros(region.shape, dtype=np.float32)
    d[region] = pixel_divergence(b_now[region], soft_now[region], b_prev[region], soft_prev[region])
    rw = row_weights(d.shape[1])
    return (d.sum(axis=2, dtype=np.float64) * rw).sum(axis=1)
