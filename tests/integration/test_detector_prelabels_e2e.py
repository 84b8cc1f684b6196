"""The detector, the tracker and the pre-labels end to end on the two shipped clips: a real scan
(YOLOX-nano under OpenVINO, the tracker, no segmenter to keep it short), then the real
`cornermine export` with the Label Studio and CVAT views and ``--overlay``: every exported clip's
views carry the tracks the scan stored for its frames, no test-made table in between."""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from cornermine import read_corpus

from .test_export_cli import cli

pytestmark = pytest.mark.slow  # scans the shipped clips end to end

EXAMPLES = Path(__file__).parents[2] / "examples" / "data"


@pytest.fixture(scope="module")
def scanned(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("det") / "out"
    cli("scan", EXAMPLES, "--out", out, "--segmenter", "none", "--detector", "yolox-nano",
        "--fps", "10", "--quiet")  # vd_test_video: 38 frames at 25 frames/s
    return out


def _tracks_by_video(out: Path) -> dict[str, dict[int, set[str]]]:
    df = read_corpus(out, columns=["video_id", "path", "frame", "objects"])
    found: dict[str, dict[int, set[str]]] = {}
    for path, objects in zip(df["path"], df["objects"]):
        for o in objects if objects is not None else ():
            if o["track"] is not None:
                found.setdefault(Path(path).name, {}).setdefault(int(o["track"]), set()).add(o["label"])
    return found


def test_every_shipped_clip_gets_tracked_road_users(scanned):
    tracks = _tracks_by_video(scanned)
    assert set(tracks) == {"vd_test_video.mp4", "solidWhiteRight.mp4"}
    for name, per_track in tracks.items():
        labels = set().union(*per_track.values())
        assert "car" in labels, (name, labels)
        # the detector may flicker between close classes (car/truck) on one track; the views
        # label a track by its most frequent class
        assert labels <= {"person", "bicycle", "car", "motorcycle", "bus", "truck", "train"}


def test_the_exports_carry_the_scanned_tracks(scanned, tmp_path):
    dest = tmp_path / "ex"
    cli("export", scanned, "--top", "3", "--dest", dest, "--format", "labelstudio", "--format", "cvat",
        "--overlay", "--score", "eps")
    tasks = json.loads((dest / "labelstudio" / "tasks.json").read_text())
    rects = [r for t in tasks for p in t.get("predictions", []) for r in p["result"]
             if r["type"] == "videorectangle"]
    tracks = [r for r in rects if "_track" in r["id"]]  # beside each event's own box
    assert tracks, "no track reached Label Studio"
    assert all(r["value"]["sequence"] and r["value"]["labels"][0] in
               {"person", "bicycle", "car", "motorcycle", "bus", "truck", "train"} for r in tracks)
    xmls = sorted((dest / "cvat").rglob("*.xml"))
    assert len(xmls) == 3
    # CVAT: the event's box and each detector track, one <track> each, as in Label Studio
    assert sum(len(ET.parse(x).getroot().findall("track")) for x in xmls) == len(rects)
