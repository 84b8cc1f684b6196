"""Crash safety: ``kill -9`` of a real scan at several moments, then the same
command, gives exactly the tables of an uninterrupted run."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time

import pyarrow.parquet as pq
import pytest

from cornermine.corpus.read import read_corpus

from .ops_common import (
    FAST,
    REPO,
    assert_same_tables,
    bright_segmenter,
    cli_env,
    make_video,
    road_users_video,
    stray_files,
)

pytestmark = pytest.mark.slow  # every test here scans video end to end

# Parts of 8 frames: a 60-frame video is committed in 8 steps, so kills land mid-video.
ARGS = [*FAST, "--checkpoint-frames", "8", "--batch", "4", "--quiet"]


def _archive(tmp_path):
    vids = tmp_path / "vids"
    for k in range(3):
        make_video(vids / f"drive{k}.mp4", 60, seed=k)
    (vids / "notes.mp4").write_text("not a video\n")  # errors.parquet takes part too
    return vids


def _start(vids, out):
    return subprocess.Popen([sys.executable, "-m", "cornermine", "-v", "scan", str(vids),
                             "--out", str(out), *ARGS], cwd=REPO, env=cli_env(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def _parts(out):
    return list((out / "scores" / ".parts").glob("*/part-*.parquet"))


def _tables(out):
    return list((out / "scores").glob("*.parquet"))


def _kill_when(proc, trigger, timeout=120.0) -> bool:
    """SIGKILL ``proc`` once ``trigger()`` holds; True if it was still running then."""
    deadline = time.monotonic() + timeout
    while proc.poll() is None and not trigger() and time.monotonic() < deadline:
        time.sleep(0.002)
    alive = proc.poll() is None
    if alive:
        os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    return alive


def _check_readable(out):
    """No final-named Parquet file may ever be torn."""
    for p in out.rglob("*.parquet"):
        if ".tmp-" not in p.name:
            pq.read_table(p)


def test_kill_9_at_many_points_then_rerun_equals_uninterrupted_run(tmp_path):
    vids = _archive(tmp_path)
    ref, out = tmp_path / "ref", tmp_path / "out"
    t0 = time.monotonic()
    done = subprocess.run([sys.executable, "-m", "cornermine", "scan", str(vids), "--out",
                           str(ref), *ARGS], cwd=REPO, env=cli_env(), capture_output=True,
                          text=True, timeout=300)
    full = time.monotonic() - t0
    assert done.returncode == 3, done.stderr  # notes.mp4 fails; the rest is scanned
    rnd = random.Random(6)
    start = time.monotonic()

    def after(seconds):
        return lambda: time.monotonic() - start > seconds

    triggers = [
        lambda: len(_parts(out)) >= 2,                     # mid-way through the first video
        lambda: len(_parts(out)) >= 1 and rnd.random() < 0.02,  # a random moment of a video
        lambda: len(_tables(out)) >= 1,                    # just after a video was committed
        lambda: len(_tables(out)) >= 3,                    # while errors/index/corpus are written
    ]
    interrupted, resumed = 0, 0
    for trigger in triggers + [after(rnd.uniform(0.5, full)) for _ in range(2)]:
        proc = _start(vids, out)
        start = time.monotonic()
        interrupted += _kill_when(proc, trigger)
        resumed += "resuming" in proc.stderr.read()
        _check_readable(out)
    assert interrupted >= 3, "the kills came too late to interrupt anything"
    final = subprocess.run([sys.executable, "-m", "cornermine", "-v", "scan", str(vids),
                            "--out", str(out), *ARGS], cwd=REPO, env=cli_env(),
                           capture_output=True, text=True, timeout=300)
    assert final.returncode == 3, final.stderr
    resumed += "resuming" in final.stderr
    assert resumed >= 1, "no run resumed a video from its committed parts"
    assert_same_tables(ref, out)
    assert stray_files(out) == []


def test_a_resumed_scan_rebuilds_the_cues_even_with_one_frame_chunks(tmp_path):
    """--batch 1: the tracker remembers 3 frames, more than one chunk, and the resume replays
    as many committed chunks as it needs (the object and semantic columns come out equal)."""
    vids = tmp_path / "vids"
    road_users_video(vids / "drive.mp4", 48)
    model = bright_segmenter(tmp_path / "bright.pt")
    args = [*FAST, "--segmenter", f"torchscript:{model}", "--seg-size", "128x64",
            "--checkpoint-frames", "4", "--batch", "1", "--quiet"]

    def command(out):
        return [sys.executable, "-m", "cornermine", "-v", "scan", str(vids), "--out", str(out), *args]

    ref, out = tmp_path / "ref", tmp_path / "out"
    done = subprocess.run(command(ref), cwd=REPO, env=cli_env(), capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    frames = read_corpus(ref, columns=["obj_max", "sem_js"])
    assert (frames["obj_max"] > 0).sum() >= 5 and (frames["sem_js"] > 0).sum() >= 5  # cues at work
    for parts in (3, 7):  # kill after some committed parts, twice
        proc = subprocess.Popen(command(out), cwd=REPO, env=cli_env(), stdout=subprocess.DEVNULL,
                                stderr=subprocess.PIPE, text=True)
        assert _kill_when(proc, lambda parts=parts: len(_parts(out)) >= parts), "the scan ended before the kill"
        proc.stderr.read()
    final = subprocess.run(command(out), cwd=REPO, env=cli_env(), capture_output=True, text=True,
                           timeout=300)
    assert final.returncode == 0 and "resuming" in final.stderr, final.stderr
    assert_same_tables(ref, out)
