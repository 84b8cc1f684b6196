"""Segment (and detect) the next chunk in a background thread while this one is predicted and scored.

The network takes about 60 % of a default scan's CPU time and uses both cores of a small
machine only in part; the flow predictor, the relevance maps, the cues and the scores run in
the scan's own thread. :class:`SegmentAhead` runs :meth:`VideoRelevance.segment` (the
segmenter on a chunk's keyframes, which holds no state of the video) for chunk i+1 in one
worker thread while the scan's thread scores chunk i, so the two overlap.

The results are those of segmenting in line: the same segmenter calls on the same frames, in
the same order, from one thread at a time. A result is used only for the positions it was
made for; should the predictor score other frames, the chunk is segmented again in line.
Memory: one chunk (its frames and segmentation) beyond the one being scored.

The object detector (``--detector``) runs in the same thread, after the segmenter's call for
the same chunk, on the frames the decode thread letterboxed for it; its results are kept apart
from the segmentation's, so that either can be redone in line.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np

from cornermine.relevance.keyframes import Segmented
from cornermine.relevance.video import VideoRelevance

log = logging.getLogger(__name__)


class SegmentAhead:
    """One video's segmentation, run at most one chunk ahead in one worker thread.

    Use as a context manager: leaving it waits for the segmenter call under way (a
    failed video must not leave the segmenter running beside the next one) and drops the
    rest. ``enabled`` False runs nothing ahead, and :meth:`take` gives None.
    """

    def __init__(self, relevance: VideoRelevance, segmenter, enabled: bool = True,
                 detect: Callable[[np.ndarray, np.ndarray], dict] | None = None) -> None:
        self.relevance, self.segmenter, self.detect = relevance, segmenter, detect
        self.segments = enabled
        self._pool = (ThreadPoolExecutor(1, thread_name_prefix="cornermine-segment")
                      if enabled or detect is not None else None)
        self._pending: dict[int, tuple[np.ndarray, Future]] = {}
        self._detecting: dict[int, tuple[np.ndarray, Future]] = {}

    def __enter__(self) -> SegmentAhead:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def submit(self, index: int, rgb: np.ndarray, pos: np.ndarray, start: int = 0, boxed=None) -> None:
        """Start segmenting the frames at ``pos`` of chunk ``index`` (rgb: (N, H, W, 3) uint8;
        its first frame is frame ``start`` of the video, where ``--seg-every`` counts from),
        unless it is under way already or there is nothing to segment; and detecting them in
        ``boxed`` (the chunk's letterboxed frames, as ``detect`` takes them) after it."""
        if self._pool is None or not len(pos):
            return
        if self.segments and index not in self._pending:
            self._pending[index] = (pos, self._pool.submit(self.relevance.segment, self.segmenter,
                                                           rgb, pos, start))
        if self.detect is not None and boxed is not None and index not in self._detecting:
            self._detecting[index] = (pos, self._pool.submit(self.detect, boxed, pos))

    def take(self, index: int, pos: np.ndarray) -> Segmented | None:
        """Chunk ``index``'s segmentation for the frames at ``pos``, waiting for it; None when
        none was submitted or it was made for other positions. Re-raises its error."""
        entry = self._pending.pop(index, None)
        if entry is None:
            return None
        made_for, future = entry
        result = future.result()
        if not np.array_equal(made_for, pos):
            log.debug("chunk %d: segmented ahead for other positions; segmenting again", index)
            return None
        return result

    def take_detections(self, index: int, pos: np.ndarray) -> dict | None:
        """Chunk ``index``'s detections (position -> Detections) for the frames at ``pos``,
        waiting for them; None when none were submitted or for other positions."""
        entry = self._detecting.pop(index, None)
        if entry is None:
            return None
        made_for, future = entry
        result = future.result()
        return result if np.array_equal(made_for, pos) else None

    def close(self) -> None:
        self._pending.clear()
        self._detecting.clear()
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
