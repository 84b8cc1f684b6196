"""A small ByteTrack-style tracker of detector boxes (Zhang et al., ByteTrack, ECCV 2022).

Each track is a constant-velocity Kalman filter on its box's centre and size
(:mod:`cornermine.detect.kalman`). A frame's step:

1. every track is predicted one frame ahead and moved by the camera's own motion (the 2x3
   affine that the scan fits to the flow, :func:`cornermine.cues.ego.fit_camera_motion`);
2. on a frame without detections (``--detect-every`` K > 1) the prediction is the box;
3. else two-stage association by IoU (the Hungarian assignment of 1 - IoU): the confident
   detections (score >= HIGH) with the confirmed and lost tracks, then the weak ones
   (LOW <= score < HIGH) with the confirmed tracks still unmatched, then the confident ones left
   with the tentative tracks;
4. a confident detection left over starts a tentative track (confirmed at once on the
   tracker's first detection frame, else on its second hit); an unmatched tentative track
   dies; an unmatched confirmed one is lost, and dies after MAX_MISSES detection frames
   without a match or once its box leaves the frame.

Per track and frame it exposes the Mahalanobis distance of the innovation (0 where no box was
matched), its age, hits and frames since its last match, from which cue columns can be built.
The tracker's whole state is plain data (:meth:`ByteTracker.state`), so that a resumed scan
continues exactly where the committed part ended. Boxes are (x0, y0, x1, y1) pixels of the
analysis frame; no I/O here.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cornermine.detect import kalman
from cornermine.detect.boxes import iou_matrix

HIGH = 0.5  # detections at least this confident are matched first and may start a track
LOW = 0.1  # weaker ones only continue confirmed tracks; below it they are ignored
MATCH_IOU = (0.2, 0.5, 0.3)  # least IoU of a match in stages 1, 2 and 3 (ByteTrack's 0.8, 0.5, 0.7 as 1 - IoU)
CONFIRM_HITS = 2  # matches that make a tentative track confirmed
MAX_MISSES = 30  # detection frames a lost track waits for a match
# The states a track reports in a frame (cues.objects.EVENTS has them too).
EVENTS = ("appeared", "tracked", "lost")


@dataclass(frozen=True)
class Detections:
    """One frame's detections: boxes (K, 4) float pixels, scores (K,) in 0..1, labels K class names."""

    boxes: np.ndarray
    scores: np.ndarray
    labels: tuple[str, ...]

    @classmethod
    def empty(cls) -> Detections:
        return cls(np.zeros((0, 4)), np.zeros(0), ())


@dataclass
class Track:
    """One track: its filter (mean (8,), cov (8, 8)), class, state (``tentative``,
    ``confirmed`` or ``lost``), ``age`` (frames since its first), ``hits`` (matches),
    ``since_match`` (frames since its last match) and ``misses`` (detection frames since)."""

    track_id: int
    mean: np.ndarray
    cov: np.ndarray
    label: str
    state: str = "tentative"
    age: int = 0
    hits: int = 1
    since_match: int = 0
    misses: int = 0

    def to_dict(self) -> dict:
        return {"id": self.track_id, "mean": self.mean.tolist(), "cov": self.cov.tolist(),
                "label": self.label, "state": self.state, "age": self.age, "hits": self.hits,
                "since_match": self.since_match, "misses": self.misses}

    @classmethod
    def from_dict(cls, d: dict) -> Track:
        return cls(int(d["id"]), np.array(d["mean"], np.float64), np.array(d["cov"], np.float64),
                   str(d["label"]), str(d["state"]), int(d["age"]), int(d["hits"]),
                   int(d["since_match"]), int(d["misses"]))


@dataclass(frozen=True)
class TrackView:
    """A confirmed track in one frame: ``box`` (4,) pixels; ``confidence`` the detector's for
    the box matched in this frame, None where it was carried or missed; ``event`` one of
    :data:`EVENTS`; ``mahalanobis`` of this frame's innovation (0.0 without a match)."""

    track_id: int
    box: np.ndarray
    label: str
    confidence: float | None
    event: str
    mahalanobis: float
    age: int
    hits: int
    since_match: int


def assign(iou: np.ndarray, min_iou: float) -> list[tuple[int, int]]:
    """(row, column) pairs of the assignment that maximises the summed IoU, keeping pairs of at
    least ``min_iou``; sorted by row."""
    if iou.size == 0:
        return []
    from scipy.optimize import linear_sum_assignment

    rows, cols = linear_sum_assignment(1.0 - iou)
    return sorted((int(r), int(c)) for r, c in zip(rows, cols) if iou[r, c] >= min_iou)


@dataclass
class ByteTracker:
    """The tracks of one video. ``width``, ``height``: the analysis frame, pixels."""

    width: int
    height: int
    tracks: list[Track] = field(default_factory=list)
    next_id: int = 1
    detection_frames: int = 0  # frames with detections seen so far

    def step(self, detections: Detections | None, motion: np.ndarray | None = None
             ) -> list[TrackView]:
        """Advance one frame; the confirmed tracks in it, by id. detections: None on a frame
        the detector skipped. motion: (2, 3) frame t-1 -> t pixel map of the camera's motion
        (:func:`cornermine.detect.kalman.forward_affine`), None for none."""
        for t in self.tracks:
            t.mean, t.cov = kalman.predict(t.mean, t.cov)
            if motion is not None:
                t.mean, t.cov = kalman.ego_warp(t.mean, t.cov, motion)
            t.age += 1
            t.since_match += 1
        self.tracks = [t for t in self.tracks if self._inside(t)]
        if detections is None:
            return [self._view(t, None, "tracked", 0.0) for t in self.tracks if t.state == "confirmed"]
        return self._associate(detections)

    def _associate(self, det: Detections) -> list[TrackView]:
        first = self.detection_frames == 0
        self.detection_frames += 1
        scores = np.asarray(det.scores, np.float64)
        boxes = np.asarray(det.boxes, np.float64).reshape(-1, 4)
        high = [i for i in range(len(scores)) if scores[i] >= HIGH]
        low = [i for i in range(len(scores)) if LOW <= scores[i] < HIGH]
        matches: dict[int, int] = {}  # index into self.tracks -> detection index

        def stage(track_ix: list[int], det_ix: list[int], min_iou: float) -> list[int]:
            if not track_ix or not det_ix:
                return det_ix
            pred = np.array([kalman.state_to_box(self.tracks[k].mean) for k in track_ix])
            pairs = assign(iou_matrix(pred, boxes[det_ix]), min_iou)
            for r, c in pairs:
                matches[track_ix[r]] = det_ix[c]
            used = {c for _, c in pairs}
            return [d for j, d in enumerate(det_ix) if j not in used]

        active = [k for k, t in enumerate(self.tracks) if t.state in ("confirmed", "lost")]
        high_left = stage(active, high, MATCH_IOU[0])
        stage([k for k, t in enumerate(self.tracks) if t.state == "confirmed" and k not in matches],
              low, MATCH_IOU[1])
        high_left = stage([k for k, t in enumerate(self.tracks) if t.state == "tentative"],
                          high_left, MATCH_IOU[2])
        views: list[TrackView] = []
        kept: list[Track] = []
        for k, t in enumerate(self.tracks):
            if k in matches:
                d = matches[k]
                t.mean, t.cov, dist = kalman.update(t.mean, t.cov, kalman.box_to_measurement(boxes[d]))
                t.hits += 1
                t.since_match = t.misses = 0
                t.label = det.labels[d]
                event = "tracked"
                if t.state == "tentative" and t.hits >= CONFIRM_HITS:
                    event = "appeared"
                if t.state != "tentative" or event == "appeared":
                    t.state = "confirmed"
                    views.append(self._view(t, float(scores[d]), event, dist))
                kept.append(t)
            elif t.state == "confirmed":
                t.state, t.misses = "lost", 1
                views.append(self._view(t, None, "lost", 0.0))
                kept.append(t)
            elif t.state == "lost":
                t.misses += 1
                if t.misses <= MAX_MISSES:
                    kept.append(t)
            # an unmatched tentative track dies
        for d in high_left:
            mean, cov = kalman.initiate(kalman.box_to_measurement(boxes[d]))
            t = Track(self.next_id, mean, cov, det.labels[d], "confirmed" if first else "tentative")
            self.next_id += 1
            kept.append(t)
            if first:
                views.append(self._view(t, float(scores[d]), "appeared", 0.0))
        self.tracks = kept
        return sorted(views, key=lambda v: v.track_id)

    def _inside(self, t: Track) -> bool:
        """Whether a track's box still has area and overlaps the frame."""
        x0, y0, x1, y1 = kalman.state_to_box(t.mean)
        return (x1 > x0 and y1 > y0 and x1 > 0 and y1 > 0 and x0 < self.width
                and y0 < self.height and bool(np.isfinite(t.mean).all()))

    @staticmethod
    def _view(t: Track, confidence: float | None, event: str, dist: float) -> TrackView:
        return TrackView(t.track_id, kalman.state_to_box(t.mean), t.label, confidence, event,
                         dist, t.age, t.hits, t.since_match)

    def state(self) -> dict:
        """The whole tracker as JSON-able data (floats round-trip exactly through JSON)."""
        return {"next_id": self.next_id, "detection_frames": self.detection_frames,
                "tracks": [t.to_dict() for t in self.tracks]}

    @classmethod
    def from_state(cls, width: int, height: int, state: dict) -> ByteTracker:
        return cls(width, height, [Track.from_dict(t) for t in state["tracks"]],
                   int(state["next_id"]), int(state["detection_frames"]))
