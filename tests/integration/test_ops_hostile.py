"""Hostile input from a real archive, through the real CLI: names the OS allows, export DESTs
that stay one consistent snapshot, and operations that change nothing when there is nothing
to do. Each test scans small generated videos end to end."""

from __future__ import annotations

import json
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from cornermine.export.manifest import read_manifest
from cornermine.store.index import read_index

from .ops_common import FAST, invoke, make_video, scan_fast

pytestmark = pytest.mark.slow

NOT_UTF8 = os.fsdecode(b"bad\xff\xfename.mp4")
NEWLINE = "two\nlines.mp4"
LONG = "x" * 251 + ".mp4"  # a 255-byte component
ODD = (NOT_UTF8, NEWLINE, LONG)


@pytest.fixture(scope="module")
def scanned(tmp_path_factory):
    """(root, OUT): sub1/a.mp4, sub2/b.mp4 and three odd names in odd/, scanned."""
    base = tmp_path_factory.mktemp("hostile")
    root = base / "root"
    make_video(root / "sub1" / "a.mp4", seed=0)
    make_video(root / "sub2" / "b.mp4", seed=1)
    for seed, name in enumerate(ODD, start=2):
        # written under an ASCII name: OpenCV's writer cannot take the others either
        os.rename(make_video(root / "odd" / f"{seed}.mp4", seed=seed), root / "odd" / name)
    out = base / "out"
    r = scan_fast(root, "--out", out)
    assert "scanned 5 video(s)" in r.output and "failed 0" in r.output
    return root, out


def _status(out: Path) -> dict:
    r = invoke(["status", out, "--json"])
    assert r.exit_code == 0, r.output
    return json.loads(r.stdout)


def test_names_that_are_bytes_are_scanned_indexed_and_exported(scanned, tmp_path):
    root, out = scanned
    odd = {str(root / "odd" / n) for n in ODD}
    assert odd <= set(read_index(out))  # the identity index holds the exact names
    table = pq.read_table(out / "index.parquet").to_pylist()
    assert {os.fsdecode(r["path_bytes"]) for r in table if r["path_bytes"]} == {str(root / "odd" / NOT_UTF8)}
    again = scan_fast(root, "--out", out)
    assert "skipped 5 unchanged" in again.output  # recognised by the index, every one
    assert _status(out)["failed"] == 0
    dest = tmp_path / "ex"
    r = invoke(["export", out, "--dest", dest, "--top", "5", "--per-video-max", "1",
                "--format", "cvat", "--format", "labelstudio", "--json"])
    assert r.exit_code == 0, r.output
    rows = read_manifest(dest)
    assert {Path(r["path"]).name for r in rows} == {"a.mp4", "b.mp4", *ODD}
    assert all((dest / r["clip_path"]).is_file() and r["clip_path"].isascii() for r in rows)
    tasks = json.loads((dest / "labelstudio" / "tasks.json").read_text(encoding="utf-8"))
    assert "odd/bad\\xff\\xfename.mp4" in {t["data"]["source_path"].split("/", 1)[1] for t in tasks}
    for xml in (dest / "cvat").glob("*.xml"):
        ET.parse(xml)  # well-formed, whatever the source's name
    report = invoke(["report", out, "--dest", tmp_path / "rep", "--export", dest])
    assert report.exit_code == 0, report.output
    (tmp_path / "rep" / "index.html").read_text(encoding="utf-8")


def _views(dest: Path) -> dict:
    """The clips each view points at (relative to DEST)."""
    tasks = dest / "labelstudio" / "tasks.json"
    cvat = dest / "cvat"
    return {
        "labelstudio": len(json.loads(tasks.read_text())) if tasks.exists() else None,
        "cvat": sorted(p.stem for p in cvat.glob("*.xml")) if cvat.exists() else None,
        "script": (cvat / "create_tasks.sh").read_text() if (cvat / "create_tasks.sh").exists() else None,
    }


def test_a_smaller_export_without_formats_removes_the_views(scanned, tmp_path):
    _, out = scanned
    dest = tmp_path / "ex"
    first = invoke(["export", out, "--dest", dest, "--top", "4", "--format", "cvat", "--format", "labelstudio"])
    assert first.exit_code == 0, first.output
    assert _views(dest)["labelstudio"] == 4 and len(_views(dest)["cvat"]) == 4
    second = invoke(["export", out, "--dest", dest, "--top", "1"])
    assert second.exit_code == 0, second.output
    assert _views(dest) == {"labelstudio": None, "cvat": None, "script": None}
    assert not (dest / "labelstudio").exists() and not (dest / "cvat").exists()
    assert sorted(p.name for p in (dest / "clips").iterdir()) == [f"{read_manifest(dest)[0]['name']}.mp4"]


def test_another_format_set_rebuilds_one_view_and_removes_the_other(scanned, tmp_path):
    _, out = scanned
    dest = tmp_path / "ex"
    assert invoke(["export", out, "--dest", dest, "--top", "4", "--format", "cvat",
                   "--format", "labelstudio"]).exit_code == 0
    r = invoke(["export", out, "--dest", dest, "--top", "2", "--format", "labelstudio"])
    assert r.exit_code == 0, r.output
    views = _views(dest)
    assert views["labelstudio"] == 2 and views["cvat"] is None and views["script"] is None
    clips = {p.stem for p in (dest / "clips").iterdir()}
    for task in json.loads((dest / "labelstudio" / "tasks.json").read_text()):
        video = task["data"]["video"]
        assert Path(video).stem in clips, video


def test_report_of_another_outs_export_is_one_line(scanned, tmp_path):
    _, out = scanned
    other_root, other = tmp_path / "other", tmp_path / "other_out"
    make_video(other_root / "c.mp4", frames=20, seed=9)
    scan_fast(other_root, "--out", other)
    assert invoke(["export", other, "--dest", tmp_path / "ex", "--top", "1"]).exit_code == 0
    r = invoke(["report", out, "--dest", tmp_path / "rep", "--export", tmp_path / "ex"])
    assert r.exit_code == 2, r.output
    assert "is an export of" in r.output and "Traceback" not in r.output
    assert len(r.output.strip().splitlines()) == 1


def _labels(tmp_path: Path) -> Path:
    # frames 2-5 of one video: the corpus' highest frames (every clip's inverted frame 15) are negative
    p = tmp_path / "labels.csv"
    p.write_text("path,start,end,unit\nsub1/a.mp4,2,5,frames\n")
    return p


def test_evaluate_refuses_clip_under_robust_as_normalize_does(scanned, tmp_path):
    _, out = scanned
    r = invoke(["evaluate", out, "--labels", _labels(tmp_path), "--clip", "50"])
    assert r.exit_code == 2 and "--clip needs --normalize quantile" in r.output
    n = invoke(["normalize", out, "--clip", "50", "--normalize", "robust"])
    assert n.exit_code == 2 and "--clip needs --normalize quantile" in n.output


def test_evaluate_reports_the_k_and_theta_export_would_use(scanned, tmp_path):
    _, out = scanned
    r = invoke(["evaluate", out, "--labels", _labels(tmp_path), "--top", "100000", "--target-far", "0",
                "--json"])
    assert r.exit_code == 0, r.output
    report = json.loads(r.stdout)
    assert report["top"] == 100000 and report["event_top"] < 100000
    assert f"only {report['event_top']} event(s) exist, fewer than --top 100000" in report["notes"]
    theta = report["at_target_far"]["theta"]
    assert theta is None  # theta 1 (the corpus maximum is a negative frame) is no --threshold
    assert any("only theta 1 does, which flags no frame" in n for n in report["notes"])
    text = invoke(["evaluate", out, "--labels", _labels(tmp_path), "--top", "100000"])
    assert "only" in text.output and "fewer than --top 100000" in text.output


def test_a_too_short_clip_is_its_own_outcome_and_reruns_stay_ok(tmp_path):
    root, out = tmp_path / "root", tmp_path / "out"
    make_video(root / "long.mp4", frames=20, seed=0)
    make_video(root / "short.mp4", frames=2, seed=1)  # --history 2: nothing to score
    first = scan_fast(root, "--out", out)
    assert "too short for --history 2" in first.output and "failed 0" in first.output
    again = scan_fast(root, "--out", out)  # exit 0 asserted: not "partial"
    assert "failed 0" in again.output
    status = _status(out)
    assert status["failed"] == 0 and status["too_short"] == 1 and status["pending"] == 0
    end = [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines()][-1]
    assert end["status"] == "ok" and end["videos_too_short"] == 1


def test_migrate_of_a_current_out_changes_nothing(tmp_path):
    root, out = tmp_path / "root", tmp_path / "out"
    make_video(root / "a.mp4", frames=20, seed=0)
    make_video(root / "b.mp4", frames=20, seed=1)
    scan_fast(root, "--out", out)
    side = out / "corpus.parquet" / "_corpus.parquet"  # the corpus' commit record
    index, corpus = (out / "index.parquet").read_bytes(), side.stat().st_mtime_ns
    r = invoke(["migrate", out])
    assert r.exit_code == 0 and "2 already current" in r.output, r.output
    assert (out / "index.parquet").read_bytes() == index
    assert side.stat().st_mtime_ns == corpus
    assert _status(out)["pending"] == 0
    assert "skipped 2 unchanged" in scan_fast(root, "--out", out).output


def test_a_video_held_back_by_min_age_is_named_so(tmp_path):
    root, out = tmp_path / "root", tmp_path / "out"
    make_video(root / "fresh.mp4", frames=20, seed=0)
    r = invoke(["scan", root, "--out", out, *FAST, "--min-age", "3600"])
    assert r.exit_code == 0 and "1 video(s) modified less than --min-age ago" in r.output, r.output
    for args in (["export", out, "--dest", tmp_path / "ex", "--top", "1"],
                 ["evaluate", out, "--labels", _labels(tmp_path)],
                 ["report", out, "--dest", tmp_path / "rep"]):
        said = invoke(args)
        assert "1 held back by --min-age" in said.output and "found no video" not in said.output, said.output


def test_failed_events_are_counted_apart_from_the_events_that_exist(tmp_path):
    root, out = tmp_path / "root", tmp_path / "out"
    make_video(root / "a.mp4", frames=30, seed=0)
    scan_fast(root, "--out", out)
    (root / "a.mp4").unlink()
    r = invoke(["export", out, "--dest", tmp_path / "ex", "--top", "2", "--min-gap", "0.1"])
    assert r.exit_code == 3, r.output
    assert "FAILED" in r.output
    assert "no events selected" not in r.output and "only 0 event(s)" not in r.output
    assert "2 of 2 selected failed" in r.output
