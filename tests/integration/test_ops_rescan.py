"""Archive truth under re-scans: what cornermine wrote is never mined, changed content is
always rescanned, a video's rel_path follows the roots of the latest run, and a rescan
equals a fresh scan. Each test reproduces a case of a hostile archive (or a flaky NAS)."""

from __future__ import annotations

import json
import os
import shutil
import time
from fractions import Fraction

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

import cornermine.scanning.worker
import cornermine.video.identity
from cornermine.store.tables import read_meta

from .ops_common import FAST, assert_same_tables, forbid, invoke, make_video, scan_fast

pytestmark = pytest.mark.slow  # every test here scans video end to end

N = 24


def _meta(out):
    return read_meta(out / "corpus.parquet")


def _overwrite_middle(path, n=2000, seed=7, keep_mtime=True):
    """Overwrite ``n`` bytes in the middle of a file with other bytes, size unchanged,
    and put its mtime back (as a careless tool or a hostile user would)."""
    st = path.stat()
    with open(path, "r+b") as fh:
        fh.seek(st.st_size // 2)
        old = fh.read(n)
        new = bytes((b + 1 + (seed % 250)) % 256 for b in old)
        fh.seek(st.st_size // 2)
        fh.write(new)
    if keep_mtime:
        os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert path.stat().st_size == st.st_size


# --- 1. folders cornermine writes are never mined ---------------------------------------

@pytest.mark.parametrize("top", [2, 12])
def test_a_report_dest_below_the_root_is_never_scanned(tmp_path, top):
    root = tmp_path / "root"
    make_video(root / "a.mp4", N, seed=1)
    make_video(root / "b.mp4", N, seed=2)
    out = root / "out"
    scan_fast(root, "--out", out)
    r = invoke(["report", out, "--dest", root / "rep", "--top", top])
    assert r.exit_code == 0, r.output
    assert len(list((root / "rep/thumbs").glob("*.jpg"))) >= 2
    r = scan_fast(root, "--out", out)
    assert "scanned 0 video(s), skipped 2 unchanged, failed 0" in r.stdout
    fresh = tmp_path / "fresh"
    scan_fast(root / "a.mp4", root / "b.mp4", "--out", fresh)
    assert _meta(out)["n_videos"] == 2
    assert_same_tables(fresh, out)


def test_tables_an_older_version_mined_from_a_report_are_removed(tmp_path):
    root = tmp_path / "root"
    names = ["a.mp4", "b.mp4", "c.mp4", "d.mp4"]
    for k, name in enumerate(names):
        make_video(root / name, N, seed=k + 1)
    out = root / "out"
    scan_fast(root, "--out", out)
    rep = root / "rep"
    assert invoke(["report", out, "--dest", rep, "--top", 12]).exit_code == 0
    # As cornermine 0.2 left it: no marker, and its own export one folder down (an export
    # DEST of its own, rep/clips/ then), so nothing marked rep and its stills were scanned.
    (rep / "export").mkdir()
    moves = [(rep / ".cornermine", rep / ".cornermine.away"),
             (rep / "index.html", rep / "index.html.away"),
             (rep / "manifest.parquet", rep / "export" / "manifest.parquet"),
             (rep / "clips", rep / "export" / "clips")]
    for a, b in moves:
        a.rename(b)
    scan_fast(root, "--out", out)
    assert _meta(out)["n_videos"] == 5
    for a, b in moves:
        b.rename(a)
    r = scan_fast(root, "--out", out)
    assert "removed 1 table(s) of files inside folders cornermine wrote" in r.stderr
    fresh = tmp_path / "fresh"
    scan_fast(*[root / n for n in names], "--out", fresh)
    assert_same_tables(fresh, out)


def test_segment_marks_its_dest_and_refuses_an_out(tmp_path):
    root = tmp_path / "root"
    video = make_video(root / "a.mp4", N, seed=1)
    out = tmp_path / "out"
    scan_fast(root, "--out", out)
    dest = root / "seg"
    r = invoke(["segment", video, "--dest", dest, "--frames", "0,3", "--seg-size", "256x128"])
    assert r.exit_code == 0, r.output
    assert len(list(dest.glob("*.png"))) == 4 and (dest / ".cornermine").exists()
    r = scan_fast(root, "--out", out)
    assert "scanned 0 video(s), skipped 1 unchanged, failed 0" in r.stdout
    assert _meta(out)["n_videos"] == 1
    (dest / ".cornermine").unlink()  # a copy, or a version that wrote none: its layout tells
    r = scan_fast(root, "--out", out)
    assert "scanned 0 video(s), skipped 1 unchanged, failed 0" in r.stdout
    assert _meta(out)["n_videos"] == 1
    for bad in (out, out / "scores", out / "scores/sub"):
        r = invoke(["segment", video, "--dest", bad, "--frames", "0", "--seg-size", "256x128"])
        assert r.exit_code == 2, r.output
        assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.output
    assert not list((out / "scores").glob("*.png")) and not (out / "scores/sub").exists()
    assert not list(out.glob("*.png"))


def test_evaluate_plots_below_the_root_are_never_scanned(tmp_path):
    root = tmp_path / "root"
    make_video(root / "a.mp4", N, seed=1)
    make_video(root / "b.mp4", N, seed=2)
    out = tmp_path / "out"
    scan_fast(root, "--out", out)
    labels = tmp_path / "labels.csv"
    labels.write_text("path,start,end,unit\na.mp4,10,14,frames\n")
    r = invoke(["evaluate", out, "--labels", labels, "--plot", root / "plots"])
    assert r.exit_code == 0, r.output
    assert len(list((root / "plots").glob("*.png"))) >= 2
    assert "scanned 0 video(s), skipped 2 unchanged, failed 0" in scan_fast(root, "--out", out).stdout
    assert _meta(out)["n_videos"] == 2


# --- 2. changed content is always rescanned ---------------------------------------------

def test_an_edit_whose_mtime_was_put_back_is_rescanned(tmp_path):
    vids = tmp_path / "vids"
    a = make_video(vids / "a.mp4", N, seed=1)
    make_video(vids / "b.mp4", N, seed=2)
    out = tmp_path / "out"
    scan_fast(vids, "--out", out)
    _overwrite_middle(a)
    r = scan_fast(vids, "--out", out)
    assert "scanned 1 video(s), skipped 1 unchanged" in r.stdout
    fresh = tmp_path / "fresh"
    scan_fast(vids, "--out", fresh)
    assert_same_tables(fresh, out)
    # A modified copy moved over the file, its mtime set to the old one's: a new inode.
    copy = tmp_path / "a-edited.mp4"
    shutil.copy(a, copy)
    _overwrite_middle(copy, seed=11)
    st = a.stat()
    os.utime(copy, ns=(st.st_atime_ns, st.st_mtime_ns))
    os.replace(copy, a)
    assert "scanned 1 video(s), skipped 1 unchanged" in scan_fast(vids, "--out", out).stdout
    assert invoke(["export", out, "--top", 2, "--dest", tmp_path / "dest"]).exit_code == 0


def test_a_source_export_finds_changed_is_rescanned_by_the_next_scan(tmp_path, monkeypatch):
    """On a filesystem whose stats do not change on an edit (no ctime, no inode: some
    FUSE and SMB mounts), the scan cannot see the edit; the export does, and says so to
    the next scan instead of leaving the archive stuck."""
    real = getattr(cornermine.video.identity, "_stat_of", None)
    monkeypatch.setattr(cornermine.video.identity, "_stat_of",
                        lambda st: real(st)._replace(ctime_ns=0, ino=0), raising=False)
    vids = tmp_path / "vids"
    a = make_video(vids / "a.mp4", N, seed=1)
    out, dest = tmp_path / "out", tmp_path / "dest"
    scan_fast(vids, "--out", out)
    _overwrite_middle(a)
    assert "skipped 1 unchanged" in scan_fast(vids, "--out", out).stdout  # stats alone: unseen
    r = invoke(["export", out, "--top", 2, "--dest", dest])
    assert r.exit_code == 3 and "changed since it was scanned" in r.output, r.output
    assert "next `cornermine scan` rescans it" in r.output
    st = json.loads(invoke(["status", out, "--json"]).stdout)
    assert st["pending"] == 1 and st["pending_videos"] == [str(a)]
    assert "scanned 1 video(s)" in scan_fast(vids, "--out", out).stdout
    assert not (out / ".recheck").exists()
    assert invoke(["export", out, "--top", 2, "--dest", dest]).exit_code == 0
    assert "skipped 1 unchanged" in scan_fast(vids, "--out", out).stdout
    fresh = tmp_path / "fresh"
    scan_fast(vids, "--out", fresh)
    assert_same_tables(fresh, out)


def _big_video(path):
    """A video larger than 2 MiB (noise compresses badly), so that its middle lies outside
    the first and last MiB that identify it."""
    rng = np.random.default_rng(3)
    frames = [rng.integers(0, 255, (384, 640, 3), dtype=np.uint8) for _ in range(40)]
    from ..conftest import write_video

    write_video(path, frames)
    assert path.stat().st_size > 2.5 * 2**20, path.stat().st_size
    return path


def test_verify_full_sees_an_edit_in_the_middle_of_a_large_file(tmp_path):
    vids = tmp_path / "vids"
    big = _big_video(vids / "big.mp4")
    out = tmp_path / "out"
    scan_fast(vids, "--out", out)
    before = pq.read_table(next((out / "scores").glob("*.parquet"))).to_pandas()
    _overwrite_middle(big, keep_mtime=False)  # an edit in place, 1 MiB from either end
    # The documented limit: head, tail and size are those of the scanned file.
    assert "skipped 1 unchanged" in scan_fast(vids, "--out", out).stdout
    r = scan_fast(vids, "--out", out, "--verify", "full")
    assert "scanned 1 video(s)" in r.stdout
    after = pq.read_table(next((out / "scores").glob("*.parquet"))).to_pandas()
    assert not np.allclose(before["eps_prime"].fillna(0), after["eps_prime"].fillna(0))
    assert "skipped 1 unchanged" in scan_fast(vids, "--out", out, "--verify", "full").stdout
    assert "skipped 1 unchanged" in scan_fast(vids, "--out", out).stdout
    fresh = tmp_path / "fresh"
    scan_fast(vids, "--out", fresh)
    assert_same_tables(fresh, out)
    r = invoke(["scan", vids, "--out", out, *FAST, "--verify", "sometimes"])
    assert r.exit_code == 2 and "--verify must be quick or full" in r.stderr, r.output


# --- 3. rel_path follows the roots of the latest run ------------------------------------

def _camera_archive(tmp_path):
    data = tmp_path / "data"
    make_video(data / "cam1/a.mp4", N, seed=1)
    make_video(data / "cam1/b.mp4", N, seed=2)
    make_video(data / "cam2/c.mp4", N, seed=3)
    return data


def test_rel_path_follows_the_roots_of_the_latest_run(tmp_path, monkeypatch):
    data = _camera_archive(tmp_path)
    out = tmp_path / "out"
    scan_fast(data / "cam1", "--out", out)
    with monkeypatch.context() as m:
        r = scan_fast(data, "--out", out)
        assert "scanned 1 video(s), skipped 2 unchanged" in r.stdout
        forbid(m, cornermine.scanning.worker, "process_video")
        assert "scanned 0 video(s)" in scan_fast(data, "--out", out).stdout
    for spec, groups in (("depth:1", {"data"}), ("regex:^data/(cam\\d)/", {"cam1", "cam2"})):
        r = invoke(["normalize", out, "--group-by", spec])
        assert r.exit_code == 0, r.output
        assert {g["group"] for g in _meta(out)["groups"]} == groups
    fresh = tmp_path / "fresh"
    scan_fast(data, "--out", fresh)
    assert invoke(["normalize", fresh, "--group-by", "regex:^data/(cam\\d)/"]).exit_code == 0
    assert_same_tables(fresh, out)
    assert ({v["rel_path"] for v in _meta(out)["videos"]}
            == {"data/cam1/a.mp4", "data/cam1/b.mp4", "data/cam2/c.mp4"})


def test_a_video_below_two_roots_of_one_run_takes_the_longest(tmp_path):
    data = _camera_archive(tmp_path)
    out = tmp_path / "out"
    scan_fast(data, data / "cam1", "--out", out)
    assert sorted(v["rel_path"] for v in _meta(out)["videos"]) == [
        "cam1/a.mp4", "cam1/b.mp4", "data/cam2/c.mp4"]
    scan_fast(data, "--out", out)
    fresh = tmp_path / "fresh"
    scan_fast(data, "--out", fresh)
    assert_same_tables(fresh, out)


def test_same_named_folders_below_two_roots_stay_apart(tmp_path):
    x, y = tmp_path / "x/data", tmp_path / "y/data"
    make_video(x / "cam/a.mp4", N, seed=1)
    make_video(y / "cam/a.mp4", N, seed=2)
    out = tmp_path / "out"
    scan_fast(x, y, "--out", out, "--group-by", "folder")
    meta = _meta(out)
    assert sorted(v["rel_path"] for v in meta["videos"]) == ["x/data/cam/a.mp4", "y/data/cam/a.mp4"]
    assert sorted(g["group"] for g in meta["groups"]) == ["x/data/cam", "y/data/cam"]
    labels = tmp_path / "labels.csv"
    labels.write_text("path,start,end,unit\nx/data/cam/a.mp4,10,14,frames\n")
    r = invoke(["evaluate", out, "--labels", labels])
    assert r.exit_code == 0, r.output
    # Two runs, one root each: the rel_paths read the same, the groups still do not merge.
    out2 = tmp_path / "out2"
    scan_fast(x, "--out", out2)
    scan_fast(y, "--out", out2, "--group-by", "folder")
    groups = _meta(out2)["groups"]
    assert len(groups) == 2 and all(g["n_videos"] == 1 for g in groups)


# --- prune, error rows, min-age, frame times --------------------------------------------

def test_prune_keeps_tables_below_an_empty_subfolder(tmp_path):
    root = tmp_path / "root"
    make_video(root / "share/cam/a.mp4", N, seed=1)
    make_video(root / "local/b.mp4", N, seed=2)
    out = tmp_path / "out"
    scan_fast(root, "--out", out)
    shutil.rmtree(root / "share/cam")  # the share below the root is not mounted: empty
    r = scan_fast(root, "--out", out, "--prune")
    assert "pruned" not in r.stdout and "kept 1 table(s)" in r.stderr, r.output
    assert _meta(out)["n_videos"] == 2
    (root / "share").rmdir()  # the folder itself is gone: the video is gone
    assert "pruned 1 table(s)" in scan_fast(root, "--out", out, "--prune").stdout
    assert _meta(out)["n_videos"] == 1


def test_a_folder_that_can_be_listed_again_loses_its_error_row(tmp_path, monkeypatch):
    vids = tmp_path / "vids"
    make_video(vids / "a.mp4", N, seed=1)
    make_video(vids / "locked/b.mp4", N, seed=2)
    out = tmp_path / "out"
    real_scandir = os.scandir

    def scandir(path="."):
        if isinstance(path, (str, os.PathLike)) and os.fspath(path).endswith("locked"):
            raise PermissionError(13, "Permission denied", os.fspath(path))
        return real_scandir(path)

    with monkeypatch.context() as m:
        m.setattr(os, "scandir", scandir)
        scan_fast(vids, "--out", out, code=(3,))
    assert json.loads(invoke(["status", out, "--json"]).stdout)["failed"] == 1
    r = scan_fast(vids, "--out", out)
    assert "scanned 1 video(s), skipped 1 unchanged, failed 0" in r.stdout
    assert pq.read_table(out / "errors.parquet").num_rows == 0
    st = json.loads(invoke(["status", out, "--json"]).stdout)
    assert st["failed"] == 0 and st["pending"] == 0


def test_a_file_dated_2099_is_not_pending_for_ever(tmp_path, monkeypatch):
    vids = tmp_path / "vids"
    v = make_video(vids / "a.mp4", N, seed=1)
    future = time.mktime((2099, 1, 1, 0, 0, 0, 0, 0, 0))
    os.utime(v, (future, future))
    out = tmp_path / "out"
    r = scan_fast(vids, "--out", out, "--min-age", "300")
    assert "1 video(s) modified less than --min-age ago" in r.stdout  # just written (ctime)
    assert "modification time in the future" in r.stderr
    later = time.time() + 400
    monkeypatch.setattr(time, "time", lambda: later)
    r = scan_fast(vids, "--out", out, "--min-age", "300")
    assert "scanned 1 video(s)" in r.stdout and "modification time in the future" in r.stderr


def _vfr_video(path):
    """An H.264 MP4 whose first 20 frames last 40 ms and the next 20 80 ms (container
    timestamps in ms), as a phone that lowers its rate in the dark records."""
    import av

    rng = np.random.default_rng(0)
    base = rng.integers(0, 255, (96, 160 + 3 * 40, 3), dtype=np.uint8)
    path.parent.mkdir(parents=True, exist_ok=True)
    stamps, t = [], 0
    with av.open(str(path), "w") as c:
        s = c.add_stream("libx264" if "libx264" in av.codecs_available else "mpeg4", rate=25)
        s.width, s.height, s.pix_fmt = 160, 96, "yuv420p"
        s.time_base = s.codec_context.time_base = Fraction(1, 1000)
        for i in range(40):
            f = av.VideoFrame.from_ndarray(np.ascontiguousarray(base[:, 3 * i:3 * i + 160]), format="rgb24")
            f.pts, f.time_base = t, Fraction(1, 1000)
            stamps.append(t / 1000)
            for p in s.encode(f):
                c.mux(p)
            t += 40 if i < 20 else 80
        for p in s.encode(None):
            c.mux(p)
    return stamps


def test_a_variable_frame_rate_video_keeps_its_container_times(tmp_path):
    vids = tmp_path / "vids"
    stamps = _vfr_video(vids / "phone.mp4")
    out = tmp_path / "out"
    r = scan_fast(vids, "--out", out)
    assert "variable frame rate" in r.stderr
    table = pq.read_table(next((out / "scores").glob("*.parquet")), columns=["frame", "time_s"]).to_pandas()
    assert table["frame"].tolist() == list(range(40))
    assert np.allclose(table["time_s"], stamps, atol=1e-6)
    corpus = pd.read_parquet(out / "corpus.parquet", columns=["time_s"])
    assert np.allclose(corpus["time_s"], stamps, atol=1e-6)
    # A constant-rate video keeps exact multiples of 1 / fps.
    make_video(vids / "cfr.mp4", N, seed=1)
    scan_fast(vids, "--out", out)
    cfr = [p for p in (out / "scores").glob("*.parquet") if read_meta(p)["rel_path"].endswith("cfr.mp4")]
    t = pq.read_table(cfr[0], columns=["frame", "time_s"]).to_pandas()
    assert (t["time_s"] == t["frame"] / 25.0).all()
