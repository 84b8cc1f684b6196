"""Pixels to ignore: a user's mask file (``--ignore-mask``) and the automatic estimate of
static pixels (ego vehicle, overlays) from how often each pixel changes while the scene
moves (:class:`StaticPixelEstimator`).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import cv2
import numpy as np

from cornermine.errors import UsageError
from cornermine.relevance.maps import (
    frame_change,
    ignored_now,
    scene_moves,
    static_pixels,
    update_change_rate,
)


def load_ignore_mask(path: str | Path, size_wh: tuple[int, int]) -> np.ndarray:
    """``--ignore-mask PNG`` -> (h, w) bool at the analysis size ``size_wh`` = (w, h).

    Non-zero pixels (of any channel) are ignored, e.g. white over the hood and a timestamp,
    black elsewhere. The image is resized to the analysis size by area averaging and a pixel
    is ignored when more than half of its footprint is. UsageError (one line) when the file
    is missing, unreadable, not an image, or ignores everything.
    """
    p = Path(path).expanduser()
    if not p.is_file():
        raise UsageError(f"--ignore-mask {path}: no such file")
    try:
        raw = cv2.imdecode(np.fromfile(p, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    except (OSError, cv2.error):
        raw = None
    if raw is None or raw.ndim not in (2, 3) or raw.size == 0:
        raise UsageError(f"--ignore-mask {path}: not a readable image (expected a PNG, non-zero "
                         "where pixels are to be ignored)")
    on = (raw != 0) if raw.ndim == 2 else (raw != 0).any(axis=2)
    w, h = size_wh
    share = cv2.resize(on.astype(np.float32), (w, h), interpolation=cv2.INTER_AREA)
    mask = share > 0.5
    if mask.all():
        raise UsageError(f"--ignore-mask {path}: ignores every pixel; mark only the pixels to "
                         "ignore (non-zero) and leave the rest black (0)")
    return mask


def ignore_mask_fingerprint(path: str | Path) -> str:
    """``sha256:<16 hex>`` of the mask file's bytes, recorded with the scores."""
    return "sha256:" + hashlib.sha256(Path(path).expanduser().read_bytes()).hexdigest()[:16]


class StaticPixelEstimator:
    """Streaming estimate of the pixels that do not move relative to the camera."""

    def __init__(self) -> None:
        self._prev: np.ndarray | None = None
        self._rate: np.ndarray | None = None
        self.mask: np.ndarray | None = None  # (h, w) bool once a moving frame was seen
        self.moving_frames = 0

    def push(self, grey: np.ndarray) -> np.ndarray:
        """grey: (N, h, w) uint8 frames in video order -> (N, h, w) bool, the pixels ignored
        at each frame: static as estimated from the frames up to and including it, and
        unchanged since the frame before (:func:`cornermine.relevance.ignored_now`)."""
        out = np.zeros(grey.shape, dtype=bool)
        for i, frame in enumerate(grey):
            if self._prev is not None:
                changed = frame_change(self._prev, frame)
                if scene_moves(changed):
                    if self._rate is None:
                        self._rate = np.ones(frame.shape, dtype=np.float32)
                    self._rate = update_change_rate(self._rate, changed)
                    self.mask = static_pixels(self._rate)
                    self.moving_frames += 1
                if self.mask is not None:
                    out[i] = ignored_now(self.mask, changed)
            self._prev = frame
        return out
