"""Object-level unpredictability: relevant objects tracked with the flow, each scored by how far
it departs from its own recent track. Pure numpy/cv2 on arrays, no I/O.

Per frame t:

1. **Instances** are the 8-connected components of the relevant mask with at least
   ``min_area`` pixels (:func:`components`).
2. **Tracking**: frame t-1's component label image is carried to frame t with the flow from t
   back to t-1 (nearest neighbour, :func:`cornermine.relevance.maps.warp_to_current`); pixel
   overlaps between carried tracks and current components (:func:`overlap_counts`) are matched
   one-to-one, largest overlap first (:func:`greedy_match`).
3. **Prediction** from the track's own last 2-3 boxes (:func:`predict_box`): constant velocity
   of the box centre and a constant scale rate of width and height.
4. **Departure** of the observed box from the predicted one: 1 - IoU (:func:`departure`).
   It takes position and scale errors in one number, is scale-free (a car 5 px off counts
   the same at any distance relative to its size), is 0 for a perfect prediction and at most
   1 (disjoint boxes), so one object cannot outweigh the rest without bound. Centre error
   over box size, the alternative, is unbounded and explodes for small, jittery boxes.
5. **Weights** (:func:`object_weight`): nearness, the paper's row weight of the box's lowest
   row (bottom row 1, top row 0), times size, sqrt(box area / frame area), so that a near,
   large road user doing something unforeseen counts most.

Events, one :class:`TrackedObject` each (score = departure x weights):

* ``moved``: a matched track; scored once it has >= 2 past boxes (before that it has no
  velocity, and scores 0).
* ``appeared``: a component that no carried track covers (no track gives it LINK_SHARE of
  its pixels): a full departure (1) times its weights, times BORDER_ENTRY when its box
  touches the image border. Entering across the border is how normal traffic comes into
  view (an overtaking car, a parked car at the side while driving on); appearing inside the
  frame is what an object does that nothing foretold (a pedestrian stepping out, a
  segmentation of something sudden).
* ``vanished``: an unmatched track that did not go into another component; scored with its
  predicted box's weights when it had >= 2 boxes and that box stays off the border (leaving
  across the border is normal).
* ``merged``: a current component that took at least MERGE_SHARE of the pixels of a track
  other than its match (counted against the track's area in frame t-1: the carried label
  image also holds a moving object's ghost, where background now samples its old place) (two
  objects touching, one occluding another); each merged track, the matched one included, is
  scored against the merged box.
* ``split``: an unmatched component that takes LINK_SHARE of its pixels from a track that
  matched another component (a rider leaving the bicycle, two touching cars separating);
  each part, the matched one included, is scored against the parent's prediction.

Merged and split objects restart their box history (their box jumped for a reason that is
not motion). **Bounded state**: the output for frame t depends only on frames t-3..t: the
history holds at most 3 boxes, every decision (components, matches, events) depends on two
consecutive frames only, a vanished or merged track is dropped at once, and track ids do not
enter any score or ordering. A tracker that starts afresh 3 frames before t therefore gives
frame t exactly the same result (ids aside: those are counters of one tracker).

Cost, measured once with ``time.process_time`` over the first 40 frames of
examples/data/solidWhiteRight.mp4 at 512x256 (ESPNetv2 masks, DIS flow; 2-10 tracks alive, on
a loaded 2-core machine, so noisy): about 5 ms per frame.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from cornermine.relevance.maps import warp_to_current

Box = tuple[float, float, float, float]  # x0, y0, x1, y1 in analysis pixels, x1 and y1 exclusive

# A pedestrian 20-30 m ahead is about 12 x 4 px at 512x256 with a dashcam's field of view
# (90-120 degrees): 40 px keeps it and drops segmentation speckle, whose size weight
# sqrt(40 / 131072) < 0.02 would make it count little anyway.
MIN_AREA = 40
KEEP = 3
HISTORY = 3  # boxes kept per track: frame t depends on t-3..t only
LINK_SHARE = 0.1  # a track and a component may match when this share of either is shared
MERGE_SHARE = 0.5  # an unmatched track merged into a component that took this share of it
BORDER_MARGIN = 2.0  # px: a box this near the image edge touches the border
BORDER_ENTRY = 0.1  # an object entering across the border is normal traffic: a tenth counts

# The events of the flow-tracked objects, then those of the detector's tracks
# (cornermine.detect.tracker.EVENTS: "appeared" is the flow objects' word too).
EVENTS = ("moved", "appeared", "vanished", "merged", "split", "tracked", "lost")
# How merges and splits are scored: "union" (the default) compares the merged box with the union
# of the merged tracks' predicted boxes and the union of the split parts with the parent's
# prediction, so that a segmentation that breaks up and rejoins (or one road user passing
# behind another) costs only what the whole moved unforeseen; "each" scores every merged
# track and every part on its own against the merged box / the parent's prediction.
TOPOLOGY = ("union", "each")


def box_union(boxes: Sequence[Sequence[float]]) -> Box:
    """The smallest box holding every box of ``boxes`` (non-empty)."""
    return (min(b[0] for b in boxes), min(b[1] for b in boxes), max(b[2] for b in boxes),
            max(b[3] for b in boxes))


@dataclass(frozen=True)
class TrackedObject:
    """One object's cue in one frame.

    box: x0, y0, x1, y1 in analysis pixels (x1, y1 exclusive); the predicted box for a
    vanished track. score: departure x weights, >= 0. event: one of :data:`EVENTS`.
    track_id: the tracker's counter (stable within one tracker; not part of any score).
    """

    box: tuple[float, float, float, float]
    score: float
    event: str
    track_id: int


@dataclass(frozen=True)
class ObjectFrame:
    """One frame's object cues.

    score_max, score_sum: max and sum of the weighted scores over all objects of the frame
    (vanished and merged tracks included; 0.0 when none). count: tracks alive in this frame
    (its components with at least ``min_area`` pixels). top: objects with a positive score,
    highest first, at most ``keep``.
    """

    score_max: float
    score_sum: float
    count: int
    top: tuple[TrackedObject, ...]


# --- box maths -------------------------------------------------------------------------------

def box_area(box: Sequence[float]) -> float:
    """Area in px² of an (x0, y0, x1, y1) box; 0 for an empty one."""
    return max(0.0, box[2] - box[0]) * max(0.0, box[3] - box[1])


def box_iou(a: Sequence[float], b: Sequence[float]) -> float:
    """Intersection over union of two boxes, in [0, 1] (0 when both are empty)."""
    inter = box_area((max(a[0], b[0]), max(a[1], b[1]), min(a[2], b[2]), min(a[3], b[3])))
    union = box_area(a) + box_area(b) - inter
    return inter / union if union > 0 else 0.0


def _centre_size(box: Sequence[float]) -> tuple[float, float, float, float]:
    """(centre x, centre y, width, height) of a box."""
    return (box[0] + box[2]) / 2, (box[1] + box[3]) / 2, box[2] - box[0], box[3] - box[1]


def predict_box(history: Sequence[Box]) -> Box | None:
    """The next box of a track from its last 2-3 boxes (oldest first); None with fewer than 2.

    Constant velocity of the centre and a constant scale rate of width and height, both
    taken over the whole history (with 3 boxes: half the change from the first to the last,
    which damps one frame's segmentation jitter) and applied to the last box.
    """
    if len(history) < 2:
        return None
    steps = len(history) - 1
    cx0, cy0, w0, h0 = _centre_size(history[0])
    cx1, cy1, w1, h1 = _centre_size(history[-1])
    cx, cy = cx1 + (cx1 - cx0) / steps, cy1 + (cy1 - cy0) / steps
    w, h = w1 * (w1 / w0) ** (1 / steps), h1 * (h1 / h0) ** (1 / steps)
    return (float(cx - w / 2), float(cy - h / 2), float(cx + w / 2), float(cy + h / 2))


def departure(predicted: Sequence[float], observed: Sequence[float]) -> float:
    """1 - IoU(predicted, observed), in [0, 1]: 0 where the track went as predicted."""
    return 1.0 - box_iou(predicted, observed)


def nearness(box: Sequence[float], height: int) -> float:
    """The paper's row weight of the box's lowest row (y1 - 1): 1 at the bottom row of the
    frame, 0 at the top, clipped to [0, 1] (as :func:`cornermine.score.row_weights`)."""
    if height <= 1:
        return 1.0
    return float(np.clip((box[3] - 1.0) / (height - 1), 0.0, 1.0))


def size_weight(box: Sequence[float], height: int, width: int) -> float:
    """sqrt(box area / frame area), in [0, 1] for a box inside the frame."""
    return float(np.sqrt(box_area(box) / (height * width)))


def object_weight(box: Sequence[float], height: int, width: int) -> float:
    """Nearness x size: what one unit of departure of this box counts."""
    return nearness(box, height) * size_weight(box, height, width)


def touches_border(box: Sequence[float], height: int, width: int,
                   margin: float = BORDER_MARGIN) -> bool:
    """Whether a box reaches within ``margin`` px of an image edge (or beyond it)."""
    return (box[0] <= margin or box[1] <= margin
            or box[2] >= width - margin or box[3] >= height - margin)


# --- components and matching -----------------------------------------------------------------

def components(relevant: np.ndarray, min_area: int = MIN_AREA
               ) -> tuple[np.ndarray, list[Box], np.ndarray]:
    """The objects of one frame: 8-connected components of the relevant mask.

    relevant: (H, W) bool. Returns ((H, W) uint16 labels, 0 = none and 1..m the components
    with at least ``min_area`` pixels in order of their top-left pixel; their m boxes;
    (m,) int64 pixel counts).
    """
    n, labels, stats, _ = cv2.connectedComponentsWithStats(
        np.ascontiguousarray(relevant, dtype=np.uint8), connectivity=8)
    keep = np.flatnonzero(stats[1:, cv2.CC_STAT_AREA] >= min_area) + 1
    if len(keep) >= np.iinfo(np.uint16).max:  # cannot happen at min_area >= 2 on 512x256
        raise ValueError(f"{len(keep)} components do not fit uint16 labels")
    lut = np.zeros(n, dtype=np.uint16)
    lut[keep] = np.arange(1, len(keep) + 1)
    x, y, w, h, area = (stats[keep, c] for c in (cv2.CC_STAT_LEFT, cv2.CC_STAT_TOP,
                                                cv2.CC_STAT_WIDTH, cv2.CC_STAT_HEIGHT,
                                                cv2.CC_STAT_AREA))
    boxes = [(float(a), float(b), float(a + c), float(b + d)) for a, b, c, d in zip(x, y, w, h)]
    return lut[labels], boxes, area.astype(np.int64)


def overlap_counts(carried: np.ndarray, current: np.ndarray, n_prev: int, n_cur: int
                   ) -> np.ndarray:
    """(n_prev + 1, n_cur + 1) int64 pixel counts: [i, j] pixels where the carried track label
    is i and the current component label is j (row and column 0: no object)."""
    flat = carried.astype(np.int64).ravel() * (n_cur + 1) + current.astype(np.int64).ravel()
    return np.bincount(flat, minlength=(n_prev + 1) * (n_cur + 1)).reshape(n_prev + 1, n_cur + 1)


def greedy_match(inter: np.ndarray, prev_area: np.ndarray, cur_area: np.ndarray,
                 link_share: float = LINK_SHARE) -> np.ndarray:
    """One-to-one matches of tracks to components, largest overlap first.

    inter: (n, m) overlaps of carried tracks and current components; prev_area: (n,) pixels
    of each track in frame t-1; cur_area: (m,) component pixels. A pair may match when its
    overlap is at least ``link_share`` of the track's pixels or of the component's pixels (a
    sliver does not link two objects). Ties go to the lower track, then component
    index. Returns (m,) int64: the matched track of each component, -1 for none.
    """
    n, m = inter.shape
    prev_of_cur = np.full(m, -1, dtype=np.int64)
    if n == 0 or m == 0:
        return prev_of_cur
    smaller = np.minimum(prev_area[:, None], cur_area[None, :])
    ii, jj = np.nonzero((inter > 0) & (inter >= link_share * smaller))
    order = np.lexsort((jj, ii, -inter[ii, jj]))
    taken = np.zeros(n, dtype=bool)
    for i, j in zip(ii[order], jj[order]):
        if not taken[i] and prev_of_cur[j] < 0:
            taken[i], prev_of_cur[j] = True, i
    return prev_of_cur


# --- the tracker -----------------------------------------------------------------------------

@dataclass(frozen=True)
class _Track:
    track_id: int
    history: tuple[Box, ...]  # at most HISTORY boxes, oldest first


class ObjectTracker:
    """Tracks the relevant objects of one video frame by frame; see the module docstring.

    height, width: the analysis grid. min_area: smallest component, px. keep: objects in
    :attr:`ObjectFrame.top`.
    """

    def __init__(self, height: int, width: int, *, min_area: int = MIN_AREA,
                 keep: int = KEEP, topology: str = "union") -> None:
        if topology not in TOPOLOGY:
            raise ValueError(f"topology must be one of {TOPOLOGY}, got {topology!r}")
        self.height, self.width = int(height), int(width)
        self.min_area, self.keep, self.topology = int(min_area), int(keep), topology
        self._next_id = 0
        self.reset()

    def reset(self) -> None:
        """Forget every track (a new video, a gap); ids keep counting up."""
        self._labels: np.ndarray | None = None
        self._areas = np.zeros(0, dtype=np.int64)
        self._tracks: list[_Track] = []

    def _new_id(self) -> int:
        self._next_id += 1
        return self._next_id

    def step(self, relevant: np.ndarray, flow_back: np.ndarray | None) -> ObjectFrame:
        """relevant: (H, W) bool mask of relevant classes of frame t. flow_back: (H, W, 2)
        float32, for each pixel q of frame t the offset (dx, dy) to where it was in frame t-1
        (DIS from x_t to x_{t-1}), or None when frame t-1 is not the frame before (first frame
        of a video, a gap): the tracker then starts afresh and scores nothing."""
        if relevant.shape != (self.height, self.width):
            raise ValueError(f"relevant mask {relevant.shape} is not {(self.height, self.width)}")
        labels, boxes, areas = components(relevant, self.min_area)
        m = len(boxes)
        if flow_back is None or self._labels is None:
            self._labels, self._areas = labels, areas
            self._tracks = [_Track(self._new_id(), (b,)) for b in boxes]
            return ObjectFrame(0.0, 0.0, m, ())

        h, w = self.height, self.width
        n = len(self._tracks)
        carried = warp_to_current(self._labels, flow_back, nearest=True)
        counts = overlap_counts(carried, labels, n, m)
        inter, prev_area = counts[1:, 1:], self._areas
        prev_of_cur = greedy_match(inter, prev_area, areas)
        matched = np.zeros(n, dtype=bool)
        matched[prev_of_cur[prev_of_cur >= 0]] = True
        predicted = [predict_box(t.history) for t in self._tracks]

        def scored(pred: Box | None, box: Box) -> float:
            return departure(pred, box) * object_weight(box, h, w) if pred is not None else 0.0

        objects: list[TrackedObject] = []
        merged_into: dict[int, list[int]] = {}
        for i in np.flatnonzero(~matched):
            track, pred = self._tracks[i], predicted[i]
            j = int(np.argmax(inter[i])) if m else -1
            if j >= 0 and inter[i, j] >= MERGE_SHARE * prev_area[i]:
                merged_into.setdefault(j, []).append(int(i))
            elif pred is not None and not touches_border(pred, h, w):
                objects.append(TrackedObject(pred, object_weight(pred, h, w), "vanished",
                                             track.track_id))

        split_from: dict[int, list[int]] = {}
        appeared: list[int] = []
        for j in np.flatnonzero(prev_of_cur < 0):
            parent = int(np.argmax(inter[:, j])) if n else -1
            # a parent giving LINK_SHARE of j could have matched j, so it matched another one
            if parent >= 0 and inter[parent, j] >= LINK_SHARE * areas[j]:
                split_from.setdefault(parent, []).append(int(j))
            else:
                appeared.append(int(j))

        tracks: list[_Track | None] = [None] * m
        for j in np.flatnonzero(prev_of_cur >= 0):
            i, box = int(prev_of_cur[j]), boxes[j]
            track = self._tracks[i]
            if j in merged_into and self.topology == "union":
                preds = [predicted[k] for k in [i, *merged_into[j]] if predicted[k] is not None]
                objects.append(TrackedObject(box, scored(box_union(preds), box) if preds else 0.0,
                                             "merged", track.track_id))
                tracks[j] = _Track(track.track_id, (box,))
            elif j in merged_into:
                for k in [i, *merged_into[j]]:
                    objects.append(TrackedObject(box, scored(predicted[k], box), "merged",
                                                 self._tracks[k].track_id))
                tracks[j] = _Track(track.track_id, (box,))
            elif i in split_from and self.topology == "union":
                whole = box_union([box, *(boxes[k] for k in split_from[i])])
                objects.append(TrackedObject(whole, scored(predicted[i], whole), "split",
                                             track.track_id))
                tracks[j] = _Track(track.track_id, (box,))
            elif i in split_from:
                objects.append(TrackedObject(box, scored(predicted[i], box), "split",
                                             track.track_id))
                tracks[j] = _Track(track.track_id, (box,))
            else:
                objects.append(TrackedObject(box, scored(predicted[i], box), "moved",
                                             track.track_id))
                tracks[j] = _Track(track.track_id, (*track.history, box)[-HISTORY:])
        for i, parts in split_from.items():
            for j in parts:
                new = _Track(self._new_id(), (boxes[j],))
                if self.topology == "each":
                    objects.append(TrackedObject(boxes[j], scored(predicted[i], boxes[j]),
                                                 "split", new.track_id))
                tracks[j] = new
        for j in appeared:
            box, new = boxes[j], _Track(self._new_id(), (boxes[j],))
            entry = BORDER_ENTRY if touches_border(box, h, w) else 1.0
            objects.append(TrackedObject(box, entry * object_weight(box, h, w), "appeared",
                                         new.track_id))
            tracks[j] = new

        self._labels, self._areas, self._tracks = labels, areas, tracks
        return summarise(objects, m, self.keep)


def summarise(objects: Sequence[TrackedObject], count: int, keep: int = KEEP) -> ObjectFrame:
    """An :class:`ObjectFrame` from one frame's objects: max and sum of their scores, and the
    ``keep`` best with a positive score, ordered by score, then box and event (never by id, so
    that a replayed tracker orders them the same)."""
    scores = [o.score for o in objects]
    best = sorted((o for o in objects if o.score > 0), key=lambda o: (-o.score, o.box, o.event))
    return ObjectFrame(float(max(scores, default=0.0)), float(sum(scores)), count,
                       tuple(best[:keep]))
