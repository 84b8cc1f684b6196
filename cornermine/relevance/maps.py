"""Relevance maps beyond the paper's hard mask, as pure functions on arrays (no I/O).

* **Soft relevance** (:func:`relevant_probability`): the segmenter's probability mass on the
  relevant classes per analysis pixel, instead of the argmax mask, so that a pixel that is
  51 % "car" no longer counts as much as a certain pedestrian.
* **Temporal consistency** (:func:`consistent`): a pixel counts only as far as it is relevant
  now *and* in the previous frame's relevance carried to this frame by the optical flow, so a
  one-frame segmentation flicker (a shadow called "car" once) no longer counts.
* **Static pixels** (:func:`frame_change`, :func:`scene_moves`, :func:`static_pixels`):
  pixels that do not change relative to the camera while the scene does (hood, dashboard,
  wiper at rest, burned-in text), estimated from grey-level changes between consecutive
  frames, counted only over frames in which the scene itself moves, so a stopped ego car
  (everything static) teaches nothing.

Shapes: N frames, C model outputs, H x W the analysis grid; maps are float32 in [0, 1] or bool.
"""

from __future__ import annotations

import cv2
import numpy as np

from cornermine.predict.flow import pixel_grid
from cornermine.segment.scores import labels_and_relevant_probability


def relevant_probability(scores: np.ndarray, relevant_outputs: np.ndarray, *,
                         logits: bool = True, n_summed: int = 1) -> np.ndarray:
    """(N, C, H, W) segmenter scores -> (N, H, W) float32 probability of a relevant class.

    logits True: ``scores`` are logits, turned into probabilities by a softmax over all C
    outputs (the same outputs the argmax of the hard mask chooses among, so ESPNetv2's
    background output takes its share and counts as not relevant). logits False: ``scores``
    are the sum of ``n_summed`` softmax maps (multi-scale inference), divided by n_summed.
    relevant_outputs: (C,) bool, True for outputs whose class is relevant.
    """
    return labels_and_relevant_probability(scores, relevant_outputs, logits=logits,
                                           n_summed=n_summed)[1]


def warp_to_current(values: np.ndarray, flow: np.ndarray, *, nearest: bool) -> np.ndarray:
    """Carry a per-pixel map of frame t-1 to frame t.

    values: (H, W) map of frame t-1 (uint8 labels, bool or float32).
    flow: (H, W, 2) float32, for each pixel q of frame t the offset (dx, dy) to where it was
    in frame t-1 (DIS from x_t back to x_{t-1}). Returns values[q + flow(q)] with the input's
    dtype: nearest neighbour (labels, masks) or bilinear (probabilities); borders replicated.
    """
    h, w = values.shape
    ys, xs = pixel_grid(h, w)
    src = values.view(np.uint8) if values.dtype == bool else values
    out = cv2.remap(src, xs + flow[..., 0], ys + flow[..., 1],
                    interpolation=cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_REPLICATE)
    return out.view(bool) if values.dtype == bool else out


def consistent(current: np.ndarray, previous_warped: np.ndarray) -> np.ndarray:
    """Relevance that holds now and in the (flow-carried) previous frame: the elementwise
    minimum, i.e. AND for bool masks and the fuzzy AND for probabilities (a pixel steadily
    0.6 "car" stays 0.6; one that is 0.9 now but 0.1 a frame ago counts 0.1)."""
    return np.minimum(current, previous_warped)


# --- static pixels (ego vehicle, overlays) ----------------------------------------------

CHANGE_LEVEL = 4.0  # grey levels: a smaller change between frames is noise or compression
MOVING_GRID = (4, 8)  # rows x cols of cells: ego motion changes most cells, a passing car few
CELL_CHANGED = 0.05  # a cell changed when this share of its pixels did ...
MOVING_CELLS = 0.4  # ... and the scene moves when this share of the cells changed
CHANGE_RATE_ALPHA = 0.05  # weight of the newest moving frame in each pixel's change rate
STATIC_RATE = 0.2  # a pixel whose change rate is at most this is static
MIN_REGION = 0.002  # static regions smaller than this share of the frame are dropped


def frame_change(previous: np.ndarray, current: np.ndarray, level: float = CHANGE_LEVEL
                 ) -> np.ndarray:
    """(H, W) bool: where the grey value changed by more than ``level`` between two frames
    (both (H, W), 0-255, e.g. uint8 analysis frames)."""
    return np.abs(current.astype(np.float32) - previous.astype(np.float32)) > level


def scene_moves(changed: np.ndarray, grid: tuple[int, int] = MOVING_GRID,
                cell_share: float = CELL_CHANGED, moving_share: float = MOVING_CELLS) -> bool:
    """Whether the scene moves relative to the camera in this frame.

    changed: (H, W) bool from :func:`frame_change`. The frame is cut into ``grid`` cells
    (np.array_split: the first cells take the remainder); a cell changed when more than
    ``cell_share`` of its pixels did, and the scene moves when at least ``moving_share`` of
    the cells changed. Ego motion changes cells all over the frame; a stopped ego car with
    traffic passing changes a few, and a stopped car alone (noise only) none.
    """
    cells = [c.mean() > cell_share for band in np.array_split(changed, grid[0], axis=0)
             for c in np.array_split(band, grid[1], axis=1) if c.size]
    return float(np.mean(cells)) >= moving_share


def update_change_rate(rate: np.ndarray, changed: np.ndarray,
                       alpha: float = CHANGE_RATE_ALPHA) -> np.ndarray:
    """One moving frame's update of each pixel's change rate, an exponential moving average
    of ``changed``: (1 - alpha) * rate + alpha * changed, (H, W) float32.

    Started at 1 ("everything changes"), a pixel that never changes falls below
    :data:`STATIC_RATE` after log(0.2)/log(0.95) = 32 moving frames; a pixel that changes in a
    few frames out of every 25 (a wiper leaving and reaching its rest position) stays below
    it. Memory is one (H, W) map whatever the video length.
    """
    return ((1.0 - alpha) * rate + alpha * changed).astype(np.float32)


def ignored_now(static: np.ndarray, changed: np.ndarray) -> np.ndarray:
    """(H, W) bool: the static pixels that also did not change in this frame (nor next to a
    change, 3x3). A new object appearing over a static region (a pedestrian stepping onto
    textureless road) therefore always counts from its first frame; what is left out is the
    error that a predictor makes on pixels that did not move (the flow predictor warping a
    hood, a dashboard or a timestamp along with the scene around it)."""
    near_change = cv2.dilate(changed.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    return static & ~near_change


def static_pixels(rate: np.ndarray, max_rate: float = STATIC_RATE,
                  min_region: float = MIN_REGION) -> np.ndarray:
    """(H, W) bool: pixels that stay put relative to the camera while the scene moves.

    rate: (H, W) change rates from :func:`update_change_rate`. A pixel is static when its rate
    is at most ``max_rate``. A morphological opening (3x3) drops isolated pixels of
    textureless sky or road, and connected static regions smaller than ``min_region`` of the
    frame are dropped as well.
    """
    static = (rate <= max_rate).astype(np.uint8)
    static = cv2.morphologyEx(static, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    n, labels, stats, _ = cv2.connectedComponentsWithStats(static, connectivity=8)
    keep = np.zeros(n, dtype=bool)
    keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= min_region * static.size
    return keep[labels]
