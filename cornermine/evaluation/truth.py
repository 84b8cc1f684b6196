"""Labels to ground truth: per-frame truth and labelled events of one video, on the frames
that the scan kept."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cornermine.errors import LabelError
from cornermine.evaluation.labels import Labels

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class VideoTruth:
    """Ground truth of one video on the frames that the scan kept.

    y: (N,) bool, True for frames inside a labelled event.
    events: (start_frame, end_frame) per labelled event, source frames, both included.
    """

    y: np.ndarray
    events: list[tuple[int, int]]


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    edges = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    return list(zip(np.flatnonzero(edges == 1).tolist(), (np.flatnonzero(edges == -1) - 1).tolist()))


def video_truth(labels: Labels, video_id: str, frames: np.ndarray, times: np.ndarray) -> VideoTruth:
    """Per-frame truth of one video from its labels.

    frames: (N,) int source frame indices, ascending; times: (N,) seconds.
    Raises LabelError for a label that lies wholly after the video's end.
    """
    frames, times = np.asarray(frames), np.asarray(times, dtype=np.float64)
    rows = labels.table[labels.table["video_id"] == video_id]
    y = np.zeros(len(frames), dtype=bool)
    name = Path(labels.source).name
    last_f = int(frames[-1]) if len(frames) else -1
    last_t = float(times[-1]) if len(times) else -1.0
    if labels.form == "frames":
        late = rows[rows["frame"] > last_f]
        if len(late):
            r = late.iloc[0]
            raise LabelError(f"{name}: row {r.row} labels frame {r.frame}, but the video ends "
                             f"at frame {last_f}")
        pos = rows.loc[rows["label"], "frame"].to_numpy()
        y = np.isin(frames, pos)
        return VideoTruth(y, [(int(frames[a]), int(frames[b])) for a, b in _runs(y)])
    events = []
    for r in rows.itertuples():
        if r.unit == "frames":
            inside, beyond = (frames >= r.start) & (frames <= r.end), r.start > last_f
        else:
            inside, beyond = (times >= r.start) & (times <= r.end), r.start > last_t
        if beyond:
            raise LabelError(f"{name}: row {r.row} starts at {r.start:g} {r.unit}, after the "
                             f"video's last frame ({last_f}, {last_t:.3f} s)")
        idx = np.flatnonzero(inside)
        if not len(idx):
            log.warning("%s: row %d covers no frame that the scan kept (--fps resampling?); "
                        "it is left out", name, r.row)
            continue
        y[idx] = True
        events.append((int(frames[idx[0]]), int(frames[idx[-1]])))
    return VideoTruth(y, sorted(events))
