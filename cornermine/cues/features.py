"""Feature-space prediction error: the paper's eps', but on the segmenter's own encoder
features instead of grey values.

The segmenter hands over one level of its features with the logits, from the same network
call (:attr:`cornermine.segment.net.NetSegmenter.feature_level`), on a grid of cells at
1/8 of its input. Frame t-1's features are carried to frame t by the optical flow from x_t
back to x_{t-1}, brought to the feature grid (area-averaged over each cell, divided by the
cell's size in pixels), and compared with frame t's cell by cell by the cosine distance
1 - cos(carried, current). Each cell counts with its share of relevant pixels (relevant now
or in the carried previous class map) and the paper's row weight at its centre row, so a
fully relevant cell at the bottom whose features turned orthogonal costs 1.

Features describe what is where (a rider, a wheel, a car's side), not grey values: a lighting
change moves them little, a road user that falls, turns or touches another moves them much.
No I/O here; shapes: analysis grid H x W, feature grid gh x gw cells, C channels,
features channels-last (gh, gw, C) float32.
"""

from __future__ import annotations

import cv2
import numpy as np

_TINY = 1e-12  # a feature vector shorter than this has no direction


def to_grid(values: np.ndarray, grid_hw: tuple[int, int]) -> np.ndarray:
    """(gh, gw[, k]) float32 area average of (H, W[, k]) ``values`` over each feature cell.

    The cells tile the analysis grid evenly (H / gh by W / gw pixels, not necessarily whole:
    cv2's INTER_AREA weights the pixels a cell covers in part).
    """
    gh, gw = grid_hw
    v = np.ascontiguousarray(values, dtype=np.float32)
    if v.shape[:2] == (gh, gw):
        return v
    return cv2.resize(v, (gw, gh), interpolation=cv2.INTER_AREA)


def flow_to_grid(flow: np.ndarray, grid_hw: tuple[int, int]) -> np.ndarray:
    """(gh, gw, 2) float32 flow in cells: (H, W, 2) pixel flow (dx, dy) area-averaged over
    each cell and divided by the cell's width (dx) and height (dy) in pixels."""
    h, w = flow.shape[:2]
    gh, gw = grid_hw
    cells = to_grid(flow, grid_hw)
    return cells / np.array([w / gw, h / gh], dtype=np.float32)


REMAP_CHANNELS = 64  # channels per cv2.remap call, within every OpenCV's limit


def warp_features(features: np.ndarray, flow_cells: np.ndarray) -> np.ndarray:
    """(gh, gw, C) float32: frame t-1's features carried to frame t, ``features`` sampled at
    q + flow_cells(q) for each cell q (bilinear, borders replicated).

    features: (gh, gw, C) of frame t-1; flow_cells: (gh, gw, 2) from :func:`flow_to_grid`.
    """
    gh, gw = features.shape[:2]
    ys, xs = np.mgrid[0:gh, 0:gw].astype(np.float32)
    map_x, map_y = xs + flow_cells[..., 0], ys + flow_cells[..., 1]
    src = np.asarray(features, dtype=np.float32).reshape(gh, gw, -1)
    out = np.empty_like(src)
    # OpenCV 5 takes at most 128 channels per image (OpenCV 4: 512): remap in slices
    for c in range(0, src.shape[2], REMAP_CHANNELS):
        part = np.ascontiguousarray(src[..., c:c + REMAP_CHANNELS])
        warped = cv2.remap(part, map_x, map_y, interpolation=cv2.INTER_LINEAR,
                           borderMode=cv2.BORDER_REPLICATE)
        out[..., c:c + REMAP_CHANNELS] = warped.reshape(part.shape)  # cv2 drops a 1-channel axis
    return out.reshape(features.shape)


def cosine_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(gh, gw) float64 1 - cos(a, b) of the (gh, gw, C) feature vectors, in [0, 2].

    Two zero vectors agree (0); a zero vector against a non-zero one counts as orthogonal (1):
    it has no direction to share.
    """
    # Sums of products accumulated in float64 straight from the float32 features: the values of
    # casting both arrays first (to 1e-15), without the float64 copies (6.5 -> 2.0 ms CPU for
    # 32x64 cells of 256 channels).
    a, b = np.asarray(a), np.asarray(b)
    na = np.sqrt(np.einsum("...c,...c->...", a, a, dtype=np.float64))
    nb = np.sqrt(np.einsum("...c,...c->...", b, b, dtype=np.float64))
    dot = np.einsum("...c,...c->...", a, b, dtype=np.float64)
    both = (na > _TINY) & (nb > _TINY)
    cos = np.where(both, dot / np.where(both, na * nb, 1.0), 0.0)
    dist = 1.0 - np.clip(cos, -1.0, 1.0)
    return np.where((na <= _TINY) & (nb <= _TINY), 0.0, dist)


def cell_row_weights(grid_h: int, height: int) -> np.ndarray:
    """(gh,) float64 the paper's row weight (top pixel row 0, bottom 1, linear) at the centre
    pixel row of each cell row, the cells tiling ``height`` analysis rows evenly."""
    if height == 1:
        return np.ones(grid_h)
    centre = (np.arange(grid_h, dtype=np.float64) + 0.5) * height / grid_h - 0.5
    return np.clip(centre / (height - 1), 0.0, 1.0)


def feature_error(now: np.ndarray, carried: np.ndarray, relevant_share: np.ndarray,
                  row_weight: np.ndarray) -> float:
    """feat_err of one frame: sum over cells of (1 - cos(carried, now)) x relevant share x
    row weight (float; 0 where no cell is relevant).

    now, carried: (gh, gw, C) features of frame t and frame t-1 carried to t;
    relevant_share: (gh, gw) in [0, 1]; row_weight: (gh,) from :func:`cell_row_weights`.
    """
    dist = cosine_distance(now, carried)
    return float((dist * relevant_share * row_weight[:, None]).sum())


def frame_feature_error(features_now: np.ndarray, features_prev: np.ndarray, flow: np.ndarray,
                        relevant_now: np.ndarray, relevant_carried: np.ndarray) -> float:
    """feat_err of frame t from frame t-1's features.

    features_*: (gh, gw, C) float32; flow: (H, W, 2) float32 from x_t back to x_{t-1}
    (analysis pixels); relevant_now: (H, W) bool relevant mask of frame t; relevant_carried:
    (H, W) bool frame t-1's mask carried to t by the same flow. A cell's share is the fraction
    of its pixels relevant in either.
    """
    grid = features_now.shape[:2]
    carried = warp_features(features_prev, flow_to_grid(flow, grid))
    share = to_grid(relevant_now | relevant_carried, grid)
    return feature_error(features_now, carried, share, cell_row_weights(grid[0], flow.shape[0]))
