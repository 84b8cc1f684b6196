"""``--seg-every K``: segment every K-th scored frame, carry the class map to the frames between.

The scored frames are counted from the video's first scored frame (``first``, the
predictor's history): frames first, first + K, first + 2K, ... are *keyframes* and go through
the segmenter, wherever the chunks of ``--batch`` frames begin. Every other frame t takes the
class map of frame t-1 (of the chunk before, at a chunk's first frame), remapped by the dense
optical flow from x_t back to x_{t-1} (DIS, OpenCV's ``medium`` preset, on the analysis-size
grey frames) with nearest-neighbour sampling, so labels stay labels. So any ``--batch`` gives
the same maps, and the batch size stays out of the config hash; a resumed scan rebuilds the
map of the frame before its first chunk (:meth:`VideoRelevance.replay`), and a frame whose
predecessor has no map (one after a gap) is a keyframe too. (Scans before this change restarted keyframes
at every chunk; their tables keep ``batch`` in their config hash.)

The flow x_t -> x_{t-1} is exactly what the ``flow`` predictor computes to predict frame
t+1, so with that predictor it is reused (:attr:`cornermine.predict.base.Prediction.flows`);
only the last frame of a chunk, or every frame with another predictor, costs one DIS call.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from cornermine.relevance.maps import warp_to_current

DIS_PRESET = cv2.DISOPTICAL_FLOW_PRESET_MEDIUM  # the flow predictor's; see its fingerprint


def propagate(labels: np.ndarray, flow: np.ndarray) -> np.ndarray:
    """Carry a class map one frame forward.

    labels: (H, W) uint8 trainIds of frame t-1. flow: (H, W, 2) float32, for each pixel q
    of frame t the offset (dx, dy) to where it was in frame t-1 (DIS from x_t to x_{t-1}).
    Returns (H, W) uint8: labels[q + flow(q)], nearest neighbour, borders replicated.
    """
    return warp_to_current(labels, flow, nearest=True)


@dataclass(frozen=True)
class Segmented:
    """The segmenter's output for a chunk's keyframes (:meth:`Keyframes.segment`).

    pos: (M,) the scored positions it was made for; key: (M,) bool, the keyframes among them;
    labels: (K, h, w) uint8 trainIds of the K keyframes, or None (no segmenter); soft: (K, h, w)
    float32 relevant-class probability or None; features: (K, h_f, w_f, C_f) float32 or None.
    """

    pos: np.ndarray
    key: np.ndarray
    labels: np.ndarray | None
    soft: np.ndarray | None
    features: np.ndarray | None


class ChunkFlows:
    """The flow from each scored frame of a chunk back to the frame before it, computed at
    most once (DIS) and shared by keyframe carrying and temporal consistency.

    grey: (N, h, w) uint8 chunk; pos: (M,) scored positions; predictor_flows: the flow
    predictor's (M, h, w, 2) flows (``[j]`` from pos[j]-1 back to pos[j]-2) or None;
    before: (h, w) uint8 grey frame preceding the chunk (for a frame at position 0) or None.
    """

    def __init__(self, dis, grey: np.ndarray, pos: np.ndarray,
                 predictor_flows: np.ndarray | None, before: np.ndarray | None = None) -> None:
        self._dis, self.grey, self.pos = dis, grey, pos
        self.predictor_flows, self.before = predictor_flows, before
        self._cache: dict[int, np.ndarray] = {}
        self.dis_calls = 0

    def back(self, i: int) -> np.ndarray | None:
        """(h, w, 2) float32 flow from frame pos[i] back to its predecessor; None when the
        predecessor is not at hand (position 0 without ``before``)."""
        if i not in self._cache:
            p, m = int(self.pos[i]), len(self.pos)
            # the predictor's flow for frame pos[i]+1 runs from pos[i] back to pos[i]-1
            if self.predictor_flows is not None and i + 1 < m and self.pos[i + 1] == p + 1:
                self._cache[i] = self.predictor_flows[i + 1]
            else:
                prev = self.grey[p - 1] if p > 0 else self.before
                if prev is None:
                    return None
                self.dis_calls += 1
                self._cache[i] = self._dis.calc(np.ascontiguousarray(self.grey[p]),
                                                np.ascontiguousarray(prev), None)
        return self._cache[i]


def _frames(rgb: np.ndarray, at: np.ndarray) -> np.ndarray:
    """``rgb[at]``; a view where ``at`` is a run of consecutive positions (every frame at
    K = 1), not a copy of up to a whole chunk at source resolution."""
    if len(at) and at[-1] - at[0] == len(at) - 1 and (np.diff(at) == 1).all():
        return rgb[int(at[0]):int(at[-1]) + 1]
    return rgb[at]


class Keyframes:
    """Class maps of a chunk's scored frames with the segmenter run on keyframes only.

    every: K >= 1 (1 segments every frame, as the paper does).
    """

    def __init__(self, every: int, first: int = 0) -> None:
        self.every = max(1, int(every))
        self.first = int(first)  # the video's first scored frame: keyframes count from it
        self._dis = cv2.DISOpticalFlow_create(DIS_PRESET)

    def flow_back(self, cur: np.ndarray, prev: np.ndarray) -> np.ndarray:
        """(H, W, 2) float32 DIS flow from grey frame ``cur`` back to ``prev`` (both uint8)."""
        return self._dis.calc(np.ascontiguousarray(cur), np.ascontiguousarray(prev), None)

    def chunk_flows(self, grey: np.ndarray, pos: np.ndarray, predictor_flows=None,
                    before: np.ndarray | None = None) -> ChunkFlows:
        return ChunkFlows(self._dis, grey, pos, predictor_flows, before)

    def maps(self, segmenter, rgb: np.ndarray, grey: np.ndarray, pos: np.ndarray,
             out_hw: tuple[int, int], predictor_flows: np.ndarray | None = None
             ) -> tuple[np.ndarray | None, np.ndarray]:
        """(class maps (M, h, w) uint8 or None, computed (M,) bool) for the frames at ``pos``
        of a chunk that is the start of its video (no map before it).

        rgb: (N, H, W, 3) uint8 chunk at source size; grey: (N, h, w) uint8 at the analysis
        size; pos: (M,) increasing chunk positions of the scored frames.
        predictor_flows: (M, h, w, 2) the flow predictor's flows for the same frames
        (``flows[j]`` goes from x at pos[j]-1 back to pos[j]-2), or None.
        ``computed[i]`` is True where the segmenter ran, False where the map was carried.
        """
        maps, _, computed, _ = self.relevance(segmenter, rgb, pos, out_hw,
                                              self.chunk_flows(grey, pos, predictor_flows), None)
        return maps, computed

    def key_mask(self, segmenter, pos: np.ndarray, start: int = 0,
                 carried: bool = True) -> np.ndarray:
        """(M,) bool: which of the scored frames at ``pos`` of a chunk whose first frame is
        frame ``start`` of the video go through the segmenter: every K-th counted from
        :attr:`first`, and any frame whose predecessor is not scored (a gap, the video's first
        scored frame) or, at the chunk's first position, whose map is not ``carried`` over."""
        m = len(pos)
        if self.every == 1 or segmenter.name == "none":
            return np.ones(m, dtype=bool)
        frame = start + np.asarray(pos, dtype=np.int64)
        key = (frame - self.first) % self.every == 0
        key[np.flatnonzero(np.diff(pos) != 1) + 1] = True  # a non-consecutive frame starts afresh
        if m and (pos[0] != 0 or frame[0] <= self.first or not carried):
            key[0] = True  # the frame before it has no map to carry
        return key

    def segment(self, segmenter, rgb: np.ndarray, pos: np.ndarray, out_hw: tuple[int, int],
                relevant_ids: tuple[int, ...] | None, start: int = 0,
                carried: bool = True) -> Segmented:
        """The network's part of :meth:`relevance`: the segmenter on the chunk's keyframes
        (:meth:`key_mask`; ``carried``: whether the map of the frame before the chunk will be
        at hand).

        It holds no state of the video, so it may run ahead, in another thread, while the
        chunk before is scored."""
        from cornermine.segment.base import segment_with_features

        key = self.key_mask(segmenter, pos, start, carried)
        frames = _frames(rgb, pos[key])
        if relevant_ids is None:
            return Segmented(pos, key, segmenter.segment(frames, out_hw), None, None)
        return Segmented(pos, key, *segment_with_features(segmenter, frames, out_hw, relevant_ids))

    def relevance(self, segmenter, rgb: np.ndarray, pos: np.ndarray, out_hw: tuple[int, int],
                  flows: ChunkFlows, relevant_ids: tuple[int, ...] | None,
                  segmented: Segmented | None = None,
                  before: tuple[np.ndarray, np.ndarray | None] | None = None
                  ) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray, np.ndarray | None]:
        """(class maps, relevant-class probability maps (M, h, w) float32 or None, computed,
        features (M, h_f, w_f, C_f) float32 or None).

        As :meth:`maps`; with ``relevant_ids`` the probability maps come from the same
        segmenter calls (:func:`cornermine.segment.base.segment_with_features`) and are carried
        to the frames between keyframes by the same flows, bilinearly. Features, where the
        segmenter gives them, exist on keyframes only (the rows of carried frames are NaN).
        segmented: :meth:`segment` of the same frames, already run (None: run it here, as for
        the start of a video). before: (labels (h, w) uint8, relevant probability (h, w)
        float32 or None) of the frame before the chunk, carried to its first frame where that
        is not a keyframe.
        """
        if segmented is None:
            segmented = self.segment(segmenter, rgb, pos, out_hw, relevant_ids,
                                     carried=before is not None)
        elif not np.array_equal(segmented.pos, pos):
            raise ValueError("segmented: made for other positions than pos")
        key, seg, seg_soft, seg_feats = (segmented.key, segmented.labels, segmented.soft,
                                         segmented.features)
        m = len(pos)
        if key.all() or seg is None:
            return seg, seg_soft if seg is not None else None, np.ones(m, dtype=bool), seg_feats
        out = np.empty((m, *out_hw), dtype=np.uint8)
        out[key] = seg
        soft = feats = None
        if seg_soft is not None:
            soft = np.empty((m, *out_hw), dtype=np.float32)
            soft[key] = seg_soft
        if seg_feats is not None:  # no features where no network ran
            feats = np.full((m, *seg_feats.shape[1:]), np.nan, dtype=np.float32)
            feats[key] = seg_feats
        for i in np.flatnonzero(~key):
            flow = flows.back(i)
            if i == 0:
                if before is None or flow is None or (soft is not None and before[1] is None):
                    raise ValueError("segmented: the chunk's first frame is carried, but the "
                                     "map or the grey frame before the chunk is missing")
                out[0] = propagate(before[0], flow)
                if soft is not None:
                    soft[0] = warp_to_current(before[1], flow, nearest=False)
                continue
            out[i] = propagate(out[i - 1], flow)
            if soft is not None:
                soft[i] = warp_to_current(soft[i - 1], flow, nearest=False)
        return out, soft, key, feats
