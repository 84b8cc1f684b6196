"""Pure box maths of the detector: letterbox geometry, YOLOX output decoding, IoU and NMS.

Boxes are (K, 4) float arrays of (x0, y0, x1, y1) in pixels, x right and y down; no I/O here.
"""

from __future__ import annotations

import numpy as np

PAD_VALUE = 114  # the grey YOLOX pads its letterbox with
STRIDES = (8, 16, 32)  # YOLOX's output grids, in this order


def letterbox_ratio(height: int, width: int, size: int) -> float:
    """Scale r = min(size / height, size / width) that fits a frame into a size x size square."""
    return min(size / height, size / width)


def letterbox(rgb: np.ndarray, size: int) -> np.ndarray:
    """(size, size, 3) uint8 **BGR** network input of one (H, W, 3) uint8 RGB frame: resized by
    :func:`letterbox_ratio` keeping its aspect, placed top-left, the rest PAD_VALUE."""
    import cv2

    h, w = rgb.shape[:2]
    r = letterbox_ratio(h, w, size)
    nw, nh = max(1, int(round(w * r))), max(1, int(round(h * r)))
    out = np.full((size, size, 3), PAD_VALUE, np.uint8)
    resized = cv2.resize(rgb, (nw, nh), interpolation=cv2.INTER_LINEAR)
    out[:nh, :nw] = resized[..., ::-1]
    return out


def grid_cells(size: int, strides: tuple[int, ...] = STRIDES) -> tuple[np.ndarray, np.ndarray]:
    """((A, 2) float cell x, y; (A,) float stride) of the YOLOX output rows at input ``size``:
    the grids of ``strides`` in order, each row-major with x fastest."""
    cells, steps = [], []
    for s in strides:
        n = size // s
        ys, xs = np.mgrid[0:n, 0:n]
        cells.append(np.stack([xs.ravel(), ys.ravel()], axis=1))
        steps.append(np.full(n * n, s))
    return np.concatenate(cells).astype(np.float64), np.concatenate(steps).astype(np.float64)


def decode_yolox(raw: np.ndarray, size: int, ratio: float, keep: dict[int, str],
                 min_score: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One frame's YOLOX output -> (boxes (K, 4) source pixels, scores (K,), classes (K,) int).

    raw: (A, 5 + C) float rows (4 raw box values, objectness, C class probabilities), A the
    cells of :func:`grid_cells` at ``size``. Centre = (raw_xy + cell) x stride, size =
    exp(raw_wh) x stride in letterboxed pixels, divided by ``ratio`` for source pixels. The
    score of a row is objectness x its best class probability among ``keep`` (COCO index ->
    name); rows below ``min_score`` are dropped. No NMS here (:func:`nms`).
    """
    cells, strides = grid_cells(size)
    if len(raw) != len(cells):
        raise ValueError(f"YOLOX output has {len(raw)} rows, {len(cells)} expected at {size}x{size}")
    ids = np.array(sorted(keep), dtype=np.int64)
    class_prob = raw[:, 5 + ids]
    best = class_prob.argmax(axis=1)
    scores = raw[:, 4] * class_prob[np.arange(len(raw)), best]
    sel = np.flatnonzero(scores >= min_score)
    centre = (raw[sel, :2] + cells[sel]) * strides[sel, None]
    half = np.exp(np.minimum(raw[sel, 2:4], 20.0)) * strides[sel, None] / 2  # clamp: no inf
    boxes = np.concatenate([centre - half, centre + half], axis=1) / ratio
    return boxes, scores[sel].astype(np.float64), ids[best[sel]]


def iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(len(a), len(b)) intersection over union of two sets of (x0, y0, x1, y1) boxes;
    0 where a box has no area."""
    a, b = np.asarray(a, np.float64).reshape(-1, 4), np.asarray(b, np.float64).reshape(-1, 4)
    x0 = np.maximum(a[:, None, 0], b[None, :, 0])
    y0 = np.maximum(a[:, None, 1], b[None, :, 1])
    x1 = np.minimum(a[:, None, 2], b[None, :, 2])
    y1 = np.minimum(a[:, None, 3], b[None, :, 3])
    inter = np.clip(x1 - x0, 0, None) * np.clip(y1 - y0, 0, None)
    area_a = np.clip(a[:, 2] - a[:, 0], 0, None) * np.clip(a[:, 3] - a[:, 1], 0, None)
    area_b = np.clip(b[:, 2] - b[:, 0], 0, None) * np.clip(b[:, 3] - b[:, 1], 0, None)
    union = area_a[:, None] + area_b[None, :] - inter
    return np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)


def nms(boxes: np.ndarray, scores: np.ndarray, classes: np.ndarray, iou: float) -> np.ndarray:
    """(K',) indices kept by per-class greedy non-maximum suppression, highest score first:
    a box is dropped when it overlaps a kept box of its class by more than ``iou``.
    Ties in score keep the lower index first (a stable order)."""
    order = np.argsort(-np.asarray(scores), kind="stable")
    kept: list[int] = []
    overlaps = iou_matrix(boxes, boxes)
    suppressed = np.zeros(len(order), bool)
    for i in order:
        if suppressed[i]:
            continue
        kept.append(int(i))
        suppressed |= (overlaps[i] > iou) & (classes == classes[i])
    return np.array(kept, dtype=np.int64)
