"""The event view of one score, as pure functions on aligned (N,) arrays: is each labelled
video's best frame inside a labelled event, and the recall and precision of the top-k events
picked as ``cornermine export`` picks them."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from cornermine.corpus.events import Selection, select, video_events


def event_hits(labelled: list[tuple[str, int, int]], peaks: list[tuple[str, int]]) -> tuple[int, int]:
    """(labelled events with a detected peak inside, detected peaks inside a labelled event).

    labelled: (video_id, start_frame, end_frame), both frames included.
    peaks: (video_id, peak_frame) of the detected events.
    """
    hit_events = sum(any(v == pv and a <= pf <= b for pv, pf in peaks) for v, a, b in labelled)
    hit_peaks = sum(any(v == pv and a <= pf <= b for v, a, b in labelled) for pv, pf in peaks)
    return hit_events, hit_peaks


def best_frames(video_ids: np.ndarray, frames: np.ndarray, scores: np.ndarray) -> dict:
    """{video_id: its best frame}: the frame of the highest finite score, the earliest
    frame among equal highest scores (the one ``export --top 1 --per-video-max 1`` takes).

    video_ids, frames, scores: (N,) aligned, in any order; NaN scores are never best,
    and a video without a finite score is absent.
    """
    v, f = np.asarray(video_ids), np.asarray(frames)
    s = np.asarray(scores, dtype=np.float64)
    ok = np.isfinite(s)
    if not ok.any():
        return {}
    v, f, s = v[ok], f[ok], s[ok]
    names, code = np.unique(v, return_inverse=True)
    order = np.lexsort((f, -s, code))  # by video, then score descending, then frame
    first = order[np.unique(code[order], return_index=True)[1]]
    ids = names.tolist()  # plain str, not numpy scalars
    return {ids[code[i]]: int(f[i]) for i in first}


def best_frame_hits(video_ids: np.ndarray, frames: np.ndarray, scores: np.ndarray,
                    labelled: list[tuple[str, int, int]]) -> tuple[int, int]:
    """(videos whose best frame lies inside one of their labelled events, videos that hold
    a labelled event and a finite score): what a curator sees opening each video's top frame.

    video_ids, frames, scores: (N,) as in :func:`best_frames`; labelled: (video_id,
    start_frame, end_frame), both frames included. A video counts once, however many
    labelled events it holds.
    """
    best = best_frames(video_ids, frames, scores)
    videos = {v for v, _, _ in labelled if v in best}
    hits = sum(any(v == lv and a <= best[v] <= b for lv, a, b in labelled) for v in videos)
    return hits, len(videos)


def top_events(video_ids: np.ndarray, frames: np.ndarray, times: np.ndarray, scores: np.ndarray,
               sel: Selection) -> list[tuple[str, int]]:
    """(video_id, peak_frame) of the events ``sel`` picks over all videos, best first,
    as ``cornermine export`` picks them. Arrays (N,) aligned; times in seconds; NaN
    scores are never selected."""
    v = np.asarray(video_ids)
    f, t, s = np.asarray(frames), np.asarray(times, dtype=np.float64), np.asarray(scores, dtype=np.float64)
    names, code = np.unique(v, return_inverse=True)
    rows = np.split(np.argsort(code, kind="stable"), np.cumsum(np.bincount(code))[:-1])
    per_video = (video_events(vid, f[i], t[i], s[i], sel) for vid, i in zip(names.tolist(), rows))
    return [(e.video_id, e.peak_frame) for e in select(per_video, sel)]


@dataclass(frozen=True)
class EventView:
    """The event-level figures of one score. ``top``: the k of the top-k events (None: none
    were selected, as without labelled events); counts are numbers of events or videos."""

    n_events: int  # labelled events
    best_frame_hits: int  # videos whose best frame lies in one of their labelled events
    best_frame_videos: int  # videos holding a labelled event
    top: int | None
    events_recalled: int | None  # labelled events holding the peak of a top-k event
    peaks_in_event: int | None  # top-k events whose peak lies in a labelled event
    n_peaks: int | None  # top-k events selected (fewer than k when the videos run out)
    peaks: tuple[tuple[str, int], ...] = field(default=(), compare=False)  # (video_id, peak_frame)

    @property
    def best_frame_share(self) -> float:
        return self.best_frame_hits / self.best_frame_videos if self.best_frame_videos else math.nan

    @property
    def recall(self) -> float | None:
        if self.top is None:
            return None
        return self.events_recalled / self.n_events if self.n_events else math.nan

    @property
    def precision(self) -> float | None:
        if self.top is None:
            return None
        return self.peaks_in_event / self.n_peaks if self.n_peaks else math.nan


def event_view(video_ids: np.ndarray, frames: np.ndarray, times: np.ndarray, scores: np.ndarray,
               labelled: list[tuple[str, int, int]], sel: Selection | None) -> EventView:
    """Best frame per video and top-k recall / precision of one score (arrays (N,) aligned,
    times in seconds). ``sel``: the top-k selection; None takes k = the number of labelled
    events with the :class:`Selection` defaults (no events then, without labelled events)."""
    hits, videos = best_frame_hits(video_ids, frames, scores, labelled)
    if sel is None and labelled:
        sel = Selection(top=len(labelled))
    if sel is None:
        return EventView(len(labelled), hits, videos, None, None, None, None)
    peaks = top_events(video_ids, frames, times, scores, sel)
    recalled, inside = event_hits(labelled, peaks)
    return EventView(len(labelled), hits, videos, sel.top, recalled, inside, len(peaks), tuple(peaks))
