"""The detector in real scans of a shipped clip: any --batch gives the same tracks, a scan killed
(kill -9) at a committed part and run again gives exactly the tables of an uninterrupted one,
--detect-every counts from the video's start, and an OUT made before the detector keeps its
configuration until the user asks for the detector."""

from __future__ import annotations

import shutil
import subprocess
import sys
import time

import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from cornermine.cli.main import app
from cornermine.store.runs import read_runs
from cornermine.store.tables import read_meta, read_video_table
from tests.conftest import CLIPS

from .ops_common import REPO, assert_same_tables, cli_env

pytestmark = pytest.mark.slow  # every test here scans video end to end

runner = CliRunner()
CLIP = CLIPS / "vd_test_video.mp4"  # 38 frames at 1280x720: two cars ahead
ARGS = ["--segmenter", "none", "--predictor", "flow", "--size", "128x64", "--history", "2",
        "--checkpoint-frames", "4", "--quiet"]
OLD = REPO / "tests" / "data" / "out_0.2.0"


def scan(out, *extra):
    res = runner.invoke(app, ["scan", str(CLIP), "--out", str(out), *ARGS, *map(str, extra)])
    assert res.exit_code == 0, res.output
    return out


def tracks(out):
    (table,) = list((out / "scores").glob("*.parquet"))
    rows = read_video_table(table).to_pylist()
    return [[(o["track"], o["label"], o["event"]) for o in r["objects"] or [] if o["track"] is not None]
            for r in rows]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    return scan(tmp_path_factory.mktemp("ref") / "out", "--batch", "16")


def test_the_tracks_are_stored_and_any_batch_gives_them(reference, tmp_path):
    got = tracks(reference)
    assert sum(1 for f in got if any(label == "car" for _, label, _ in f)) >= 30  # the two cars
    ids = {t for f in got for t, _, _ in f}
    assert ids and min(ids) == 1
    (table,) = list((reference / "scores").glob("*.parquet"))
    meta = read_meta(table)
    assert meta["objects_version"] == 2 and meta["config"]["detector"] == "yolox-nano"
    assert "detector" in meta["config"]["model_fingerprints"]
    for batch in (1, 2):
        assert_same_tables(reference, scan(tmp_path / f"b{batch}", "--batch", batch))


def _kill_after_parts(out, parts: int, *extra) -> None:
    proc = subprocess.Popen([sys.executable, "-m", "cornermine", "scan", str(CLIP), "--out", str(out),
                             *ARGS, *map(str, extra)], cwd=REPO, env=cli_env(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 300
    while proc.poll() is None and time.monotonic() < deadline:
        if len(list((out / "scores" / ".parts").glob("*/part-*.parquet"))) >= parts:
            proc.kill()
            break
        time.sleep(0.005)
    proc.wait()
    assert list((out / "scores" / ".parts").glob("*/part-*.parquet")), "killed too late: no part"


@pytest.mark.parametrize("batch,parts", [(1, 2), (2, 1), (2, 3), (16, 1)])
def test_a_scan_killed_at_a_part_resumes_to_the_same_tables(reference, tmp_path, batch, parts):
    out = tmp_path / "out"
    _kill_after_parts(out, parts, "--batch", batch)
    assert not list((out / "scores").glob("*.parquet"))  # the video was not finished
    scan(out, "--batch", batch)
    assert_same_tables(reference, out)


def test_detect_every_counts_from_the_start_of_the_video(tmp_path):
    a = scan(tmp_path / "a", "--detect-every", "3", "--batch", "16")
    b = scan(tmp_path / "b", "--detect-every", "3", "--batch", "2")
    assert_same_tables(a, b)
    (table,) = list((a / "scores").glob("*.parquet"))
    rows = read_video_table(table).to_pylist()
    for r in rows:  # a confidence only on the frames the detector saw: 0, 3, 6, ...
        confident = [o for o in r["objects"] or [] if o["track"] is not None and o["confidence"] is not None]
        assert not confident or r["frame"] % 3 == 0


def test_an_old_out_keeps_its_configuration_until_asked(tmp_path):
    shutil.copytree(OLD, tmp_path / "old")
    videos, out = tmp_path / "old" / "videos", tmp_path / "old" / "out"
    old = ["--segmenter", "none", "--predictor", "last", "--size", "128x64"]
    res = runner.invoke(app, ["scan", str(videos), "--out", str(out), *old])
    assert res.exit_code == 0, res.output
    assert "keeping it: pass --detector yolox-nano to rescan it" in res.output
    end = [r for r in read_runs(out) if r.get("event") == "end"][-1]
    assert end["frames_scanned"] == 0  # nothing rescanned, nothing mixed
    res = runner.invoke(app, ["scan", str(videos), "--out", str(out), *old, "--detector", "yolox-nano",
                              "--quiet"])
    assert res.exit_code == 0, res.output
    end = [r for r in read_runs(out) if r.get("event") == "end"][-1]
    assert end["frames_scanned"] == 40
    tables = sorted((out / "scores").glob("*.parquet"))
    assert len(tables) == 2
    assert {read_meta(t)["config"]["detector"] for t in tables} == {"yolox-nano"}
    assert len({read_meta(t)["config_hash"] for t in tables}) == 1  # one configuration
    # and a re-scan without the flag now keeps the detector: nothing to do
    res = runner.invoke(app, ["scan", str(videos), "--out", str(out), *old])
    assert res.exit_code == 0 and "keeping it" not in res.output
    assert [r for r in read_runs(out) if r.get("event") == "end"][-1]["frames_scanned"] == 0
    assert pq.read_table(out / "corpus.parquet").num_rows == 40
