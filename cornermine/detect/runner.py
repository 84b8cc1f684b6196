"""The detector network of a scan: YOLOX-nano under OpenVINO, frames in, road-user boxes out.

:func:`build_detector` resolves the weights (the package's copy, ``CORNERMINE_MODELS`` or the
cache, as the segmenter's: :mod:`cornermine.models.registry`) and compiles the ONNX file
reshaped to ``--detect-size`` and DETECT_BATCH frames per call
(:func:`cornermine.models.runtimes.compile_detector`, cached). :class:`YoloxDetector` letterboxes
frames (:meth:`~YoloxDetector.prepare`, run in the decode thread) and detects a batch of them
(:meth:`~YoloxDetector.detect`, run in the look-ahead thread beside the segmenter).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping

import numpy as np

from cornermine.config import ScanConfig
from cornermine.detect.boxes import decode_yolox, letterbox, letterbox_ratio, nms
from cornermine.detect.registry import DETECTORS, ROAD_USERS, detector_specs
from cornermine.detect.tracker import LOW, Detections
from cornermine.errors import UsageError

log = logging.getLogger(__name__)

NMS_IOU = 0.45  # per-class NMS, as YOLOX's demo
# Frames per inference. A static batch of one: measured on 48 frames at 416 (2-core EPYC), a
# dynamic 1..16 batch ran 21.8 ms a frame against 23.6 but held 520 MB resident against 180 MB
# for the whole process, which broke the scan's flat 1 GB (docs/benchmarks.md, "Cost of the detector").
DETECT_BATCH = 1


class YoloxDetector:
    """A compiled YOLOX model at one square input ``size`` (pixels), up to ``max_batch`` frames
    per inference; ``keep`` the COCO classes reported (index -> name)."""

    def __init__(self, compiled, size: int, max_batch: int, fingerprint: str,
                 keep: Mapping[int, str] = ROAD_USERS, min_score: float = LOW) -> None:
        self.compiled, self.size, self.max_batch = compiled, size, max_batch
        self.request = compiled.create_infer_request()
        self.fingerprint, self.keep, self.min_score = fingerprint, dict(keep), min_score

    def prepare(self, rgb: np.ndarray) -> np.ndarray:
        """(N, size, size, 3) uint8 BGR letterboxed network input of (N, H, W, 3) uint8 RGB frames."""
        return np.stack([letterbox(f, self.size) for f in rgb]) if len(rgb) else \
            np.zeros((0, self.size, self.size, 3), np.uint8)

    def raw(self, boxed: np.ndarray) -> np.ndarray:
        """(N, A, 85) float32 network output of (N, size, size, 3) uint8 letterboxed frames, run
        ``max_batch`` frames at a time."""
        outs = []
        for i in range(0, len(boxed), self.max_batch):
            x = np.ascontiguousarray(boxed[i:i + self.max_batch].transpose(0, 3, 1, 2), np.float32)
            outs.append(np.array(self.request.infer({0: x})[0]))  # a copy: the request reuses its buffer
        return np.concatenate(outs) if outs else np.zeros((0, 0, 85), np.float32)

    def detect(self, boxed: np.ndarray, height: int, width: int) -> list[Detections]:
        """One :class:`Detections` per letterboxed frame of a (height, width) source: boxes as
        fractions of the frame's width and height, after per-class NMS, highest score first."""
        ratio = letterbox_ratio(height, width, self.size)
        scale = np.array([width, height, width, height], np.float64)
        found = []
        for raw in self.raw(boxed):
            boxes, scores, classes = decode_yolox(raw, self.size, ratio, self.keep, self.min_score)
            kept = nms(boxes, scores, classes, NMS_IOU)
            found.append(Detections(boxes[kept] / scale, scores[kept],
                                    tuple(self.keep[int(c)] for c in classes[kept])))
        return found


def build_detector(cfg: ScanConfig, threads: int | None = None,
                   environ: Mapping[str, str] | None = None) -> YoloxDetector | None:
    """The scan's detector (None for ``--detector none``), compiled before any video is
    decoded, so that missing weights fail first. threads: OpenVINO's CPU threads (None: one
    per CPU); environ: where the model locations are read (None: ``os.environ``)."""
    from cornermine.models import runtimes
    from cornermine.models.registry import DETECTOR_MODELS, default_locations, resolve_weights

    name = cfg.detector_kind
    if name not in DETECTORS:
        raise UsageError(f"unknown --detector {name!r}; choose {detector_specs()}")
    card_name = DETECTORS[name]
    if card_name is None:
        return None
    card = DETECTOR_MODELS[card_name]
    loc = default_locations(environ)
    path = resolve_weights(card, models_dir=loc.models_dir, cache_dir=loc.cache_dir,
                           allow_download=loc.allow_download, packaged_dir=loc.packaged_dir)
    key = f"{card.name}-{card.sha256[:16]}"
    compiled = runtimes.compile_detector(path, key, cfg.detect_size, DETECT_BATCH, loc.cache_dir,
                                         threads or os.cpu_count() or 1)
    fingerprint = f"{key}:openvino-{runtimes.runtime_version('openvino')}-fp32"
    return YoloxDetector(compiled, cfg.detect_size, DETECT_BATCH, fingerprint)
