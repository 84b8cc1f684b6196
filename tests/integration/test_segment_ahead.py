"""The segmenter running one chunk ahead in its own thread (scanning/lookahead.py) gives the
tables of segmenting in line, whatever the chunk size or keyframe step."""

from __future__ import annotations

import threading

import pytest

from cornermine.relevance.keyframes import Keyframes
from cornermine.scanning import pipeline
from cornermine.scanning.lookahead import SegmentAhead

from .ops_common import (
    FAST,
    assert_same_tables,
    bright_segmenter,
    invoke,
    road_users_video,
)

pytestmark = pytest.mark.slow  # every test here scans video end to end


class InLine(SegmentAhead):
    """What the scan did before: nothing runs ahead, each chunk is segmented when scored."""

    def __init__(self, relevance, segmenter, enabled=True, detect=None):
        super().__init__(relevance, segmenter, enabled=False)  # the detector too runs in line


@pytest.mark.parametrize("extra", [["--batch", "1"], ["--batch", "3"],
                                   ["--batch", "4", "--seg-every", "2"]])
def test_segmenting_ahead_gives_the_tables_of_segmenting_in_line(tmp_path, monkeypatch, extra):
    vids = tmp_path / "vids"
    road_users_video(vids / "drive.mp4", 24)
    model = bright_segmenter(tmp_path / "bright.pt")
    args = [vids, *FAST, "--segmenter", f"torchscript:{model}", "--seg-size", "128x64", *extra,
            "--quiet"]
    threads: list[str] = []
    segment = Keyframes.segment

    def spy(self, *a, **k):
        threads.append(threading.current_thread().name)
        return segment(self, *a, **k)

    monkeypatch.setattr(Keyframes, "segment", spy)
    r = invoke(["scan", *args, "--out", tmp_path / "ahead"])
    assert r.exit_code == 0, r.output
    assert threads and all(t.startswith("cornermine-segment") for t in threads), threads
    threads.clear()
    monkeypatch.setattr(pipeline, "SegmentAhead", InLine)
    r = invoke(["scan", *args, "--out", tmp_path / "inline"])
    assert r.exit_code == 0, r.output
    assert threads and not any(t.startswith("cornermine-segment") for t in threads), threads
    assert_same_tables(tmp_path / "ahead", tmp_path / "inline")
