"""The detector's ByteTrack-style tracker (cornermine.detect.tracker): birth, confirmation,
two-stage association, carrying, loss and death, ego-motion compensation and its state as data."""

from __future__ import annotations

import json

import numpy as np

from cornermine.detect.tracker import MAX_MISSES, ByteTracker, Detections


def dets(*rows) -> Detections:
    """rows of (x0, y0, x1, y1, score, label)."""
    if not rows:
        return Detections.empty()
    return Detections(np.array([r[:4] for r in rows], float), np.array([r[4] for r in rows]),
                      tuple(r[5] for r in rows))


CAR = (100, 100, 140, 130, 0.9, "car")
BIKE = (300, 100, 320, 150, 0.8, "bicycle")


def events(views):
    return [(v.track_id, v.event, v.confidence) for v in views]


def test_first_detections_appear_at_once_then_track():
    t = ByteTracker(640, 360)
    first = t.step(dets(CAR, BIKE))
    assert events(first) == [(1, "appeared", 0.9), (2, "appeared", 0.8)]
    assert all(v.mahalanobis == 0.0 and v.age == 0 and v.hits == 1 for v in first)
    again = t.step(dets(CAR, BIKE))
    assert events(again) == [(1, "tracked", 0.9), (2, "tracked", 0.8)]
    assert [(v.age, v.hits, v.since_match) for v in again] == [(1, 2, 0), (1, 2, 0)]
    np.testing.assert_allclose(again[0].box, CAR[:4], atol=1e-9)  # at rest: exactly where it was
    assert again[0].mahalanobis == 0.0  # the box is where a resting track predicts it


def test_a_skipped_frame_carries_the_boxes_without_confidence():
    t = ByteTracker(640, 360)
    t.step(dets(CAR))
    carried = t.step(None)
    assert events(carried) == [(1, "tracked", None)] and carried[0].since_match == 1


def test_a_later_track_is_tentative_until_its_second_hit():
    t = ByteTracker(640, 360)
    t.step(dets(CAR))
    assert events(t.step(dets(CAR, BIKE))) == [(1, "tracked", 0.9)]  # the bike is tentative
    assert events(t.step(dets(CAR, BIKE))) == [(1, "tracked", 0.9), (2, "appeared", 0.8)]


def test_weak_detections_continue_tracks_but_start_none():
    t = ByteTracker(640, 360)
    t.step(dets(CAR))
    weak = (*CAR[:4], 0.3, "car")
    assert events(t.step(dets(weak, (400, 200, 430, 240, 0.3, "person")))) == [(1, "tracked", 0.3)]
    assert [tr.track_id for tr in t.tracks] == [1]
    assert events(t.step(dets((*CAR[:4], 0.05, "car")))) == [(1, "lost", None)]  # below LOW: ignored


def test_a_lost_track_is_found_again_with_its_id_or_dies():
    t = ByteTracker(640, 360)
    t.step(dets(CAR))
    assert events(t.step(dets())) == [(1, "lost", None)]
    assert t.step(dets()) == []  # lost: not reported again
    found = t.step(dets(CAR))
    assert events(found) == [(1, "tracked", 0.9)] and found[0].since_match == 0
    t.step(dets())
    for _ in range(MAX_MISSES):
        t.step(dets())
    assert t.tracks == []


def test_ego_motion_keeps_a_track_through_a_camera_pan():
    pan = np.array([[1.0, 0, 30.0], [0, 1.0, 0]])  # everything moves 30 px right: no overlap left
    moved = (130, 100, 170, 130, 0.9, "car")
    plain = ByteTracker(640, 360)
    plain.step(dets(CAR))
    assert [v.track_id for v in plain.step(dets(moved))] == [1]  # only the lost track 1
    assert [tr.track_id for tr in plain.tracks] == [1, 2] and plain.tracks[1].state == "tentative"
    warped = ByteTracker(640, 360)
    warped.step(dets(CAR))
    views = warped.step(dets(moved), pan)
    assert events(views) == [(1, "tracked", 0.9)] and views[0].mahalanobis < 1e-6


def test_the_innovation_grows_with_the_surprise():
    t = ByteTracker(640, 360)
    t.step(dets(CAR))
    small = t.step(dets((102, 100, 142, 130, 0.9, "car")))[0].mahalanobis
    t2 = ByteTracker(640, 360)
    t2.step(dets(CAR))
    large = t2.step(dets((110, 100, 150, 130, 0.9, "car")))[0].mahalanobis
    assert 0 < small < large


def test_a_track_that_leaves_the_frame_dies():
    t = ByteTracker(640, 360)
    t.step(dets(CAR))
    t.step(None, np.array([[1.0, 0, 700.0], [0, 1.0, 0]]))
    assert t.tracks == []


def test_the_state_as_json_continues_exactly():
    frames = [dets(CAR, BIKE), None, dets((104, 101, 144, 131, 0.85, "car")), dets(BIKE),
              dets((108, 102, 148, 132, 0.9, "truck"), BIKE), None, dets()]
    whole = ByteTracker(640, 360)
    got = [whole.step(d, np.array([[1.01, 0, 1.0], [0, 1.01, 0.5]])) for d in frames]
    for cut in range(1, len(frames)):
        first = ByteTracker(640, 360)
        for d in frames[:cut]:
            first.step(d, np.array([[1.01, 0, 1.0], [0, 1.01, 0.5]]))
        resumed = ByteTracker.from_state(640, 360, json.loads(json.dumps(first.state())))
        for d, want in zip(frames[cut:], got[cut:]):
            views = resumed.step(d, np.array([[1.01, 0, 1.0], [0, 1.01, 0.5]]))
            assert [(v.track_id, v.event, v.label, v.confidence, v.mahalanobis, v.age, v.hits)
                    for v in views] == [(v.track_id, v.event, v.label, v.confidence, v.mahalanobis,
                                         v.age, v.hits) for v in want]
            assert all(np.array_equal(a.box, b.box) for a, b in zip(views, want))
