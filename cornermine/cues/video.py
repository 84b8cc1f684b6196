"""One video's cues, chunk by chunk: semantic and feature-space prediction error, tracked
objects and ego-motion.

State carried across the chunks of a video (so memory stays flat in its length): the previous
scored frame's class map and relevant-class probability (semantic error), its segmenter
features (feature error), its fitted camera motion (ego shock) and the object tracker's
tracks (at most 3 boxes each). A frame whose predecessor was not scored (the first of a
video) has nothing to compare with: its cues are 0.0 (no evidence of surprise), as is the
ego shock of a frame whose predecessor had no motion. Without a segmenter (``--segmenter
none``) the semantic and object cues are NaN; ``feat_err`` is NaN also where the segmenter
gives no features (users' own models) and where this frame's or its predecessor's class map
was carried (``--seg-every`` > 1: no network ran there).
A resumed scan replays the last committed chunks that hold :data:`REPLAY_FRAMES` scored frames
through :meth:`VideoCues.chunk` first (``worker``), which rebuilds this state exactly, whatever
``--batch``.

The flows are the ones relevance already computed (:class:`cornermine.relevance.keyframes.ChunkFlows`):
the cues cost no extra flow.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cornermine.cues.ego import fit_camera_motion, motion_shock, motion_size
from cornermine.cues.features import frame_feature_error
from cornermine.cues.objects import HISTORY as TRACK_HISTORY
from cornermine.cues.semantic import semantic_error
from cornermine.detect.kalman import forward_affine
from cornermine.detect.tracker import ByteTracker, TrackView
from cornermine.relevance.maps import warp_to_current
from cornermine.segment.base import relevant_mask

TOP_OBJECTS = 3  # objects stored per frame (box, score) for export and report
# Scored frames a resumed scan replays: the tracker's, the longest memory (the other cues
# read t-1 only).
REPLAY_FRAMES = TRACK_HISTORY


def replay_tail(chunks: list, seg_every: int = 1) -> list:
    """The shortest tail of ``chunks`` ((rgb, grey, scoreable positions, observed) of committed
    chunks, oldest first) that holds REPLAY_FRAMES scoreable frames, and ``seg_every`` (so a
    keyframe, from which the carried class maps are as an uninterrupted scan's); all of them
    if fewer."""
    start = len(chunks)
    held = 0
    while start > 0 and held < max(REPLAY_FRAMES, seg_every):
        start -= 1
        held += len(chunks[start][2])
    return chunks[start:]


@dataclass(frozen=True)
class CueScores:
    """Cue columns of M scored frames (float64; 0.0 where a frame has no scored predecessor,
    NaN where the cue needs a segmenter that the scan does not have).

    sem_js: (M,) row-weighted Jensen-Shannon divergence between the flow-carried previous class
    map and this one (:mod:`cornermine.cues.semantic`). obj_max, obj_sum: (M,) the highest and
    the summed weighted unpredictability of the tracked objects (:mod:`cornermine.cues.objects`).
    ego_motion: (M,) camera motion, px/frame; ego_shock: (M,) its change from the previous frame,
    px/frame^2 (:mod:`cornermine.cues.ego`). feat_err: (M,) row-weighted cosine distance of
    the flow-carried previous segmenter features to this frame's on relevant cells
    (:mod:`cornermine.cues.features`). objects: M tuples of the frame's objects as
    (x0, y0, x1, y1, score, event, label, confidence, track) (store.tables.OBJECT_FIELDS), box
    as fractions of the analysis width and height: the top flow-tracked objects (label,
    confidence and track None), then the detector's tracks (score: the Mahalanobis distance of
    the innovation). tracks: M tuples of the detector's TrackView, empty without a detector.
    """

    sem_js: np.ndarray
    obj_max: np.ndarray
    obj_sum: np.ndarray
    ego_motion: np.ndarray
    ego_shock: np.ndarray
    feat_err: np.ndarray
    objects: list[tuple]
    # per scored frame the detector's confirmed tracks (cornermine.detect.tracker.TrackView),
    # empty without a detector: what cue columns of the tracks are built from
    tracks: list[tuple] = ()  # type: ignore[assignment]

    COLUMNS = ("sem_js", "obj_max", "obj_sum", "ego_motion", "ego_shock", "feat_err")


class VideoCues:
    """The cues of one video; ``relevant_ids`` are the trainIds that count as road users."""

    def __init__(self, height: int, width: int, relevant_ids: tuple[int, ...],
                 detector: bool = False, tracker_state: dict | None = None) -> None:
        self.hw = (height, width)
        self.relevant_ids = tuple(relevant_ids)
        self._tracker = None  # built on the first class map (none without a segmenter)
        # The detector's tracks: continued from a committed part's state on a resume (the
        # replayed chunks do not step it), else new; None without a detector.
        self._boxes: ByteTracker | None = None
        if detector:
            self._boxes = (ByteTracker.from_state(width, height, tracker_state) if tracker_state
                           else ByteTracker(width, height))
        # (frame, labels, soft, affine, features) of the last scored frame
        self._prev: tuple | None = None

    def tracker_state(self) -> dict | None:
        """The detector tracker's state as plain data (None without a detector)."""
        return None if self._boxes is None else self._boxes.state()

    def chunk(self, rel, detections: list | None = None) -> CueScores:
        """Cues of the M scored frames of one chunk, in order.

        rel: :class:`cornermine.relevance.video.ChunkRelevance` of those frames (its labels,
        relevant-class probability ``maps.soft``, hard mask, frame numbers, flows and the
        segmenter's features). detections: per frame the detector's
        :class:`~cornermine.detect.tracker.Detections` in analysis pixels, or None where it
        skipped the frame; None for the whole chunk leaves the detector's tracker alone (no
        detector, or a chunk replayed on a resume, whose tracker state is restored instead).
        """
        h, w = self.hw
        m = len(rel.frames)
        out = {c: np.zeros(m) for c in CueScores.COLUMNS}
        out["feat_err"] = np.full(m, np.nan)
        if rel.labels is None:
            out.update(sem_js=np.full(m, np.nan), obj_max=np.full(m, np.nan),
                       obj_sum=np.full(m, np.nan))
        feats_all = rel.features
        objects: list[tuple] = []
        tracks: list[tuple] = []
        if rel.labels is not None and self._tracker is None:
            from cornermine.cues.objects import ObjectTracker

            self._tracker = ObjectTracker(h, w, keep=TOP_OBJECTS)
        for i in range(m):
            frame = int(rel.frames[i])
            prev = self._prev if self._prev is not None and self._prev[0] == frame - 1 else None
            flow = rel.flows.back(i) if prev is not None else None
            labels = None if rel.labels is None else rel.labels[i]
            soft = rel.maps.soft[i]
            affine = fit_camera_motion(flow, ~rel.mask[i]) if flow is not None else None
            if affine is not None:
                out["ego_motion"][i] = motion_size(affine, h, w)
                if prev[3] is not None:
                    out["ego_shock"][i] = motion_shock(affine, prev[3], h, w)
            carried = None
            if labels is not None and flow is not None and prev[1] is not None:
                carried = warp_to_current(prev[1], flow, nearest=True)
                carried_soft = warp_to_current(prev[2], flow, nearest=False)
                out["sem_js"][i] = semantic_error(labels[None], soft[None], carried[None],
                                                  carried_soft[None], self.relevant_ids)[0]
            # features only where the network ran on this frame (not a carried class map)
            feats = None
            if feats_all is not None and (rel.computed is None or rel.computed[i]):
                feats = feats_all[i]
            if feats is not None:
                if prev is None or flow is None:
                    out["feat_err"][i] = 0.0  # nothing to compare with, as the other cues
                elif prev[4] is not None and carried is not None:
                    out["feat_err"][i] = frame_feature_error(
                        feats, prev[4], flow, rel.mask[i],
                        relevant_mask(carried, self.relevant_ids, carried.shape))
            if self._tracker is not None and labels is not None:
                result = self._tracker.step(rel.mask[i], flow)
                if flow is not None:
                    out["obj_max"][i], out["obj_sum"][i] = result.score_max, result.score_sum
                objects.append(tuple((o.box[0] / w, o.box[1] / h, o.box[2] / w, o.box[3] / h,
                                      o.score, o.event, None, None, None) for o in result.top))
            else:
                objects.append(())
            if self._boxes is not None and detections is not None:
                views = tuple(self._boxes.step(detections[i], None if affine is None
                                               else forward_affine(affine)))
                tracks.append(views)
                objects[-1] += tuple(track_object(v, w, h) for v in views)
            self._prev = (frame, labels, soft, affine, feats)
        if self._prev is not None and m:  # copies: the chunk's arrays are not kept alive
            f, lab, sft, aff, ft = self._prev
            self._prev = (f, None if lab is None else lab.copy(), sft.copy(), aff,
                          None if ft is None else ft.copy())
        return CueScores(objects=objects, tracks=tracks, **out)


def track_object(view: TrackView, width: int, height: int) -> tuple:
    """One detector track in a frame as a stored object (store.tables.OBJECT_FIELDS): box as
    fractions of the frame, clipped to it; score its innovation's Mahalanobis distance."""
    x0, y0, x1, y1 = np.clip(view.box / np.array([width, height, width, height]), 0.0, 1.0)
    return (float(x0), float(y0), float(x1), float(y1), view.mahalanobis, view.event, view.label,
            view.confidence, view.track_id)
