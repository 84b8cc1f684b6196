"""The detector's tracks as pre-labels, through the real `cornermine export`: a scanned OUT
whose score tables are rewritten (through the store's own functions, so with its real
schema) with objects of version 2, as the scan's detector stores them, then exported to
Label Studio, CVAT and FiftyOne and with ``--overlay``; each view is checked against its
tool as tests/integration/test_formats.py does, frame by frame against the stored boxes.
Tables of objects version 1 export as before: no track, no detector field."""

from __future__ import annotations

import importlib.util
import json
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pytest

from cornermine.store.tables import (
    OBJECT_TYPE_V1,
    OBJECTS_VERSION,
    VIDEO_SCHEMA,
    read_meta,
    read_video_table,
    video_tables,
    with_meta,
    write_table_atomic,
)

from .test_export_cli import cli, decode, scan, two_videos

pytestmark = pytest.mark.slow  # scans video end to end

DATA = Path(__file__).parents[1] / "data"
WIDTH, HEIGHT = 160, 96  # make_video's frame size

# track id -> (class, frames it is stored on); boxes and confidences are functions of the frame
TRACKS = {3: ("car", [f for f in range(20, 31) if f != 26]), 8: ("person", list(range(5, 39)))}
CARRIED = {28}  # frames on which the tracker carried track 3 between detections


def track_entry(track: int, f: int) -> dict:
    """The stored version-2 entry of ``track`` on source frame ``f`` (fractions of the frame)."""
    if track == 3:
        x0 = 0.125 + 0.015625 * (f - 20)
        box = (x0, 0.25, x0 + 0.25, 0.75)
        conf = None if f in CARRIED else 0.875
        event = "appeared" if f == 20 else "lost" if f == 30 else "tracked"
    else:
        box, conf, event = (0.5, 0.125, 0.625, 0.5), 0.5, "tracked"
    return dict(zip(("x0", "y0", "x1", "y1"), box), score=0.25 * (f % 4), event=event,
                label=TRACKS[track][0], confidence=conf, track=track)


def with_tracks(out: Path, version: int = OBJECTS_VERSION) -> Path:
    """Rewrite OUT's score tables with the detector tracks of TRACKS beside the flow-cue
    objects (``version`` 1: the flow-cue objects alone, in the old struct), then rebuild
    the corpus with `cornermine normalize`."""
    for path in video_tables(out):
        meta = read_meta(path)
        t = read_video_table(path)
        objects = []
        for f, entries in zip(t["frame"].to_pylist(), t["objects"].to_pylist()):
            if entries is not None:  # a scored frame
                entries = entries + [track_entry(k, f) for k, (_, frames) in TRACKS.items() if f in frames]
            objects.append(entries)
        i = VIDEO_SCHEMA.get_field_index("objects")
        if version >= 2:
            t = t.set_column(i, VIDEO_SCHEMA.field(i), pa.array(objects, VIDEO_SCHEMA.field(i).type))
            meta = {**meta, "objects_version": version}
        else:
            old = t["objects"].cast(pa.list_(OBJECT_TYPE_V1))
            t = t.set_column(i, pa.field("objects", old.type), old)
        write_table_atomic(t.replace_schema_metadata(with_meta(t.schema, meta).metadata), path)
    cli("normalize", out)
    return out


def _has(module: str) -> bool:
    return importlib.util.find_spec(module) is not None


def _export(out: Path, dest: Path) -> Path:
    formats = ["labelstudio", "cvat"] + (["fiftyone"] if _has("fiftyone") else [])
    cli("export", out, "--top", "3", "--min-gap", "0.5", "--dest", dest, "--overlay",
        *[a for f in formats for a in ("--format", f)])
    return dest


@pytest.fixture(scope="module")
def scanned(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("prelabels")
    return scan(two_videos(d / "videos"), d / "out", "--history", "2")


@pytest.fixture(scope="module")
def exported(scanned, tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("prelabels_v2")
    out = with_tracks(Path(shutil.copytree(scanned, d / "out")))
    moved = d / "elsewhere"  # a copied DEST works the same
    shutil.copytree(_export(out, d / "dest"), moved)
    shutil.rmtree(d / "dest")
    return moved


def _rows(dest: Path) -> pd.DataFrame:
    m = pd.read_parquet(dest / "manifest.parquet")
    assert len(m) >= 2
    return m


def expected_boxes(r, track: int) -> dict[int, dict]:
    """Clip frame (0-based) -> the stored entry of ``track``, for the clip of manifest row r."""
    last = r.clip_start_frame + r.clip_frames - 1
    return {f - r.clip_start_frame: track_entry(track, f) for f in TRACKS[track][1]
            if r.clip_start_frame <= f <= last}


def test_label_studio_has_a_sequence_per_track_in_percent_and_its_classes(exported):
    jsonschema = pytest.importorskip("jsonschema", reason="pip install -e '.[test]'")
    tasks = json.loads((exported / "labelstudio" / "tasks.json").read_text())
    jsonschema.validate(tasks, json.loads((DATA / "labelstudio_tasks.schema.json").read_text()))
    config = ET.fromstring((exported / "labelstudio" / "config.xml").read_text())
    box_labels = [el.get("value") for el in config.find("Labels").iter("Label")]
    assert box_labels == ["corner case", "person", "bicycle", "car", "motorcycle", "bus", "truck", "train"]
    for task, r in zip(tasks, _rows(exported).itertuples()):
        regions = {x["id"]: x for x in task["predictions"][0]["result"]}
        for track, (label, _) in TRACKS.items():
            want = expected_boxes(r, track)
            region = regions.get(f"{r.name}_track{track}")
            if not want:
                assert region is None
                continue
            assert region["value"]["labels"] == [label] and region["to_name"] == "video"
            seq = region["value"]["sequence"]
            assert [s["frame"] for s in seq] == [f + 1 for f in want]  # Label Studio counts from 1
            for s in seq:
                e = want[s["frame"] - 1]
                assert s["x"] == pytest.approx(100 * e["x0"]) and s["y"] == pytest.approx(100 * e["y0"])
                assert s["width"] == pytest.approx(100 * (e["x1"] - e["x0"]))
                assert s["height"] == pytest.approx(100 * (e["y1"] - e["y0"]))
                assert s["time"] == pytest.approx((s["frame"] - 1) / r.fps)
            # hidden after its last frame before the gap at source 26, and after its last one
            off = {s["frame"] - 1 + r.clip_start_frame for s in seq if not s["enabled"]}
            last = r.clip_start_frame + r.clip_frames - 1
            assert off == ({25, 30} if track == 3 else {38}) & set(range(r.clip_start_frame, last))


@pytest.mark.labelstudio
def test_label_studio_sdks_validator_takes_the_tracks(exported):
    pytest.importorskip("label_studio_sdk", reason="pip install -e '.[test,labelstudio-check]' "
                        "(it pins OpenCV < 4.13: use an environment of its own)")
    from label_studio_sdk.label_interface import LabelInterface

    li = LabelInterface((exported / "labelstudio" / "config.xml").read_text())
    li.validate()
    tasks = json.loads((exported / "labelstudio" / "tasks.json").read_text())
    assert any(x["id"].endswith("_track3") for t in tasks for x in t["predictions"][0]["result"])
    for task in tasks:
        assert li.validate_task({"data": task["data"]})
        assert li.validate_prediction(task["predictions"][0], return_errors=True) == []


def test_cvat_has_a_track_per_detector_track_with_outside_keyframes(exported):
    xmlschema = pytest.importorskip("xmlschema")
    schema = xmlschema.XMLSchema(str(DATA / "cvat_video_1_1.xsd"))
    labels = {s["name"]: s for s in json.loads((exported / "cvat" / "labels.json").read_text())}
    assert {"corner case", "person", "car", "train"} <= set(labels)
    for r in _rows(exported).itertuples():
        xml = exported / "cvat" / f"{r.name}.xml"
        schema.validate(str(xml))
        root = ET.parse(xml).getroot()
        declared = {el.findtext("name") for el in root.iter("label")}
        assert declared == set(labels)
        tracks = {int(next(a.text for a in t.iter("attribute") if a.get("name") == "track")): t
                  for t in root.findall("track") if t.get("label") != "corner case"}
        for track, (label, _) in TRACKS.items():
            want = expected_boxes(r, track)
            if not want:
                assert track not in tracks
                continue
            t = tracks[track]
            assert t.get("label") == label
            boxes = {int(b.get("frame")): b for b in t.findall("box")}
            inside = sorted(f for f, b in boxes.items() if b.get("outside") == "0")
            assert inside == sorted(want)
            assert all(b.get("keyframe") == "1" for b in boxes.values())
            for f in inside:
                b, e = boxes[f], want[f]
                assert float(b.get("xtl")) == pytest.approx(e["x0"] * WIDTH, abs=0.005)
                assert float(b.get("ybr")) == pytest.approx(e["y1"] * HEIGHT, abs=0.005)
                attrs = {a.get("name"): a.text for a in b.findall("attribute")}
                assert (attrs["confidence"] or "") == ("" if e["confidence"] is None else f"{e['confidence']:.4f}")
                assert attrs["event"] == e["event"]
            outside = sorted(f + r.clip_start_frame for f, b in boxes.items() if b.get("outside") == "1")
            ends = [26, 31] if track == 3 else [39]
            assert outside == [f for f in ends if f < r.clip_start_frame + r.clip_frames]
    if _has("datumaro"):
        _check_in_datumaro(exported)


def _check_in_datumaro(exported: Path) -> None:
    import datumaro as dm

    r = next(r for r in _rows(exported).itertuples() if expected_boxes(r, 3))
    one = exported.parent / "cvat_one"
    one.mkdir(exist_ok=True)
    shutil.copy(exported / "cvat" / f"{r.name}.xml", one / "annotations.xml")
    ds = dm.Dataset.import_from(str(one), "cvat")
    labels = ds.categories()[dm.AnnotationType.label]
    cars = {int(item.id.split("_")[-1]) for item in ds for a in item.annotations
            if a.type == dm.AnnotationType.bbox and not a.attributes["outside"]
            and labels[a.label].name == "car"}
    assert cars == set(expected_boxes(r, 3))


@pytest.mark.fiftyone
def test_fiftyone_has_the_tracks_per_frame_with_their_index(exported):
    pytest.importorskip("fiftyone", reason="pip install -e '.[test,fiftyone]' "
                        "(it pins OpenCV < 5: use an environment of its own)")
    from fiftyone.utils.data.importers import FiftyOneVideoLabelsDatasetImporter

    importer = FiftyOneVideoLabelsDatasetImporter(str(exported / "fiftyone"))
    with importer:
        samples = {Path(s[0]).resolve(): s for s in importer}
    for r in _rows(exported).itertuples():
        _, _, _, frames = samples[(exported / r.clip_path).resolve()]
        for track, (label, _) in TRACKS.items():
            want = expected_boxes(r, track)
            got = {n - 1: d for n, fr in frames.items() if "tracks" in fr
                   for d in fr["tracks"].detections if d.index == track}
            assert sorted(got) == sorted(want)
            for f, d in got.items():
                e = want[f]
                assert d.label == label
                assert d.bounding_box == pytest.approx([e["x0"], e["y0"], e["x1"] - e["x0"], e["y1"] - e["y0"]])
                assert d.confidence == (None if e["confidence"] is None else pytest.approx(e["confidence"]))


def test_overlay_draws_the_tracks_where_they_are_stored(exported):
    r = next(r for r in _rows(exported).itertuples() if expected_boxes(r, 8))
    overlay, clip = decode(exported / r.overlay_path), decode(exported / r.clip_path)
    f, e = next(iter(expected_boxes(r, 8).items()))
    x, y = round(e["x0"] * WIDTH), round((e["y0"] + e["y1"]) / 2 * HEIGHT)  # the left edge
    # the box drawn in its track's colour over the frame, where the clip itself is untouched
    assert abs(overlay[f][y, x].astype(int) - clip[f][y, x].astype(int)).sum() > 120


def test_version_1_tables_export_as_before(scanned, tmp_path):
    out = with_tracks(Path(shutil.copytree(scanned, tmp_path / "out")), version=1)
    dest = _export(out, tmp_path / "dest")
    tasks = json.loads((dest / "labelstudio" / "tasks.json").read_text())
    assert not [x for t in tasks for x in t["predictions"][0]["result"] if "_track" in x["id"]]
    for xml in (dest / "cvat").glob("*.xml"):
        assert [t.get("label") for t in ET.parse(xml).getroot().findall("track")] == ["corner case"]
