"""The segmenter protocol and what every segmenter shares: the relevant-class mask,
preprocessing, class-map files and colours.

A segmenter is anything with ``name``, ``fingerprint`` and ``segment``; see
:class:`Segmenter`. Class-map file (``--class-map FILE``): a JSON list with one entry per
model output channel, in channel order. Each entry is a Cityscapes trainId 0..18, a
Cityscapes class name such as ``"car"``, or ``255``/``null``/``"void"`` for outputs that
are not Cityscapes classes. Example for a 4-output model: ``["road", "car", null, 11]``.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np
import torch

from cornermine.config import CITYSCAPES_CLASSES, VOID_ID
from cornermine.errors import UsageError

log = logging.getLogger(__name__)

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
# Scaled network inputs (--seg-scales) are rounded to multiples of this many pixels, and a
# pretrained model's --seg-size must be one (ESPNetv2's output stride; see models/espnetv2.py).
INPUT_ROUNDING = 16

# Cityscapes display colours (RGB) by trainId; void is black.
PALETTE = np.zeros((256, 3), dtype=np.uint8)
PALETTE[:19] = [
    (128, 64, 128), (244, 35, 232), (70, 70, 70), (102, 102, 156), (190, 153, 153),
    (153, 153, 153), (250, 170, 30), (220, 220, 0), (107, 142, 35), (152, 251, 152),
    (70, 130, 180), (220, 20, 60), (255, 0, 0), (0, 0, 142), (0, 0, 70), (0, 60, 100),
    (0, 80, 100), (0, 0, 230), (119, 11, 32),
]


class Segmenter(Protocol):
    """``name`` and ``fingerprint`` are recorded in every score table."""

    name: str
    fingerprint: str

    def segment(self, frames_rgb: np.ndarray, out_hw: tuple[int, int]) -> np.ndarray | None:
        """Class maps for a chunk of frames.

        frames_rgb: (N, H, W, 3) uint8 RGB at source resolution.
        out_hw: (height, width) of the analysis grid.
        Returns (N, out_h, out_w) uint8 trainIds (255 = void), or None when
        every pixel counts as relevant.
        """
        ...


class NoSegmenter:
    """``--segmenter none``: every pixel counts as relevant."""

    name = "none"
    fingerprint = "none"

    def segment(self, frames_rgb: np.ndarray, out_hw: tuple[int, int]) -> None:
        return None


def relevant_mask(class_map: np.ndarray | None, relevant_ids: tuple[int, ...],
                  shape: tuple[int, ...]) -> np.ndarray:
    """(N, H, W) bool: True where the class is relevant (all True without a map)."""
    if class_map is None:
        return np.ones(shape, dtype=bool)
    lut = np.zeros(256, dtype=bool)
    lut[list(relevant_ids)] = True
    return lut[class_map]


def segment_with_probability(segmenter: Segmenter, frames_rgb: np.ndarray,
                             out_hw: tuple[int, int], relevant_ids: tuple[int, ...]
                             ) -> tuple[np.ndarray | None, np.ndarray | None]:
    """(class maps, (N, h, w) float32 probability of a relevant class) for any segmenter.

    Network segmenters give the softmax mass (:meth:`NetSegmenter.segment_soft`); a segmenter
    that gives labels only (a user object with just ``segment``) falls back to the hard mask
    as 0/1; ``none`` gives (None, None): every pixel is relevant with probability 1.
    """
    soft = getattr(segmenter, "segment_soft", None)
    if soft is not None:
        return soft(frames_rgb, out_hw, relevant_ids)
    labels = segmenter.segment(frames_rgb, out_hw)
    if labels is None:
        return None, None
    return labels, relevant_mask(labels, relevant_ids, labels.shape).astype(np.float32)


def segment_with_features(segmenter: Segmenter, frames_rgb: np.ndarray,
                          out_hw: tuple[int, int], relevant_ids: tuple[int, ...]
                          ) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray | None]:
    """(as :func:`segment_with_probability`, (N, h_f, w_f, C_f) float32 features from the
    same network calls or None): a network segmenter with a feature level gives them
    (:meth:`NetSegmenter.segment_features`); users' own models and ``none`` give None."""
    with_features = getattr(segmenter, "segment_features", None)
    if with_features is not None:
        return with_features(frames_rgb, out_hw, relevant_ids)
    return (*segment_with_probability(segmenter, frames_rgb, out_hw, relevant_ids), None)


def colorize(labels: np.ndarray) -> np.ndarray:
    """(..., H, W) uint8 trainIds -> (..., H, W, 3) uint8 RGB Cityscapes colours."""
    return PALETTE[labels]


def overlay(frame_rgb: np.ndarray, labels: np.ndarray, alpha: float = 0.5) -> np.ndarray:
    """(H, W, 3) uint8 RGB blended with the colours of (h, w) trainIds (nearest-resized to H, W)."""
    h, w = frame_rgb.shape[:2]
    if labels.shape != (h, w):
        labels = cv2.resize(labels, (w, h), interpolation=cv2.INTER_NEAREST)
    mixed = (1 - alpha) * frame_rgb.astype(np.float32) + alpha * colorize(labels).astype(np.float32)
    return np.clip(np.rint(mixed), 0, 255).astype(np.uint8)


def resize_frames(frames_rgb: np.ndarray, size_wh: tuple[int, int]) -> np.ndarray:
    """(N, H, W, 3) uint8 RGB -> (N, h, w, 3) uint8 at ``size_wh`` = (w, h), cv2.INTER_LINEAR
    frame by frame (frames already at that size pass unchanged): the network input's resize."""
    w, h = size_wh
    if frames_rgb.shape[1:3] == (h, w):
        return frames_rgb
    return np.stack([cv2.resize(f, (w, h), interpolation=cv2.INTER_LINEAR) for f in frames_rgb])


def preprocess(frames_rgb: np.ndarray, size_wh: tuple[int, int], mean: Sequence[float],
               std: Sequence[float], device: torch.device | str = "cpu") -> torch.Tensor:
    """(N, H, W, 3) uint8 RGB -> (N, 3, h, w) float32 network input at ``size_wh`` = (w, h).

    :func:`resize_frames`, then /255, minus mean, over std, all in float32 (the same
    operations in the same order as torch's, so the same values). Done in numpy on the CPU:
    torch's elementwise ops on a small tensor cost more in thread hand-offs than in
    arithmetic while the segmenter's own threads run (about 40 ms a 512x256 frame, vs 3).
    """
    x = resize_frames(frames_rgb, size_wh).transpose(0, 3, 1, 2).astype(np.float32, order="C")
    x /= np.float32(255.0)
    x -= np.asarray(mean, dtype=np.float32).reshape(1, 3, 1, 1)
    x /= np.asarray(std, dtype=np.float32).reshape(1, 3, 1, 1)
    return torch.from_numpy(x).to(device)


def load_class_map(path: str | Path, num_outputs: int | None = None) -> tuple[int, ...]:
    """Read a ``--class-map`` JSON file (see the module docstring) -> trainId per output."""
    try:
        entries = json.loads(Path(path).read_text())
    except (OSError, ValueError) as e:
        raise UsageError(f"--class-map {path}: cannot read a JSON list ({e})") from None
    if not isinstance(entries, list) or not entries:
        raise UsageError(f"--class-map {path}: expected a non-empty JSON list, one entry per output")
    ids = []
    for i, v in enumerate(entries):
        if v is None or v == "void" or v == VOID_ID:
            ids.append(VOID_ID)
        elif isinstance(v, int) and not isinstance(v, bool) and 0 <= v < len(CITYSCAPES_CLASSES):
            ids.append(v)
        elif isinstance(v, str) and v.strip().lower().replace("_", " ") in CITYSCAPES_CLASSES:
            ids.append(CITYSCAPES_CLASSES.index(v.strip().lower().replace("_", " ")))
        else:
            raise UsageError(f"--class-map {path}: entry {i} = {v!r} is not a trainId 0..18, "
                             "a Cityscapes class name, 255 or null")
    if num_outputs is not None and len(ids) != num_outputs:
        raise UsageError(f"--class-map {path} has {len(ids)} entries but the model has {num_outputs} outputs")
    return tuple(ids)
