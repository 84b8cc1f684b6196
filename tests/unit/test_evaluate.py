"""Detection metrics on crafted scores and labels, with answers worked out by hand."""

import math

import numpy as np
import pytest

from cornermine.corpus.events import Selection
from cornermine.errors import UsageError
from cornermine.evaluation.ablations import minmax_by_video
from cornermine.evaluation.config import EvalConfig
from cornermine.evaluation.event_view import best_frame_hits, best_frames, event_hits, event_view, top_events
from cornermine.evaluation.metrics import average_precision, far_frr, roc_auc, theta_at_far

# Negatives 0.1 0.2 0.3 0.4, positives 0.35 0.5.
SCORES = np.array([0.1, 0.35, 0.2, 0.3, 0.5, 0.4])
Y = np.array([0, 1, 0, 0, 1, 0], dtype=bool)


def test_auc_counts_correctly_ordered_pairs():
    # Pairs (pos, neg) with pos > neg: 0.35 beats 0.1 0.2 0.3 (3), 0.5 beats all 4: 7 of 8.
    assert roc_auc(SCORES, Y) == pytest.approx(7 / 8)


def test_auc_ties_count_half():
    # One positive and one negative at 0.5, one negative at 0.0: (1 + 0.5) / 2.
    assert roc_auc(np.array([0.5, 0.5, 0.0]), np.array([1, 0, 0], bool)) == pytest.approx(0.75)


def test_average_precision_by_hand():
    # Ranked: 0.5(+) 0.4(-) 0.35(+) ...: precision at the recall steps is 1/1 and 2/3.
    assert average_precision(SCORES, Y) == pytest.approx(0.5 * 1 + 0.5 * 2 / 3)


def test_undefined_metrics_are_nan():
    assert math.isnan(roc_auc(np.array([0.1, 0.2]), np.array([0, 0], bool)))
    assert math.isnan(roc_auc(np.array([0.1, 0.2]), np.array([1, 1], bool)))
    assert math.isnan(average_precision(np.array([0.1, 0.2]), np.array([0, 0], bool)))


def test_far_frr_at_theta_flags_strictly_above():
    # theta 0.3: negatives above: 0.4 -> FAR 1/4; positives at or below: none -> FRR 0.
    assert far_frr(SCORES, Y, 0.3) == (0.25, 0.0)
    # theta 0.35 equals a positive, which is then not flagged: FRR 1/2.
    assert far_frr(SCORES, Y, 0.35) == (0.25, 0.5)
    assert far_frr(SCORES, Y, 0.0) == (1.0, 0.0)
    assert far_frr(SCORES, Y, 1.0) == (0.0, 1.0)


def test_theta_at_far_is_the_smallest_theta_within_the_target():
    # 4 negatives, target 0.25: one may pass -> theta = 2nd largest negative 0.3.
    p = theta_at_far(SCORES, Y, 0.25)
    assert (p.theta, p.far, p.frr) == (0.3, 0.25, 0.0)
    # target 0: no negative may pass -> theta = largest negative 0.4; 0.35 is lost.
    p = theta_at_far(SCORES, Y, 0.0)
    assert (p.theta, p.far, p.frr) == (0.4, 0.0, 0.5)
    # target 0.2 < 1/4 still allows none.
    assert theta_at_far(SCORES, Y, 0.2).theta == 0.4
    # target 0.5: two may pass -> theta 0.2, FAR exactly 0.5.
    p = theta_at_far(SCORES, Y, 0.5)
    assert (p.theta, p.far) == (0.2, 0.5)


def test_theta_at_far_with_tied_negatives():
    s = np.array([0.7, 0.7, 0.7, 0.1, 0.9])
    y = np.array([0, 0, 0, 0, 1], bool)
    # Target 0.5 allows 2 of 4 above, but the three 0.7s tie: theta must be 0.7 (none above).
    p = theta_at_far(s, y, 0.5)
    assert (p.theta, p.far, p.frr) == (0.7, 0.0, 0.0)


def test_theta_at_far_rejects_out_of_range():
    with pytest.raises(UsageError):
        theta_at_far(SCORES, Y, 1.0)
    with pytest.raises(UsageError):
        theta_at_far(SCORES, Y, -0.1)


def test_event_hits_peak_inside_span():
    labelled = [("a", 10, 20), ("a", 40, 45), ("b", 0, 5)]
    peaks = [("a", 20), ("a", 46), ("b", 3), ("c", 12)]
    # a:10-20 has peak 20 (ends included); a:40-45 has none (46 is outside); b has 3.
    assert event_hits(labelled, peaks) == (2, 2)


# Three videos of 6 frames at 1 fps (frames 0..5, times 0..5 s), rows shuffled per video.
VIDS = np.array(["a"] * 6 + ["b"] * 6 + ["c"] * 6)
FRAMES = np.tile(np.arange(6), 3)
TIMES = FRAMES.astype(float)
SCORES3 = np.array([
    0.1, 0.9, 0.2, 0.3, 0.8, 0.1,          # a: best frame 1, a second peak at 4
    0.5, 0.1, 0.1, 0.7, np.nan, 0.7,       # b: 0.7 at frames 3 and 5 tie -> frame 3
    np.nan, 0.2, 0.95, 0.1, 0.1, 0.3,      # c: best frame 2
])
LABELLED = [("a", 4, 5), ("b", 2, 3), ("c", 2, 2)]


def test_best_frames_take_the_earliest_of_tied_maxima_and_skip_nan():
    order = np.random.default_rng(0).permutation(len(VIDS))  # rows in any order
    best = best_frames(VIDS[order], FRAMES[order], SCORES3[order])
    assert best == {"a": 1, "b": 3, "c": 2}
    assert best_frames(np.array(["x", "x"]), np.array([0, 1]), np.array([np.nan, np.nan])) == {}


def test_best_frame_hits_count_each_labelled_video_once():
    # a: best frame 1 is outside 4..5 (the event holds only the second peak); b: 3 is in 2..3;
    # c: 2 is in 2..2 -> 2 of 3 videos.
    assert best_frame_hits(VIDS, FRAMES, SCORES3, LABELLED) == (2, 3)
    # two events of b, its best frame in the second: b still counts once, as a hit
    assert best_frame_hits(VIDS, FRAMES, SCORES3, [("b", 0, 0), ("b", 3, 4)]) == (1, 1)
    # a video without a finite score holds no best frame and is not counted
    assert best_frame_hits(VIDS, FRAMES, np.where(VIDS == "c", np.nan, SCORES3), LABELLED) == (1, 2)


def test_top_events_are_exports_greedy_nms_over_all_videos():
    # min gap 1 s, extent 1 (an event is its peak): peaks by score c2 0.95, a1 0.9,
    # a4 0.8 (3 s after a1), then b3 0.7 (b5 ties, later)
    sel = Selection(top=4, min_gap=1.0, extent=1.0)
    assert top_events(VIDS, FRAMES, TIMES, SCORES3, sel) == [("c", 2), ("a", 1), ("a", 4), ("b", 3)]
    # a 4 s gap suppresses every frame closer than 4 s to a peak: a1 leaves only a5 (0.1),
    # b3 and c2 leave nothing of their videos -> c2, a1, b3, a5
    sel = Selection(top=4, min_gap=4.0, extent=1.0)
    assert top_events(VIDS, FRAMES, TIMES, SCORES3, sel) == [("c", 2), ("a", 1), ("b", 3), ("a", 5)]
    assert all(type(v) is str for v, _ in top_events(VIDS, FRAMES, TIMES, SCORES3, sel))


def test_event_view_takes_k_from_the_labels_without_a_selection():
    # k = 3 labelled events, the Selection defaults (2 s gap, extent 0.5): c2 0.95, a1 0.9
    # (each alone: its neighbours lie below half its peak), then a4 0.8, 3 s after a1
    ev = event_view(VIDS, FRAMES, TIMES, SCORES3, LABELLED, None)
    assert ev.top == 3 and ev.peaks == (("c", 2), ("a", 1), ("a", 4))
    # recalled: a 4..5 (peak 4) and c 2..2 (peak 2); b 2..3 is missed -> 2 of 3
    # peaks inside an event: c2 and a4; a1 is not -> precision 2/3
    assert (ev.events_recalled, ev.peaks_in_event, ev.n_peaks) == (2, 2, 3)
    assert ev.recall == pytest.approx(2 / 3) and ev.precision == pytest.approx(2 / 3)
    assert (ev.best_frame_hits, ev.best_frame_videos, ev.best_frame_share) == (2, 3, pytest.approx(2 / 3))
    # a given --top K is used as it is
    ev = event_view(VIDS, FRAMES, TIMES, SCORES3, LABELLED, Selection(top=1))
    assert ev.top == 1 and ev.peaks == (("c", 2),) and ev.recall == pytest.approx(1 / 3) and ev.precision == 1
    # without labelled events and without --top: no top-k, no best frame
    ev = event_view(VIDS, FRAMES, TIMES, SCORES3, [], None)
    assert ev.top is None and ev.recall is None and ev.precision is None
    assert ev.best_frame_videos == 0 and math.isnan(ev.best_frame_share)


def test_eval_config_event_selection():
    assert EvalConfig().event_selection(0) is None
    assert EvalConfig().event_selection(7) == Selection(top=7)
    spaced = EvalConfig(spacing=Selection(top=1, min_gap=0.5, per_video_max=2))
    assert spaced.event_selection(7) == Selection(top=7, min_gap=0.5, per_video_max=2)
    given = Selection(top=50, min_gap=1.0)
    assert EvalConfig(selection=given, spacing=Selection(top=1, min_gap=9)).event_selection(7) == given
    with pytest.raises(UsageError, match="threshold"):
        EvalConfig(spacing=Selection(threshold=0.5))


def test_minmax_by_video():
    v = np.array([1.0, 3.0, np.nan, 10.0, 20.0])
    g = np.array(["a", "a", "a", "b", "b"])
    np.testing.assert_allclose(minmax_by_video(v, g, "corpus"), [0, 2 / 19, np.nan, 9 / 19, 1])
    np.testing.assert_allclose(minmax_by_video(v, g, "video"), [0, 1, np.nan, 0, 1])
    with pytest.raises(UsageError):
        minmax_by_video(v, g, "frame")


def test_eval_config_validates():
    with pytest.raises(UsageError, match="normalize"):
        EvalConfig(normalize="global")
    with pytest.raises(UsageError, match="smooth"):
        EvalConfig(smooth=-1)
    with pytest.raises(UsageError, match="theta"):
        EvalConfig(theta=1.5)
    with pytest.raises(UsageError, match="top"):
        EvalConfig(selection=Selection(top=0))
