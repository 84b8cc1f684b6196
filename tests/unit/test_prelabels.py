"""Detector tracks as pre-labels, by hand: the stored objects of version 1 and 2, a clip's
tracks from the source frames' objects, and each view's unit (Label Studio percent and
1-based frames, CVAT pixels and outside keyframes, FiftyOne relative boxes), and the
overlay's caption and colour."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import numpy as np
import pyarrow as pa
import pytest

from cornermine.export.formats import cvat, labelstudio
from cornermine.export.formats.common import ClipEvent, clip_tracks
from cornermine.export.overlay import OBJECT_COLOUR, TRACK_COLOURS, draw_overlay, object_caption
from cornermine.store.tables import (
    META_KEY,
    OBJECT_TYPE,
    OBJECT_TYPE_V1,
    OBJECTS_VERSION,
    VIDEO_SCHEMA,
    FrameObject,
    conform,
    known_schema,
)


def _track(track, label="car", conf=0.9, box=(0.1, 0.2, 0.4, 0.6), score=0.0, event="tracked"):
    return FrameObject(*box, score, event, label, conf, track)


FLOW = FrameObject(0.0, 0.0, 0.5, 0.5, 2.0, "moved")  # a flow-cue object: no label, no track


# --- the stored column -----------------------------------------------------------------

def _objects_table(entries, struct, meta: dict | None):
    """A one-column-short video table: every VIDEO_SCHEMA column null but ``objects``."""
    n = len(entries)
    cols = {f.name: pa.nulls(n, f.type) for f in VIDEO_SCHEMA if f.name != "objects"}
    cols["objects"] = pa.array(entries, pa.list_(struct))
    t = pa.table(cols)
    return t.replace_schema_metadata({META_KEY: json.dumps(meta).encode()} if meta is not None else None)


def test_a_version_1_table_reads_with_the_detector_fields_null():
    v1 = {"x0": 0.125, "y0": 0.25, "x1": 0.375, "y1": 0.5, "score": 1.5, "event": "moved"}
    t = _objects_table([[v1], [], None], OBJECT_TYPE_V1, {"video_id": "a"})
    assert known_schema(t.schema)  # an old table is still cornermine's
    got = conform(t)
    assert got.schema.field("objects").type == pa.list_(OBJECT_TYPE)
    assert got["objects"].to_pylist() == [[{**v1, "label": None, "confidence": None, "track": None}], [], None]
    assert FrameObject.of(v1) == FrameObject(0.125, 0.25, 0.375, 0.5, 1.5, "moved", None, None, None)


def test_the_detector_fields_count_only_where_the_footer_says_version_2():
    entry = {"x0": 0.25, "y0": 0.5, "x1": 0.75, "y1": 1.0, "score": 0.0, "event": "appeared",
             "label": "bus", "confidence": 0.5, "track": 7}
    v2 = _objects_table([[entry]], OBJECT_TYPE, {"objects_version": OBJECTS_VERSION})
    assert conform(v2)["objects"].to_pylist() == [[entry]]
    for meta in ({}, None):  # no objects_version: version 1, whatever the struct
        got = conform(_objects_table([[entry]], OBJECT_TYPE, meta))["objects"].to_pylist()
        assert got == [[{**entry, "label": None, "confidence": None, "track": None}]]


# --- a clip's tracks ---------------------------------------------------------------------

def test_clip_tracks_in_clip_frames_split_where_the_track_is_missing():
    # clip = source frames 10..17; track 5 on 9 (before the clip), 10-12, missing on 13,
    # back on 14-15; track 7 on 16-17, to the clip's end; a flow-cue object is no track
    objects = {9: [_track(5)], 10: [_track(5), FLOW], 11: [_track(5)], 12: [_track(5)], 13: [FLOW],
               14: [_track(5)], 15: [_track(5, conf=None)], 16: [_track(7, "person")],
               17: [_track(7, "person")], 18: [_track(7, "person")]}
    five, seven = clip_tracks(objects, clip_start=10, n_frames=8)
    assert five.track == 5 and five.label == "car"
    assert [[b.frame for b in run] for run in five.runs] == [[0, 1, 2], [4, 5]]
    assert five.leaves == (3, 6)  # clip frame 3 (source 13), then 6 (source 16, scored without it)
    assert five.runs[1][1].confidence is None
    assert seven.label == "person" and [b.frame for b in seven.boxes] == [6, 7] and seven.leaves == (None,)


def test_clip_tracks_continue_over_frames_a_resampled_scan_did_not_score():
    # --fps: only source frames 0, 3, 6, 9 were scored (keys), the clip holds 0..10
    objects = {0: [_track(1)], 3: [_track(1)], 6: [], 9: [_track(1)]}
    (one,) = clip_tracks(objects, clip_start=0, n_frames=11)
    assert [[b.frame for b in run] for run in one.runs] == [[0, 3], [9]]
    assert one.leaves == (6, 10)  # the next scored frame; after the last scored one, the next frame
    (label,) = clip_tracks({0: [_track(2, label="tram"), ], 1: [_track(2, label=None)],
                            2: [_track(2, label="tram")]}, 0, 3)
    assert label.label == "tram" and label.leaves == (None,)


# --- the views' units ---------------------------------------------------------------------

def _event(n_frames=8, fps=4.0, width=200, height=100) -> ClipEvent:
    return ClipEvent("clip", "clips/clip.mp4", fps, n_frames, 0, 2, 4, width, height, None)


def test_label_studio_region_in_percent_and_one_based_frames():
    objects = {10: [_track(5, box=(0.1, 0.2, 0.4, 0.6))], 11: [_track(5, conf=0.5, box=(0.2, 0.2, 0.5, 0.7))],
               12: [], 13: [_track(5, conf=None)], 14: [_track(5, conf=None)]}
    (t,) = clip_tracks(objects, 10, 5)
    region = labelstudio.track_region(_event(n_frames=5), t)
    assert region["type"] == "videorectangle" and region["from_name"] == "box"
    assert region["value"]["labels"] == ["car"] and region["meta"] == {"text": ["track 5"]}
    assert region["score"] == pytest.approx(0.7)  # mean of the detector's 0.9 and 0.5
    seq = region["value"]["sequence"]
    assert [(s["frame"], s["enabled"]) for s in seq] == [(1, True), (2, False), (4, True), (5, True)]
    assert seq[1]["x"] == pytest.approx(20.0) and seq[1]["y"] == pytest.approx(20.0)
    assert seq[1]["width"] == pytest.approx(30.0) and seq[1]["height"] == pytest.approx(50.0)
    assert seq[1]["time"] == pytest.approx(0.25)  # clip frame 1 at 4 fps
    config = ET.fromstring(labelstudio.config(["car", 'a "quoted" class']))
    labels = [el.get("value") for el in config.iter("Label")]
    assert labels[-3:] == ["corner case", "car", 'a "quoted" class']


def test_cvat_track_in_pixels_with_an_outside_keyframe_where_it_is_missing():
    objects = {10: [_track(5, box=(0.1, 0.2, 0.4, 0.6))], 11: [_track(5, conf=None, box=(0.2, 0.2, 0.5, 0.7))],
               12: [], 13: [_track(5)], 14: []}
    (t,) = clip_tracks(objects, 10, 6)
    root = ET.Element("annotations")
    track = cvat.track_element(root, _event(n_frames=6), t, 3)
    assert track.get("id") == "3" and track.get("label") == "car"
    boxes = [(int(b.get("frame")), b.get("outside"), b.get("keyframe")) for b in track.findall("box")]
    assert boxes == [(0, "0", "1"), (1, "0", "1"), (2, "1", "1"), (3, "0", "1"), (4, "1", "1")]
    second = track.findall("box")[1]
    assert [second.get(k) for k in ("xtl", "ytl", "xbr", "ybr")] == ["40.00", "20.00", "100.00", "70.00"]
    attrs = {a.get("name"): a.text for a in second.findall("attribute")}
    assert attrs == {"track": "5", "confidence": "", "score": "0.0000", "event": "tracked"}
    outside = track.findall("box")[2]
    assert outside.get("xtl") == "40.00"  # where it was last seen
    spec = {s["name"]: s for s in cvat.label_spec(["car"])}
    assert set(spec) == {"corner case", "car"}
    assert {a["name"]: a["mutable"] for a in spec["car"]["attributes"]} == {
        "track": False, "confidence": True, "score": True, "event": True}


def test_fiftyone_detections_relative_with_the_track_index():
    class Labels:  # fiftyone's two label classes as plain records (the view is checked with
        class Detection(dict):  # fiftyone itself in tests/integration/test_prelabels.py)
            def __init__(self, **kw):
                super().__init__(kw)

        class Detections(dict):
            def __init__(self, detections):
                super().__init__(detections=detections)

    from cornermine.export.formats.fiftyone_view import track_detections

    (t,) = clip_tracks({4: [_track(9, "bus", 0.25, (0.5, 0.25, 0.75, 1.0))]}, 3, 2)
    frames = track_detections(Labels, [t])
    ((frame, fields),) = frames.items()
    (det,) = fields["tracks"]["detections"]
    assert frame == 2  # clip frame 1, FiftyOne counts from 1
    assert det == {"label": "bus", "bounding_box": [0.5, 0.25, 0.25, 0.75], "confidence": 0.25,
                   "index": 9, "score": 0.0, "event": "tracked"}


# --- the overlay --------------------------------------------------------------------------

def test_overlay_draws_tracks_with_class_and_id_in_their_colour_and_flow_objects_in_magenta():
    assert object_caption(FLOW) == ("moved 2.00", OBJECT_COLOUR)
    assert object_caption(_track(8, "bicycle")) == ("bicycle #8", TRACK_COLOURS[8 % len(TRACK_COLOURS)])
    rgb = np.zeros((90, 160, 3), np.uint8)
    track = _track(1, box=(0.5, 0.5, 0.75, 1.0))
    out = draw_overlay(rgb, None, 0.0, None, None, "", [FLOW, track])
    assert tuple(out[60, 80]) == TRACK_COLOURS[1]  # the track's left edge, x = 0.5 * 160
    assert tuple(out[30, 0]) == OBJECT_COLOUR  # the flow object's left edge
    assert (out[30:42, 80:130] != 0).any()  # its caption above the box

