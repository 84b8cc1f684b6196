"""Incremental runs: unchanged videos are skipped without hashing or model work,
new and changed ones are scanned, vanished ones dropped only with --prune."""

from __future__ import annotations

import os

import pyarrow.parquet as pq
import pytest

import cornermine.scanning.plan
import cornermine.scanning.worker
from cornermine.corpus.read import read_corpus
from cornermine.store.tables import read_meta

from .ops_common import FAST, forbid, invoke, make_video, tables

pytestmark = pytest.mark.slow  # every test here scans video end to end

N = 24
UNCHANGED = "on an unchanged archive"  # what forbidden work must not run on


@pytest.fixture
def archive(tmp_path):
    vids = tmp_path / "vids"
    for k in range(3):
        make_video(vids / f"drive{k}.mp4", N, seed=k)
    return vids


def _scan(vids, out, *extra):
    r = invoke(["scan", vids, "--out", out, *FAST, *extra])
    assert r.exit_code in (0, 3), r.output
    return r


def _mtimes(out):
    return {p.name: p.stat().st_mtime_ns for p in out.rglob("*.parquet")}


def test_unchanged_rerun_does_no_work_and_rewrites_nothing(archive, tmp_path, monkeypatch):
    out = tmp_path / "out"
    r = _scan(archive, out)
    assert "scanned 3 video(s)" in r.stdout
    before = _mtimes(out)
    forbid(monkeypatch, cornermine.scanning.worker, "process_video", UNCHANGED)  # no model work
    forbid(monkeypatch, cornermine.scanning.plan, "file_fingerprint", UNCHANGED)  # no hashing either
    r = _scan(archive, out)
    assert "scanned 0 video(s), skipped 3 unchanged, failed 0" in r.stdout
    assert _mtimes(out) == before  # tables, corpus and index untouched


def test_touch_is_not_a_change_but_new_content_is(archive, tmp_path):
    out = tmp_path / "out"
    _scan(archive, out)
    first = tables(out)
    st = os.stat(archive / "drive0.mp4")
    os.utime(archive / "drive0.mp4", ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    r = _scan(archive, out)
    assert "scanned 0 video(s), skipped 3 unchanged" in r.stdout
    make_video(archive / "drive1.mp4", N, seed=99)  # same name, other content
    r = _scan(archive, out)
    assert "scanned 1 video(s), skipped 2 unchanged" in r.stdout
    second = tables(out)
    # New content is a new video: the old table is replaced, the other two are untouched.
    gone, added = sorted(first.keys() - second.keys()), sorted(second.keys() - first.keys())
    assert len(gone) == len(added) == 1 and gone[0].startswith("scores/")
    assert all(first[k].equals(second[k]) for k in first.keys() & second.keys()
               if k.startswith("scores/"))
    assert first[gone[0]]["path"].iloc[0] == second[added[0]]["path"].iloc[0]
    assert read_meta(out / added[0])["rel_path"].endswith("drive1.mp4")
    corpus = second["corpus.parquet"]
    assert corpus["eps"].max() == pytest.approx(1.0)  # re-normalised over the new extremes


def test_new_videos_are_scanned_vanished_ones_kept_until_prune(archive, tmp_path):
    out = tmp_path / "out"
    _scan(archive, out)
    make_video(archive / "drive3.mp4", N, seed=3)
    r = _scan(archive, out)
    assert "scanned 1 video(s), skipped 3 unchanged" in r.stdout
    (archive / "drive0.mp4").unlink()
    r = _scan(archive, out)
    assert "skipped 3 unchanged" in r.stdout
    corpus = read_corpus(out, columns=["path"])
    assert corpus["path"].str.endswith("drive0.mp4").any()  # kept without --prune
    r = _scan(archive, out, "--prune")
    assert "pruned 1 table(s)" in r.stdout
    corpus = read_corpus(out, columns=["path"])
    assert not corpus["path"].str.endswith("drive0.mp4").any()
    assert len(list((out / "scores").glob("*.parquet"))) == 3
    assert len(pq.read_table(out / "index.parquet")) == 3


@pytest.mark.parametrize("damage", ["delete", "garbage"])
def test_losing_the_index_costs_time_not_results(archive, tmp_path, damage, monkeypatch):
    out = tmp_path / "out"
    _scan(archive, out)
    first = tables(out)
    if damage == "delete":
        (out / "index.parquet").unlink()
    else:
        (out / "index.parquet").write_bytes(b"not parquet at all")
    forbid(monkeypatch, cornermine.scanning.worker, "process_video", UNCHANGED)
    r = _scan(archive, out)
    assert "scanned 0 video(s), skipped 3 unchanged" in r.stdout
    assert len(pq.read_table(out / "index.parquet")) == 3  # rebuilt from the footers
    assert tables(out).keys() == first.keys()


def test_a_scoring_change_rescans_everything(archive, tmp_path):
    out = tmp_path / "out"
    _scan(archive, out)
    r = _scan(archive, out, "--blur", "0")
    assert "scanned 3 video(s), skipped 0 unchanged" in r.stdout
    r = _scan(archive, out, "--blur", "0", "--batch", "7")  # batch does not change scores
    assert "scanned 0 video(s), skipped 3 unchanged" in r.stdout


def test_unchanged_failures_are_not_retried_until_fixed(archive, tmp_path):
    out = tmp_path / "out"
    bad = archive / "broken.mp4"
    bad.write_bytes(b"\x00\x00\x00\x18ftypmp42" + os.urandom(4000))
    r = _scan(archive, out)
    assert r.exit_code == 3 and "failed 1" in r.stdout
    r = invoke(["-v", "scan", archive, "--out", out, *FAST])
    assert r.exit_code == 3 and "scanned 0 video(s), skipped 3 unchanged, failed 1" in r.stdout
    assert "video failed" not in r.stderr  # not even opened again
    r = invoke(["-v", "scan", archive, "--out", out, *FAST, "--retry-failed"])
    assert r.exit_code == 3 and "video failed: " + str(bad) in r.stderr
    make_video(bad, N, seed=7)  # repaired: now it is scanned and leaves errors.parquet
    r = _scan(archive, out)
    assert r.exit_code == 0 and "scanned 1 video(s), skipped 3 unchanged, failed 0" in r.stdout
    assert pq.read_table(out / "errors.parquet").num_rows == 0
