"""Event building, NMS, selection and weights on crafted sequences with hand-computed events.

The sequence below is at 1 frame/s, so times equal frame indices:

    frame   0    1    2    3    4    5     6    7    8    9    10   11
    eps     nan  0.1  0.6  0.7  0.2  0.65  0.1  0.1  0.1  0.9  0.8  0.3
"""

from __future__ import annotations

import numpy as np
import pytest

from cornermine.corpus.events import (
    Event,
    Selection,
    bound_weights,
    descending_ranks,
    merge_runs,
    patch_box,
    peak_events,
    peak_patch,
    runs_above,
    sample_weights,
    select,
    threshold_events,
    video_events,
)
from cornermine.errors import UsageError

EPS = np.array([np.nan, 0.1, 0.6, 0.7, 0.2, 0.65, 0.1, 0.1, 0.1, 0.9, 0.8, 0.3])
FRAMES = np.arange(12)
TIMES = FRAMES.astype(float)


def spans(events: list[Event]) -> list[tuple[int, int, int]]:
    return [(e.start_frame, e.end_frame, e.peak_frame) for e in events]


def test_runs_above_is_strict_and_nan_is_never_above():
    assert runs_above(EPS, 0.5) == [(2, 3), (5, 5), (9, 10)]
    assert runs_above(EPS, 0.65) == [(3, 3), (9, 10)]  # 0.65 itself is not above 0.65
    assert runs_above(EPS, np.nextafter(0.65, 0)) == [(3, 3), (5, 5), (9, 10)]
    assert runs_above(np.array([np.nan, np.nan]), 0.1) == []


def test_merge_runs_joins_gaps_below_min_gap_only():
    runs = [(2, 3), (5, 5), (9, 10)]
    assert merge_runs(runs, TIMES, 0.0) == runs
    assert merge_runs(runs, TIMES, 3.0) == [(2, 5), (9, 10)]  # gap 5-3 = 2 < 3; 9-5 = 4
    assert merge_runs(runs, TIMES, 4.0) == [(2, 5), (9, 10)]  # gap exactly 4 is kept apart
    assert merge_runs(runs, TIMES, 4.5) == [(2, 10)]


def test_threshold_events_values():
    evs = threshold_events("v", FRAMES, TIMES, EPS, 0.5, 0.0)
    assert spans(evs) == [(2, 3, 3), (5, 5, 5), (9, 10, 9)]
    assert [e.eps_peak for e in evs] == [0.7, 0.65, 0.9]
    assert evs[0].eps_mean == pytest.approx(0.65)
    assert evs[2].eps_mean == pytest.approx(0.85)
    assert [e.n_frames for e in evs] == [2, 1, 2]
    merged = threshold_events("v", FRAMES, TIMES, EPS, 0.5, 3.0)
    assert spans(merged) == [(2, 5, 3), (9, 10, 9)]
    assert merged[0].eps_mean == pytest.approx((0.6 + 0.7 + 0.2 + 0.65) / 4)
    assert merged[0].start_s == 2.0 and merged[0].end_s == 5.0 and merged[0].peak_s == 3.0


def test_peak_events_greedy_nms():
    evs = peak_events("v", FRAMES, TIMES, EPS, k=3, min_gap=2.0, extent=0.5)
    # 9 grows to 10 (0.8 >= 0.45) and suppresses 8..11; 3 grows to 2, suppresses 1..4;
    # 5 is still free (|5-3| = 2 is not < 2) and cannot grow into suppressed 4.
    assert spans(evs) == [(9, 10, 9), (2, 3, 3), (5, 5, 5)]
    assert [e.eps_peak for e in evs] == [0.9, 0.7, 0.65]
    wide = peak_events("v", FRAMES, TIMES, EPS, k=3, min_gap=3.0, extent=0.5)
    # now 5 lies within 3 s of event 2..3; the next free frame is 6 (0.1)
    assert spans(wide) == [(9, 10, 9), (2, 3, 3), (6, 6, 6)]


def test_peak_events_extent_and_prefix_stability():
    tight = peak_events("v", FRAMES, TIMES, EPS, k=1, min_gap=0.0, extent=0.95)
    assert spans(tight) == [(9, 9, 9)]  # 0.8 < 0.95 * 0.9
    full = peak_events("v", FRAMES, TIMES, EPS, k=100, min_gap=0.0, extent=0.5)
    for k in range(1, len(full) + 1):
        assert peak_events("v", FRAMES, TIMES, EPS, k=k, min_gap=0.0, extent=0.5) == full[:k]
    # every scored frame ends up in exactly one event when nothing is suppressed around them
    covered = sorted(f for e in full for f in range(e.start_frame, e.end_frame + 1))
    assert covered == list(range(1, 12))


def test_events_of_one_video_are_min_gap_apart():
    rng = np.random.default_rng(0)
    scores = rng.random(400)
    times = np.arange(400) / 25.0
    for sel in (Selection(top=50, min_gap=0.5), Selection(threshold=0.97, min_gap=0.5)):
        evs = sorted(video_events("v", np.arange(400), times, scores, sel), key=lambda e: e.start_s)
        gaps = [b.start_s - a.end_s for a, b in zip(evs, evs[1:])]
        assert gaps and min(gaps) >= 0.5 - 1e-12


def test_select_top_k_across_videos_and_per_video_max():
    a = video_events("a", FRAMES, TIMES, EPS, Selection(top=10, min_gap=0.0))
    b = video_events("b", FRAMES, TIMES, EPS * 0.95, Selection(top=10, min_gap=0.0))
    top3 = select([a, b], Selection(top=3, min_gap=0.0))
    assert [(e.video_id, e.eps_peak) for e in top3] == [("a", 0.9), ("b", 0.9 * 0.95), ("a", 0.7)]
    capped = video_events("a", FRAMES, TIMES, EPS, Selection(top=10, min_gap=0.0, per_video_max=2))
    assert [e.eps_peak for e in capped] == [0.9, 0.7]
    thr = video_events("a", FRAMES, TIMES, EPS, Selection(threshold=0.5, min_gap=0.0, per_video_max=1))
    assert spans(thr) == [(9, 10, 9)]
    everything = select([a, b], Selection(threshold=0.5))
    assert len(everything) == len(a) + len(b)


def test_ties_are_broken_deterministically():
    flat = np.array([np.nan, 0.5, 0.5, 0.5])
    evs = peak_events("v", np.arange(4), np.arange(4.0), flat, k=3, min_gap=0.0, extent=1.0)
    assert spans(evs) == [(1, 3, 1)]  # the earliest frame wins a tie; equal neighbours join


@pytest.mark.parametrize("kw, msg", [
    ({}, "exactly one"), ({"top": 3, "threshold": 0.5}, "exactly one"),
    ({"threshold": 0.0}, "strictly between"), ({"threshold": 1.0}, "strictly between"),
    ({"threshold": -0.2}, "strictly between"), ({"top": 0}, "positive"),
    ({"top": 3, "min_gap": -1}, "min-gap"), ({"top": 3, "per_video_max": 0}, "per-video-max"),
    ({"top": 3, "score": "mse"}, "--score"), ({"top": 3, "extent": 0}, "extent"),
])
def test_selection_validation(kw, msg):
    with pytest.raises(UsageError, match=msg):
        Selection(**kw)


def test_sample_weights_rules():
    x = np.array([0.5, 1.0, 1.5])
    assert sample_weights(x, "eps") == pytest.approx([0.5, 1.0, 1.5])
    assert sample_weights(np.array([0.2, 0.6]), "eps") == pytest.approx([0.5, 1.5])
    assert sample_weights(x, "rank") == pytest.approx([0.5, 1.0, 1.5])  # 2(N-r+1)/(N+1)
    assert sample_weights(np.array([1.0, 1.0, 0.0]), "rank") == pytest.approx([1.25, 1.25, 0.5])
    assert sample_weights(np.zeros(2), "eps") == pytest.approx([1.0, 1.0])
    assert sample_weights(x, "uniform") == pytest.approx([1, 1, 1])
    assert sample_weights(np.zeros(0)).shape == (0,)
    assert descending_ranks(np.array([3.0, 1.0, 2.0])) == pytest.approx([1, 3, 2])
    with pytest.raises(UsageError):
        sample_weights(x, "log")


def test_sample_weights_are_bounded_by_max_weight():
    # eps/mean = [3.2, 0.4, 0.2, 0.2]; floor 3.2/4 = 0.8 -> [3.2, .8, .8, .8] / 1.4
    x = np.array([0.8, 0.1, 0.05, 0.05])
    assert sample_weights(x, "eps", 4.0) == pytest.approx([16 / 7, 4 / 7, 4 / 7, 4 / 7])
    assert sample_weights(x, "eps", float("inf")) == pytest.approx([3.2, 0.4, 0.2, 0.2])
    # default 10: floor 0.32 lifts the last two; the order is kept
    w = sample_weights(x, "eps")
    assert w.max() / w.min() == pytest.approx(10.0) and w.mean() == pytest.approx(1.0)
    # rank over 21 events spreads 21x unbounded, 10x by default
    r = sample_weights(np.arange(21.0), "rank")
    assert r.max() / r.min() == pytest.approx(10.0)
    assert bound_weights(np.array([0.0, 0.0]), 10) == pytest.approx([1, 1])
    with pytest.raises(UsageError, match="max-weight"):
        bound_weights(np.array([1.0]), 0.5)


def test_patch_box_scales_to_source_pixels():
    assert patch_box(7, 15, 32, (512, 256), (960, 540)) == (900, 472, 960, 540)
    assert patch_box(0, 0, 32, (512, 256), (960, 540)) == (0, 0, 60, 68)
    assert patch_box(1, 3, 32, (100, 50), (200, 100)) == (192, 64, 200, 100)  # partial edge patch


def test_peak_patch_row_major():
    v = np.zeros(8, dtype=np.float32)
    v[6] = 1.0
    assert peak_patch(v, (2, 4)) == (1, 2)
    assert peak_patch(np.full(8, np.nan), (2, 4)) == (-1, -1)
    assert peak_patch(np.zeros(3), (2, 4)) == (-1, -1)
