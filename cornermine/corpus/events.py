"""Frame scores -> corner-case *events*: pure functions on arrays, no I/O.

An event is one situation: a run of consecutive scored frames of one video,
with a peak. Two selection modes (exactly one is used):

* **threshold** ``theta`` in (0, 1): a frame is *above* when ``score > theta``
  (strictly; a frame whose score equals theta is not selected). Maximal runs of
  consecutive above frames are events; runs of one video whose gap (start time
  of the later minus end time of the earlier) is below ``min_gap`` seconds are
  merged into one event.
* **top-k**: greedy temporal non-maximum suppression. The highest frame not yet
  suppressed becomes a peak; its event grows left and right over consecutive
  frames whose score is ``>= extent * peak`` (and not suppressed); then every
  frame of that video closer than ``min_gap`` seconds to the event is
  suppressed. Peaks are taken in descending score until ``k`` events exist.

In both modes two events of one video are at least ``min_gap`` seconds apart,
and ``per_video_max`` keeps only the M highest events of each video. Frames
with a NaN score (the first ``history`` frames) are never selected and end runs.
Events are ordered by ``eps_peak`` descending, ties by (video_id, peak_frame).
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Collection, Iterable
from dataclasses import dataclass, replace
from typing import cast

import numpy as np

from cornermine.errors import UsageError

# auto: eps_smooth when the corpus has it, else eps; ego: the ego-motion shock (a separate kind)
SCORE_COLUMNS = ("auto", "eps_ego", "eps", "eps_smooth", "ego")
WEIGHTINGS = ("eps", "rank", "uniform")
# Default bound on the spread of sample weights: largest / smallest.
DEFAULT_MAX_WEIGHT = 10.0


def threshold_problem(theta: float) -> str | None:
    """Why ``--threshold theta`` selects no events as a threshold can, or None: the
    normalised score lies in [0, 1], so theta must lie strictly between (theta 1 flags
    nothing, 0 every frame). ``export`` refuses such a theta, and ``evaluate`` reports
    none that ``export`` would refuse."""
    if not (0.0 < theta < 1.0):
        return f"--threshold must lie strictly between 0 and 1, got {theta:g}"
    return None


@dataclass(frozen=True)
class Selection:
    """How events are chosen. ``min_gap`` is in seconds; ``extent`` is a fraction of the peak."""

    top: int | None = None
    threshold: float | None = None
    min_gap: float = 2.0
    per_video_max: int | None = None
    extent: float = 0.5
    score: str = "auto"

    def __post_init__(self) -> None:
        if (self.top is None) == (self.threshold is None):
            raise UsageError("give exactly one of --top K or --threshold THETA")
        if self.top is not None and self.top < 1:
            raise UsageError(f"--top must be a positive number of events, got {self.top}")
        why = threshold_problem(self.threshold) if self.threshold is not None else None
        if why:
            raise UsageError(why)
        if not (self.min_gap >= 0 and math.isfinite(self.min_gap)):
            raise UsageError(f"--min-gap must be >= 0 seconds, got {self.min_gap}")
        if self.per_video_max is not None and self.per_video_max < 1:
            raise UsageError(f"--per-video-max must be >= 1, got {self.per_video_max}")
        if not (0.0 < self.extent <= 1.0):
            raise UsageError(f"--extent must lie in (0, 1], got {self.extent}")
        if self.score not in SCORE_COLUMNS:
            raise UsageError(f"--score must be one of {', '.join(SCORE_COLUMNS)}, got {self.score!r}")


def resolve_score(score: str, columns: Collection[str]) -> str:
    """The corpus column that ``score`` selects on: ``auto`` is ``eps_ego`` (eps plus the ego
    vehicle's sudden stop) when ``columns`` (the corpus' column names) hold it, else
    ``eps_smooth`` when they hold it (a corpus built before eps_ego), else ``eps``; any other
    name is itself."""
    if score != "auto":
        return score
    return next(c for c in ("eps_ego", "eps_smooth", "eps") if c in columns or c == "eps")


@dataclass(frozen=True)
class Event:
    """One situation of one video. Frames are 0-based source indices, times in seconds.

    ``eps_peak`` is the score at ``peak_frame``; ``eps_mean`` the mean over the
    event's scored frames; ``n_frames`` how many scored frames it spans.
    """

    video_id: str
    start_frame: int
    end_frame: int
    peak_frame: int
    start_s: float
    end_s: float
    peak_s: float
    eps_peak: float
    eps_mean: float
    n_frames: int


def sort_key(e: Event) -> tuple:
    """Descending eps_peak, then video_id and peak_frame ascending (deterministic)."""
    return (-e.eps_peak, e.video_id, e.peak_frame)


def _event(video_id: str, frames: np.ndarray, times: np.ndarray, scores: np.ndarray,
           i0: int, i1: int) -> Event:
    """The event spanning array positions i0..i1 (inclusive)."""
    seg = scores[i0:i1 + 1]
    p = i0 + int(np.nanargmax(seg))
    return Event(video_id, int(frames[i0]), int(frames[i1]), int(frames[p]), float(times[i0]),
                 float(times[i1]), float(times[p]), float(scores[p]), float(np.nanmean(seg)),
                 int(np.count_nonzero(~np.isnan(seg))))


def runs_above(scores: np.ndarray, theta: float) -> list[tuple[int, int]]:
    """Maximal runs of consecutive positions with ``score > theta`` as (first, last), inclusive.

    scores: (N,) float; NaN is never above.
    """
    above = np.nan_to_num(np.asarray(scores, dtype=np.float64), nan=-np.inf) > theta
    edges = np.diff(np.concatenate(([0], above.astype(np.int8), [0])))
    starts = np.flatnonzero(edges == 1)
    ends = np.flatnonzero(edges == -1) - 1
    return list(zip(starts.tolist(), ends.tolist()))


def merge_runs(runs: list[tuple[int, int]], times: np.ndarray, min_gap: float) -> list[tuple[int, int]]:
    """Merge sorted runs whose gap ``times[next_first] - times[prev_last]`` is < ``min_gap`` s."""
    merged: list[tuple[int, int]] = []
    for a, b in runs:
        if merged and times[a] - times[merged[-1][1]] < min_gap:
            merged[-1] = (merged[-1][0], b)
        else:
            merged.append((a, b))
    return merged


def threshold_events(video_id: str, frames: np.ndarray, times: np.ndarray, scores: np.ndarray,
                     theta: float, min_gap: float) -> list[Event]:
    """Threshold-mode events of one video (arrays (N,), sorted by frame), in time order."""
    runs = merge_runs(runs_above(scores, theta), times, min_gap)
    return [_event(video_id, frames, times, scores, a, b) for a, b in runs]


def _grow(scores: np.ndarray, free: np.ndarray, p: int, floor: float) -> tuple[int, int]:
    """Extend position p left and right over free positions with score >= floor."""
    a = b = p
    while a > 0 and free[a - 1] and scores[a - 1] >= floor:
        a -= 1
    while b + 1 < len(scores) and free[b + 1] and scores[b + 1] >= floor:
        b += 1
    return a, b


def peak_events(video_id: str, frames: np.ndarray, times: np.ndarray, scores: np.ndarray,
                k: int, min_gap: float, extent: float = 0.5) -> list[Event]:
    """Top-k greedy NMS events of one video, in descending eps_peak.

    frames, times, scores: (N,) sorted by frame; times in seconds. Returns at
    most ``k`` events; taking a larger k only appends events (prefix-stable).
    """
    s = np.asarray(scores, dtype=np.float64)
    free = ~np.isnan(s)
    order = np.lexsort((np.arange(len(s)), -np.nan_to_num(s, nan=-np.inf)))
    events: list[Event] = []
    for p in order:
        if len(events) >= k:
            break
        if not free[p]:
            continue
        a, b = _grow(s, free, int(p), extent * s[p])
        ev = _event(video_id, frames, times, s, a, b)
        events.append(replace(ev, peak_frame=int(frames[p]), peak_s=float(times[p]),
                              eps_peak=float(s[p])))
        lo = np.searchsorted(times, times[a] - min_gap, side="right")
        hi = np.searchsorted(times, times[b] + min_gap, side="left")
        free[min(lo, a):max(hi, b + 1)] = False
    return events


def video_events(video_id: str, frames: np.ndarray, times: np.ndarray, scores: np.ndarray,
                 sel: Selection) -> list[Event]:
    """Events of one video under ``sel``, at most ``per_video_max`` (and ``top``), best first."""
    order = np.argsort(frames, kind="stable")
    frames, times, scores = (np.asarray(x)[order] for x in (frames, times, scores))
    caps = [x for x in (sel.top, sel.per_video_max) if x is not None]
    cap = min(caps) if caps else None
    if sel.top is not None:
        evs = peak_events(video_id, frames, times, scores, min(caps), sel.min_gap, sel.extent)
    else:  # a Selection has exactly one of top and threshold
        evs = threshold_events(video_id, frames, times, scores, cast(float, sel.threshold), sel.min_gap)
    evs.sort(key=sort_key)
    return evs[:cap] if cap is not None else evs


def select(per_video: Iterable[list[Event]], sel: Selection) -> list[Event]:
    """Combine per-video event lists: all of them (threshold) or the ``top`` best (top-k)."""
    if sel.top is None:
        out = [e for evs in per_video for e in evs]
        return sorted(out, key=sort_key)
    # nsmallest streams and keeps only `top` events in memory.
    return heapq.nsmallest(sel.top, (e for evs in per_video for e in evs), key=sort_key)


def sample_weights(eps_peak: np.ndarray, rule: str = "eps", max_weight: float = DEFAULT_MAX_WEIGHT
                   ) -> np.ndarray:
    """(N,) oversampling weights with mean 1 over the exported set, spread bounded.

    ``eps``: w_i = eps_peak_i / mean(eps_peak) (all 1 if the mean is 0).
    ``rank``: w_i = 2 (N - r_i + 1) / (N + 1) with r_i the 1-based rank by
    descending eps_peak (ties share their average rank): the best event weighs
    about 2, the last about 0, linearly. ``uniform``: all 1.
    Then :func:`bound_weights` with ``max_weight``: the largest weight is at
    most ``max_weight`` times the smallest (``inf`` leaves the rule's spread).
    """
    x = np.asarray(eps_peak, dtype=np.float64)
    n = len(x)
    if n == 0:
        return np.zeros(0)
    if rule == "uniform":
        return np.ones(n)
    if rule == "eps":
        m = x.mean()
        w = x / m if m > 0 else np.ones(n)
    elif rule == "rank":
        w = 2.0 * (n - descending_ranks(x) + 1) / (n + 1)
    else:
        raise UsageError(f"--weighting must be one of {', '.join(WEIGHTINGS)}, got {rule!r}")
    return bound_weights(w, max_weight)


def bound_weights(w: np.ndarray, max_weight: float) -> np.ndarray:
    """(N,) weights raised to at least max(w)/max_weight, then rescaled to mean 1.

    Raising the floor (rather than cutting the top) keeps the order of the
    events and the best event's lead, while no event becomes practically
    undrawable: afterwards max/min <= max_weight.
    """
    if not max_weight >= 1:
        raise UsageError(f"--max-weight must be >= 1 (largest / smallest weight), got {max_weight}")
    w = np.asarray(w, dtype=np.float64)
    if len(w) == 0 or w.max() <= 0:
        return np.ones(len(w))
    if math.isfinite(max_weight):
        w = np.maximum(w, w.max() / max_weight)
    return w / w.mean()


def descending_ranks(x: np.ndarray) -> np.ndarray:
    """1-based ranks by descending value; ties get the average of their ranks."""
    x = np.asarray(x, dtype=np.float64)
    order = np.argsort(-x, kind="stable")
    ranks = np.empty(len(x))
    ranks[order] = np.arange(1, len(x) + 1)
    for v in np.unique(x):
        tie = x == v
        ranks[tie] = ranks[tie].mean()
    return ranks


def patch_box(row: int, col: int, patch: int, analysis_wh: tuple[int, int],
              source_wh: tuple[int, int]) -> tuple[int, int, int, int]:
    """Source-pixel box (x0, y0, x1, y1), half-open, of patch (row, col).

    The patch covers analysis pixels rows row*P .. min((row+1)*P, h) and cols
    col*P .. min((col+1)*P, w); they are scaled by source/analysis size, the
    start rounded down and the end up, so the box covers the whole patch.
    """
    aw, ah = analysis_wh
    sw, sh = source_wh
    x0, x1 = col * patch, min((col + 1) * patch, aw)
    y0, y1 = row * patch, min((row + 1) * patch, ah)
    sx, sy = sw / aw, sh / ah
    return (int(math.floor(x0 * sx + 1e-9)), int(math.floor(y0 * sy + 1e-9)),
            min(sw, int(math.ceil(x1 * sx - 1e-9))), min(sh, int(math.ceil(y1 * sy - 1e-9))))


def peak_patch(patch_scores: np.ndarray, grid: tuple[int, int]) -> tuple[int, int]:
    """(row, col) of the largest value of a row-major (rows*cols,) patch vector; (-1, -1) if none."""
    v = np.asarray(patch_scores, dtype=np.float64)
    if v.size != grid[0] * grid[1] or v.size == 0 or np.all(np.isnan(v)):
        return -1, -1
    i = int(np.nanargmax(v))
    return i // grid[1], i % grid[1]
