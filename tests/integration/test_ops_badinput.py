"""Bad input never stops the archive: broken files made here are recorded in
OUT/errors.parquet with their stage and reason, the others are scanned, the
exit code says so; bad flags are refused up front; a full disk is reported."""

from __future__ import annotations

import os
import shutil

import pyarrow.parquet as pq
import pytest

from cornermine.corpus.read import read_corpus

from .ops_common import (
    FAST,
    assert_same_tables,
    invoke,
    make_video,
    mount_tmpfs,
    stray_files,
    tables,
    unmount,
)

ARGS = ["--segmenter", "none", "--predictor", "last", "--size", "128x64", "--history", "8"]


def faststart_mp4(path, frames=60):
    """An mp4 with its index (moov) in front, as recorders with faststart write it."""
    av = pytest.importorskip("av")
    import numpy as np

    rng = np.random.default_rng(1)
    with av.open(str(path), "w", options={"movflags": "faststart"}) as c:
        s = c.add_stream("mpeg4", rate=25)
        s.width, s.height, s.pix_fmt = 160, 96, "yuv420p"
        for _ in range(frames):
            img = rng.integers(0, 255, (96, 160, 3), dtype=np.uint8)
            for pk in s.encode(av.VideoFrame.from_ndarray(img, format="rgb24")):
                c.mux(pk)
        for pk in s.encode():
            c.mux(pk)
    return path


def cut(src, dst, fraction=0.5):
    data = src.read_bytes()
    dst.write_bytes(data[: int(len(data) * fraction)])
    return dst


@pytest.fixture
def broken(tmp_path):
    d = tmp_path / "vids"
    good = make_video(d / "good.mp4", 30)
    (d / "empty.mp4").write_bytes(b"")
    (d / "notes.mp4").write_text("this is a text file, not a video\n")
    (d / "noise.mkv").write_bytes(os.urandom(20000))
    cut(good, d / "no_index.mp4")  # the moov atom at the end is lost: cannot open
    cut(faststart_mp4(tmp_path / "fs.mp4"), d / "cut_faststart.mp4")  # opens, stops early
    cut(make_video(tmp_path / "m.avi", 40, fourcc="MJPG"), d / "cut.avi")
    make_video(d / "short.mp4", 6)  # not more than --history 8 frames
    os.symlink(tmp_path / "gone.mp4", d / "dangling.mp4")
    os.mkfifo(d / "pipe.mp4")  # opening it would block for ever
    return d


EXPECTED = {  # file -> (stage, words in the reason)
    "empty.mp4": ("open", "empty (0 bytes)"),
    "notes.mp4": ("open", "not a readable video"),
    "noise.mkv": ("open", "not a readable video"),
    "no_index.mp4": ("open", "not a readable video"),
    "cut_faststart.mp4": ("decode", "truncated or corrupt"),
    "cut.avi": ("decode", "truncated or corrupt"),
    "short.mp4": ("too_short", "too short for --history 8"),  # recorded, but not a failure
    "dangling.mp4": ("discover", "broken symbolic link"),
    "pipe.mp4": ("discover", "not a regular file (a FIFO)"),
}


@pytest.mark.slow
def test_every_broken_file_is_recorded_and_the_rest_is_scanned(broken, tmp_path):
    out = tmp_path / "out"
    r = invoke(["scan", broken, "--out", out, *ARGS])
    assert r.exit_code == 3, r.output
    assert f"{len(EXPECTED) - 1} video(s) failed" in r.stdout and "short.mp4 is too short" in r.stdout
    err = pq.read_table(out / "errors.parquet").to_pandas()
    got = {os.path.basename(p): (s, why) for p, s, why in zip(err.path, err.stage, err.reason)}
    assert set(got) == set(EXPECTED)
    for name, (stage, words) in EXPECTED.items():
        assert got[name][0] == stage, (name, got[name])
        assert words in got[name][1], (name, got[name])
    corpus = read_corpus(out)
    assert set(corpus.path.map(os.path.basename)) == {"good.mp4"}
    assert len(corpus) == 30
    assert stray_files(out) == []


@pytest.mark.slow
def test_a_video_failing_halfway_keeps_no_rows(tmp_path):
    vids = tmp_path / "vids"
    make_video(vids / "other.mp4", 30)
    full = faststart_mp4(vids / "drive.mp4")
    out = tmp_path / "out"
    args = ["scan", vids, "--out", out, *ARGS, "--checkpoint-frames", "4", "--batch", "4"]
    assert invoke(args).exit_code == 0
    corpus = read_corpus(out)
    assert (corpus.path == str(full)).sum() == 60
    cut(full, tmp_path / "c.mp4")
    shutil.move(tmp_path / "c.mp4", full)  # the video changes into a truncated file
    r = invoke(args)
    assert r.exit_code == 3 and "truncated" in r.stdout
    corpus = read_corpus(out)
    assert (corpus.path == str(full)).sum() == 0  # neither its new partial rows nor stale ones
    assert len(list((out / "scores").glob("*.parquet"))) == 1
    assert stray_files(out) == []  # its committed parts were removed too


@pytest.mark.slow
@pytest.mark.skipif(os.geteuid() == 0, reason="root reads files whatever their mode; the "
                    "unreadable case is covered by the FIFO and dangling-link cases")
def test_an_unreadable_file_is_recorded(tmp_path):
    vids = tmp_path / "vids"
    make_video(vids / "good.mp4", 20)
    locked = make_video(vids / "locked.mp4", 20)
    locked.chmod(0)
    r = invoke(["scan", vids, "--out", tmp_path / "out", *ARGS])
    assert r.exit_code == 3
    assert "locked.mp4 (open): cannot read" in r.stdout


@pytest.mark.parametrize("flag,value,words", [
    ("--size", "abc", "WIDTHxHEIGHT"),
    ("--size", "4x4", "out of range"),
    ("--batch", "0", "--batch must lie in 1..4096"),
    ("--batch", "many", "--batch must be an integer, got 'many'"),
    ("--history", "0", "--history must lie in 1..256"),
    ("--patch", "0", "--patch must be at least 1 pixel"),
    ("--patch", "100", "--patch must lie in 1..64 for size 128x64"),
    ("--fps", "-2", "--fps must lie in (0, 1000]"),
    ("--blur", "300", "--blur must lie in 0..255"),
    ("--executor", "spark", "--executor must be one of local, ray"),
    ("--checkpoint-frames", "0", "--checkpoint-frames must lie in 1.."),
    ("--wait-timeout", "soon", "--wait-timeout must be a number"),
])
def test_bad_values_are_refused_up_front_in_one_line(tmp_path, flag, value, words):
    make_video(tmp_path / "v.mp4", 12)
    out = tmp_path / "out"
    r = invoke(["scan", tmp_path / "v.mp4", "--out", out, *FAST, flag, value])
    assert r.exit_code == 2, r.output
    msg = r.stderr.strip()
    assert "\n" not in msg and msg.startswith("cornermine: error: ") and words in msg, msg
    assert not (out / "scores").exists()


def test_bad_paths_are_refused_up_front(tmp_path):
    make_video(tmp_path / "v.mp4", 12)
    (tmp_path / "afile").write_text("x")
    r = invoke(["scan", tmp_path / "missing", "--out", tmp_path / "out", *FAST])
    assert r.exit_code == 2 and "no such file or folder" in r.stderr
    r = invoke(["scan", tmp_path / "v.mp4", "--out", tmp_path / "afile", *FAST])
    assert r.exit_code == 2 and "exists and is not a folder" in r.stderr
    r = invoke(["scan", tmp_path / "v.mp4", *FAST])
    assert r.exit_code == 2 and "no output folder" in r.stderr


@pytest.fixture
def small_disk(tmp_path):
    """A 1 MiB tmpfs, so that the disk really fills up (needs root and mount)."""
    mnt = mount_tmpfs(tmp_path / "disk", "1m")
    yield mnt
    unmount(mnt)


def _fill(disk, leave: int) -> None:
    """Fill ``disk`` to the last page, then free ``leave`` bytes again."""
    fd = os.open(disk / "filler", os.O_WRONLY | os.O_CREAT)
    size = 0
    try:
        while True:
            size += os.write(fd, b"\0" * 4096)
    except OSError:
        pass
    finally:
        os.close(fd)
    os.truncate(disk / "filler", max(0, size - leave))


@pytest.mark.slow
@pytest.mark.parametrize("leave", [0, 16384])
def test_a_full_disk_is_reported_and_damages_nothing(tmp_path, small_disk, leave):
    vids = tmp_path / "vids"
    make_video(vids / "a.mp4", 30, seed=1)
    out, ref = small_disk / "out", tmp_path / "ref"
    args = [*ARGS, "--checkpoint-frames", "8", "--batch", "4"]
    assert invoke(["scan", vids, "--out", out, *args]).exit_code == 0
    before = tables(out)
    for k in (2, 3):
        make_video(vids / f"v{k}.mp4", 120, seed=k, size=(320, 192))
    _fill(small_disk, leave)
    r = invoke(["scan", vids, "--out", out, *args])
    assert r.exit_code == 6, r.output
    msg = r.stderr.strip().splitlines()[-1]
    assert msg.startswith("cornermine: error: no space left on device"), msg
    after = tables(out)
    for name, df in before.items():  # everything written before is intact
        assert after[name].equals(df), name
    assert not [p for p in out.rglob("*") if ".tmp-" in p.name]
    (small_disk / "filler").unlink()
    assert invoke(["scan", vids, "--out", out, *args]).exit_code == 0
    assert invoke(["scan", vids, "--out", ref, *args]).exit_code == 0
    assert_same_tables(ref, out)
