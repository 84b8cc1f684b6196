"""One video's relevance, chunk by chunk: class maps (with ``--seg-every`` keyframes), the
soft and temporally consistent relevance maps, and the ignored pixels.

State carried across the chunks of a video, so memory stays flat in its length:

* the previous scored frame's hard mask and relevant-class probability, for temporal
  consistency (:func:`cornermine.relevance.consistent`): frame t's relevance is combined with
  frame t-1's, carried to t by the flow from x_t back to x_{t-1}: the flow predictor's
  (``Prediction.flows``) where it has it, else one DIS call (OpenCV ``medium``,
  as relevance/keyframes.py). The first scored frame of a video has no scored predecessor and counts
  its own relevance;
* the static-pixel estimate (ego vehicle, overlays): a per-pixel change rate over the
  frames in which the scene moves (:mod:`cornermine.relevance.maps`), updated by every decoded
  frame. It needs about 18 moving frames before any pixel counts as static: the automatic
  mask becomes active after the first second or so of driving, and frames before that ignore
  nothing automatically.

A resumed scan rebuilds both exactly: every decoded chunk goes through :meth:`observe`
(also the committed ones it skips), and :meth:`replay` re-segments the last skipped chunks
(as many as the cues need, :data:`cornermine.cues.video.REPLAY_FRAMES`, and at least
``--seg-every`` frames, so that they hold a keyframe) so the first new frame finds the maps
an uninterrupted run had;
* with ``--seg-every K``, the last scored frame's class map and probability, carried to the
  next chunk's first frame when that is not a keyframe (keyframes count from the video's
  first scored frame, :mod:`cornermine.relevance.keyframes`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cornermine.config import ScanConfig
from cornermine.relevance.ignore import StaticPixelEstimator
from cornermine.relevance.keyframes import ChunkFlows, Keyframes, Segmented
from cornermine.relevance.maps import (
    consistent,
    warp_to_current,
)
from cornermine.score import RelevanceMaps
from cornermine.segment.base import relevant_mask


@dataclass
class ChunkRelevance:
    """What :meth:`VideoRelevance.chunk` gives for the M scored frames of a chunk."""

    mask: np.ndarray  # (M, h, w) bool, the paper's hard relevant mask
    computed: np.ndarray | None  # (M,) bool: segmenter ran (None: no segmenter)
    maps: RelevanceMaps
    dis_calls: int = 0
    labels: np.ndarray | None = None  # (M, h, w) uint8 trainIds (None: no segmenter)
    frames: np.ndarray | None = None  # (M,) int64 frame numbers among the video's kept frames
    flows: ChunkFlows | None = None  # flows back to each frame's predecessor, computed once
    # (M, h_f, w_f, C_f) float32 segmenter features (NaN rows: map carried; None: the
    # segmenter gives none), for the feature-space prediction error
    features: np.ndarray | None = None


@dataclass(frozen=True)
class Observed:
    """What :meth:`VideoRelevance.observe` learnt of one chunk, enough to :meth:`~VideoRelevance.replay`
    it later: its first frame's number, its (N, h, w) static pixels and the grey frame before it."""

    start: int
    auto: np.ndarray
    before: np.ndarray | None


class VideoRelevance:
    """Relevance maps for one video; ``ignore_user`` is the (h, w) ``--ignore-mask`` or None."""

    def __init__(self, cfg: ScanConfig, ignore_user: np.ndarray | None = None) -> None:
        self.cfg = cfg
        w, h = cfg.size
        self.out_hw = (h, w)
        self.keyframes = Keyframes(cfg.seg_every, first=cfg.history)
        self.ignore_user = ignore_user
        self.static = StaticPixelEstimator()
        self._seen = 0  # frames observed so far
        self._observed: Observed | None = None  # the chunk last passed to observe
        self._last: np.ndarray | None = None  # last grey frame of that chunk
        self._prev: tuple[int, np.ndarray, np.ndarray] | None = None  # (frame, hard, soft)
        # (frame, labels, soft) of the last scored frame, for a keyframe carry into the next chunk
        self._carry: tuple[int, np.ndarray, np.ndarray] | None = None

    def observe(self, grey: np.ndarray) -> Observed:
        """Every decoded chunk, in order, scored or not: (N, h, w) uint8 analysis frames."""
        self._observed = Observed(self._seen, self.static.push(grey), self._last)
        self._last = grey[-1]
        self._seen += len(grey)
        return self._observed

    def segment(self, segmenter, rgb: np.ndarray, pos: np.ndarray, start: int) -> Segmented:
        """The segmenter's part of :meth:`chunk` for the frames at ``pos`` of ``rgb``, the
        chunk whose first frame is frame ``start`` of the video. It holds no state of the
        video (it takes the frame before the chunk to have a map to carry, as in an
        uninterrupted scan): it may run ahead, in another thread, and be handed to
        :meth:`chunk` as ``segmented``."""
        return self.keyframes.segment(segmenter, rgb, pos, self.out_hw, self.cfg.relevant_ids,
                                      start)

    def _maps(self, segmenter, rgb, grey, pos, predictor_flows, seen: Observed, segmented):
        flows = self.keyframes.chunk_flows(grey, pos, predictor_flows, seen.before)
        first = seen.start + int(pos[0]) if len(pos) else seen.start  # nothing scored: nothing to carry
        carry = self._carry if self._carry is not None and self._carry[0] == first - 1 else None
        if segmented is not None and not segmented.key[0] and carry is None:
            segmented = None  # made ahead to carry a map that is not here: segment in line
        if segmented is None:
            segmented = self.keyframes.segment(segmenter, rgb, pos, self.out_hw,
                                               self.cfg.relevant_ids, seen.start,
                                               carried=carry is not None)
        labels, soft, computed, features = self.keyframes.relevance(
            segmenter, rgb, pos, self.out_hw, flows, self.cfg.relevant_ids, segmented,
            before=None if carry is None else carry[1:])
        if labels is not None and len(pos):
            self._carry = (seen.start + int(pos[-1]), labels[-1].copy(),
                           None if soft is None else soft[-1].copy())
        hard = relevant_mask(labels, self.cfg.relevant_ids, (len(pos), *self.out_hw))
        if soft is None:  # no segmenter: every pixel is relevant with probability 1
            soft = hard.astype(np.float32)
        return labels, hard, soft, computed, flows, features

    def replay(self, segmenter, chunks) -> list[ChunkRelevance]:
        """Rebuild the previous-frame state from the last chunks before a resumed one.

        chunks: (rgb, grey, pos, observed) of each, oldest first, all already :meth:`observe`-d
        (``observed`` is what that call returned; ``pos`` the positions its frames would be
        scored at). Returns their relevance, for the cues, which replay them too; chunks with
        nothing to score give none."""
        return [self.chunk(segmenter, rgb, grey, pos, observed=seen)
                for rgb, grey, pos, seen in chunks if len(pos)]

    def chunk(self, segmenter, rgb: np.ndarray, grey: np.ndarray, pos: np.ndarray,
              predictor_flows: np.ndarray | None = None, observed: Observed | None = None,
              segmented: Segmented | None = None) -> ChunkRelevance:
        """Relevance of the frames at ``pos`` of the chunk last passed to :meth:`observe`
        (or of the earlier one that ``observed`` describes, as :meth:`replay` needs).

        rgb: (N, H, W, 3) uint8 source frames; grey: (N, h, w) uint8; pos: (M,) increasing
        positions; predictor_flows: the flow predictor's flows for these frames, or None;
        segmented: :meth:`segment` of the same frames, already run (None: run it here).
        """
        seen = observed or self._observed
        labels, hard, soft, computed, flows, features = self._maps(
            segmenter, rgb, grey, pos, predictor_flows, seen, segmented)
        cons, cons_soft = hard.copy(), soft.copy()
        prev = self._prev
        for i, p in enumerate(pos):
            frame = seen.start + int(p)
            if prev is not None and prev[0] == frame - 1:
                flow = flows.back(i)
                if flow is not None:
                    cons[i] = consistent(hard[i], warp_to_current(prev[1], flow, nearest=True))
                    cons_soft[i] = consistent(soft[i], warp_to_current(prev[2], flow,
                                                                       nearest=False))
            prev = (frame, hard[i], soft[i])
        self._prev = (prev[0], prev[1].copy(), prev[2].copy()) if prev is not None else None
        maps = RelevanceMaps(soft=soft, consistent=cons, consistent_soft=cons_soft,
                             ignore_user=self.ignore_user, ignore_auto=seen.auto[pos],
                             auto_in_combined=self.cfg.auto_mask)
        return ChunkRelevance(hard, None if labels is None else computed, maps, flows.dis_calls,
                              labels, seen.start + np.asarray(pos, dtype=np.int64), flows,
                              features)
