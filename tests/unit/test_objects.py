"""Object tracking and its unpredictability score (cornermine.cues.objects), hand-computed.

The scenes are squares on a 64 x 128 grid with the exact flow from frame t back to t-1, so
every box, match and score follows by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cornermine.cues.objects import (
    BORDER_ENTRY,
    ObjectFrame,
    ObjectTracker,
    box_iou,
    components,
    departure,
    greedy_match,
    nearness,
    object_weight,
    overlap_counts,
    predict_box,
    size_weight,
    touches_border,
)

H, W = 64, 128


def mask_of(*boxes: tuple[int, int, int, int]) -> np.ndarray:
    """(H, W) bool with the given (x0, y0, x1, y1) boxes set."""
    m = np.zeros((H, W), dtype=bool)
    for x0, y0, x1, y1 in boxes:
        m[max(y0, 0):y1, max(x0, 0):x1] = True
    return m


def uniform_flow(dx: float, dy: float) -> np.ndarray:
    """Every pixel of frame t came from (x + dx, y + dy) in frame t-1."""
    f = np.empty((H, W, 2), dtype=np.float32)
    f[..., 0], f[..., 1] = dx, dy
    return f


def weight(box) -> float:
    """Nearness x size by hand: (y1 - 1) / (H - 1) * sqrt(area / (H * W))."""
    x0, y0, x1, y1 = box
    return (y1 - 1) / (H - 1) * math.sqrt((x1 - x0) * (y1 - y0) / (H * W))


# --- box maths ---------------------------------------------------------------------------

def test_iou_and_departure():
    assert box_iou((0, 0, 10, 10), (5, 0, 15, 10)) == pytest.approx(50 / 150)
    assert box_iou((0, 0, 10, 10), (10, 0, 20, 10)) == 0.0  # x1 is exclusive: they only touch
    assert box_iou((0, 0, 10, 10), (0, 0, 10, 10)) == 1.0
    assert departure((0, 0, 10, 10), (5, 0, 15, 10)) == pytest.approx(2 / 3)


def test_prediction_is_constant_velocity_and_scale_rate():
    assert predict_box([(0, 0, 10, 10)]) is None  # no velocity from one box
    assert predict_box([(0, 0, 10, 10), (2, 1, 12, 11)]) == pytest.approx((4, 2, 14, 12))
    # doubling in size about a centre moving (5, 5) -> (10, 10): next 40 px wide at (15, 15)
    assert predict_box([(0, 0, 10, 10), (0, 0, 20, 20)]) == pytest.approx((-5, -5, 35, 35))
    # three boxes: the centre moved 1 then 4 px, i.e. 2.5 px a frame over the history
    assert predict_box([(0, 0, 10, 10), (1, 0, 11, 10), (5, 0, 15, 10)]) == \
        pytest.approx((7.5, 0, 17.5, 10))
    # widths 10, 20, 40: a rate of sqrt(40 / 10) = 2 per frame -> 80 about centre x 20 + 7.5
    assert predict_box([(0, 0, 10, 10), (0, 0, 20, 10), (0, 0, 40, 10)]) == \
        pytest.approx((27.5 - 40, 0, 27.5 + 40, 10))


def test_weights_are_row_weight_of_the_lowest_row_times_sqrt_area_share():
    assert nearness((0, 54, 10, 64), H) == 1.0  # lowest row 63: the bottom row
    assert nearness((0, 0, 10, 32.5), H) == pytest.approx(0.5)  # lowest row 31.5 of 63
    assert nearness((0, -9, 10, 0), H) == 0.0  # above the frame: clipped
    assert size_weight((0, 0, 16, 8), H, W) == pytest.approx(1 / 8)  # 128 of 8192 px
    assert object_weight((0, 24.5, 16, 32.5), H, W) == pytest.approx(0.5 / 8)


def test_border_contact():
    assert touches_border((0, 20, 8, 28), H, W) and touches_border((120, 20, 127, 28), H, W)
    assert touches_border((20, 56, 28, 63), H, W)  # within 2 px of the bottom
    assert not touches_border((20, 20, 28, 28), H, W)


# --- components and matching -------------------------------------------------------------

def test_components_drop_small_ones_and_give_exclusive_boxes():
    m = mask_of((10, 10, 20, 15), (30, 30, 32, 32))  # 50 px and 4 px
    m[15, 20] = True  # touches the first one diagonally: 8-connected, 51 px
    labels, boxes, areas = components(m, min_area=5)
    assert boxes == [(10.0, 10.0, 21.0, 16.0)] and areas.tolist() == [51]
    assert labels.dtype == np.uint16 and labels[30, 30] == 0 and labels[15, 20] == 1


def test_overlaps_and_greedy_one_to_one_matching():
    carried = np.array([[1, 1, 1, 2, 2, 0]], dtype=np.uint16)
    current = np.array([[1, 1, 2, 2, 2, 2]], dtype=np.uint16)
    counts = overlap_counts(carried, current, 2, 2)
    assert counts.tolist() == [[0, 0, 1], [0, 2, 1], [0, 0, 2]]
    # track 0 takes component 0 (2 px), track 1 component 1 (2 px); not track 0 twice
    match = greedy_match(counts[1:, 1:], np.array([3, 2]), np.array([2, 4]))
    assert match.tolist() == [0, 1]
    # a sliver does not link: 1 px is under a tenth of the track's 20 and the component's 30
    assert greedy_match(np.array([[1]]), np.array([20]), np.array([30])).tolist() == [-1]


# --- the tracker on moving squares -------------------------------------------------------

def run_square(xs, y0=40, size=8, tracker=None):
    """Feed a square at x0 = xs[t] (rows y0..y0+size) with the exact flow; frames' results."""
    tracker = tracker or ObjectTracker(H, W, min_area=4)
    out, prev = [], None
    for x in xs:
        flow = None if prev is None else uniform_flow(prev - x, 0)
        out.append(tracker.step(mask_of((x, y0, x + size, y0 + size)), flow))
        prev = x
    return out, tracker


def test_a_square_at_constant_velocity_departs_nothing():
    frames, _ = run_square([10, 13, 16, 19, 22, 25])
    assert frames[0] == ObjectFrame(0.0, 0.0, 1, ())
    for f in frames:
        assert f.count == 1 and f.score_max == 0.0 and f.score_sum == 0.0 and f.top == ()


def test_a_square_jumping_sideways_scores_one_minus_iou_times_weights():
    frames, _ = run_square([10, 13, 16, 23])  # predicted 19, observed 23: 4 px off
    observed = (23, 40, 31, 48)
    expected = (1 - 32 / 96) * weight(observed)  # IoU of two 8x8 boxes 4 px apart: 32 / 96
    assert frames[3].score_max == pytest.approx(expected)
    assert frames[3].top[0].event == "moved" and frames[3].top[0].box == observed
    assert frames[2].score_max == 0.0  # the first prediction (from 2 boxes) was right


def test_a_square_stopping_dead_scores_its_missed_motion():
    frames, _ = run_square([10, 13, 16, 16])  # predicted 19, stays at 16: 3 px off
    expected = (1 - 40 / 88) * weight((16, 40, 24, 48))
    assert frames[3].score_max == pytest.approx(expected)


def test_a_track_with_one_box_is_not_scored_for_departure():
    frames, _ = run_square([10, 30])  # a 20 px jump, but no velocity known yet
    assert frames[1].score_max == 0.0 and frames[1].count == 1


def test_appearing_low_in_the_frame_scores_and_entering_across_the_border_less():
    inside, border = (60, 48, 68, 56), (0, 48, 8, 56)
    for box, factor in ((inside, 1.0), (border, BORDER_ENTRY)):
        t = ObjectTracker(H, W, min_area=4)
        t.step(mask_of(), None)
        f = t.step(mask_of(box), uniform_flow(0, 0))
        assert f.top[0].event == "appeared"
        assert f.score_max == pytest.approx(factor * weight(box))
    # the same square higher up counts less (nearness)
    t = ObjectTracker(H, W, min_area=4)
    t.step(mask_of(), None)
    high = t.step(mask_of((60, 8, 68, 16)), uniform_flow(0, 0))
    assert high.score_max == pytest.approx(weight((60, 8, 68, 16))) and \
        high.score_max < weight(inside)


def test_a_vanishing_track_scores_with_its_predicted_box():
    _, t = run_square([10, 13, 16])
    f = t.step(mask_of(), uniform_flow(0, 0))
    assert f.count == 0 and f.top[0].event == "vanished"
    assert f.top[0].box == pytest.approx((19, 40, 27, 48))
    assert f.score_max == pytest.approx(weight((19, 40, 27, 48)))
    # leaving across the border is normal: its predicted box reaches past the edge
    _, t = run_square([114, 117, 120])
    assert t.step(mask_of(), uniform_flow(0, 0)).score_max == 0.0


def _merge_two_squares(topology):
    t = ObjectTracker(H, W, min_area=4, topology=topology)
    ys = (40, 48)
    t.step(mask_of((20, *ys[:1], 28, ys[1]), (40, ys[0], 48, ys[1])), None)
    for step in (1, 2, 3):  # A moves right 2 px a frame, B left 2 px
        a, b = 20 + 2 * step, 40 - 2 * step
        flow = uniform_flow(-2, 0)
        flow[:, 34:, 0] = 2  # B's pixels (right of the meeting column) came from the right
        f = t.step(mask_of((a, ys[0], a + 8, ys[1]), (b, ys[0], b + 8, ys[1])), flow)
    return f


def test_two_squares_merging_score_each_track_against_the_merged_box():
    f = _merge_two_squares("each")
    # at step 3 A is [26, 34) and B [34, 42): adjacent, one component [26, 42)
    merged = (26, 40, 42, 48)
    assert f.count == 1 and len(f.top) == 2
    assert {o.event for o in f.top} == {"merged"} and {o.box for o in f.top} == {merged}
    assert len({o.track_id for o in f.top}) == 2
    each = (1 - 64 / 128) * weight(merged)  # each predicted 8x8 box covers half the union
    assert f.score_max == pytest.approx(each) and f.score_sum == pytest.approx(2 * each)


def _split_a_square(topology):
    t = ObjectTracker(H, W, min_area=4, topology=topology)
    still = uniform_flow(0, 0)
    for flow in (None, still, still):
        t.step(mask_of((20, 40, 36, 48)), flow)
    return t.step(mask_of((20, 40, 27, 48), (29, 40, 36, 48)), still)


def test_merges_and_splits_that_keep_the_whole_where_predicted_cost_nothing_by_default():
    # the union of the two predicted boxes is the merged box [26, 42) x [40, 48): 1 - IoU = 0
    f = _merge_two_squares("union")
    assert f.count == 1 and f.score_max == 0.0 and f.top == ()
    # the parts of a still square, [20, 27) and [29, 36), span its predicted box exactly
    f = _split_a_square("union")
    assert f.count == 2 and f.score_max == 0.0 and f.score_sum == 0.0
    with pytest.raises(ValueError):
        ObjectTracker(H, W, topology="both")


def test_a_split_whose_parts_leave_the_prediction_scores_their_union():
    t = ObjectTracker(H, W, min_area=4)
    still = uniform_flow(0, 0)
    for flow in (None, still, still):
        t.step(mask_of((20, 40, 36, 48)), flow)
    # one part stays, the other is pushed 4 px right: union [20, 40) x [40, 48) = 160 px,
    # predicted [20, 36) = 128 px inside it: 1 - 128/160
    f = t.step(mask_of((20, 40, 27, 48), (31, 40, 40, 48)), still)
    whole = (20, 40, 40, 48)
    assert [o.event for o in f.top] == ["split"] and f.top[0].box == whole
    assert f.score_max == pytest.approx((1 - 128 / 160) * weight(whole))


def test_a_square_splitting_scores_each_part_against_the_parent_prediction():
    f = _split_a_square("each")
    assert f.count == 2 and [o.event for o in f.top] == ["split", "split"]
    # predicted [20, 36) x 8 rows = 128 px; each part 56 px inside it
    part = (1 - 56 / 128) * weight((20, 40, 27, 48))
    assert [o.score for o in f.top] == pytest.approx([part, part])


def test_no_flow_starts_afresh_and_scores_nothing():
    _, t = run_square([10, 13, 16])
    f = t.step(mask_of((40, 40, 48, 48)), None)  # a gap: would be a big departure
    assert f == ObjectFrame(0.0, 0.0, 1, ())
    f = t.step(mask_of((44, 40, 52, 48)), uniform_flow(-4, 0))
    assert f.score_max == 0.0  # one box of history after the reset
    f = t.step(mask_of((52, 40, 60, 48)), uniform_flow(-8, 0))  # predicted 48, observed 52
    assert f.score_max == pytest.approx((1 - 32 / 96) * weight((52, 40, 60, 48)))


def test_empty_frames():
    t = ObjectTracker(H, W)
    assert t.step(mask_of(), None) == ObjectFrame(0.0, 0.0, 0, ())
    assert t.step(mask_of(), uniform_flow(0, 0)) == ObjectFrame(0.0, 0.0, 0, ())
    with pytest.raises(ValueError):
        t.step(np.zeros((H + 1, W), dtype=bool), None)


# --- bounded state: a replay of the 3 frames before gives the same result --------------------

def scene(t: int) -> tuple[np.ndarray, np.ndarray]:
    """Frame t of a busy scene and its exact flow back to t-1: A accelerates (1, 2, 3 ... px a
    frame) until it runs into the still E; B appears inside at t = 4 and vanishes at t = 9; C
    enters across the right border at 3 px a frame."""
    def objects(t):
        objs = [((10 + t * (t + 1) // 2, 40, 18 + t * (t + 1) // 2, 48), (t, 0)),  # A, dx = t
                ((62, 38, 72, 50), (0, 0))]  # E
        if 4 <= t < 9:
            objs.append(((90, 20, 100, 30), (0, 0)))  # B
        objs.append(((128 - 3 * t, 52, 138 - 3 * t, 60), (-3, 0)))  # C
        return objs

    m = np.zeros((H, W), dtype=bool)
    flow = np.zeros((H, W, 2), dtype=np.float32)
    for (x0, y0, x1, y1), (dx, dy) in objects(t):
        x0c, x1c = max(x0, 0), min(x1, W)
        m[y0:y1, x0c:x1c] = True
        flow[y0:y1, x0c:x1c] = (-dx, -dy)
    return m, flow


def without_ids(f: ObjectFrame):
    return f.score_max, f.score_sum, f.count, [(o.box, o.score, o.event) for o in f.top]


def test_replaying_the_three_frames_before_gives_an_identical_result():
    n = 12
    frames = [scene(t) for t in range(n)]
    full = ObjectTracker(H, W, min_area=4, keep=10)
    results = [full.step(m, None if t == 0 else f) for t, (m, f) in enumerate(frames)]
    events = {o.event for r in results for o in r.top}
    assert {"moved", "appeared", "vanished", "merged"} <= events  # the scene exercises them
    differs_with_two = False
    for t in range(3, n):
        for first_flow in (True, False):  # the replay may or may not have the flow before
            replay = ObjectTracker(H, W, min_area=4, keep=10)
            for s in range(t - 3, t):
                m, f = frames[s]
                replay.step(m, f if (s > t - 3 or first_flow) and s > 0 else None)
            assert without_ids(replay.step(*frames[t])) == without_ids(results[t]), t
        short = ObjectTracker(H, W, min_area=4, keep=10)
        short.step(frames[t - 2][0], None)
        short.step(*frames[t - 1])
        differs_with_two |= without_ids(short.step(*frames[t])) != without_ids(results[t])
    assert differs_with_two  # the third box of history does count (A accelerates)
