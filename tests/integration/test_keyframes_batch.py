"""``--seg-every K`` counts keyframes from the video's first scored frame, not from each chunk:
any ``--batch`` gives the same tables (and the same config hash), a keyframe step longer than
the chunk still skips the segmenter, and a resumed scan equals an uninterrupted one."""

from __future__ import annotations

import subprocess
import sys

import pyarrow.parquet as pq
import pytest

from .ops_common import (
    FAST,
    REPO,
    assert_same_tables,
    bright_segmenter,
    cli_env,
    invoke,
    road_users_video,
)
from .test_ops_crash import _kill_when, _parts

pytestmark = pytest.mark.slow  # every test here scans video end to end

HISTORY = 2  # FAST's --history: the first scored frame


def _scan(tmp_path, out, *extra):
    vids = tmp_path / "vids"
    if not vids.exists():
        road_users_video(vids / "drive.mp4", 30)
    model = tmp_path / "bright.pt"
    if not model.exists():
        bright_segmenter(model)
    r = invoke(["scan", vids, *FAST, "--segmenter", f"torchscript:{model}", "--seg-size", "128x64",
                "--seg-every", "5", *extra, "--out", out, "--quiet"])
    assert r.exit_code == 0, r.output
    return pq.read_table(next((out / "scores").glob("*.parquet"))).to_pandas()


def test_any_batch_gives_the_same_keyframes_and_tables(tmp_path):
    one = _scan(tmp_path, tmp_path / "b1", "--batch", "1")
    scored = one[one["eps_prime"].notna()]
    # frames 2, 7, 12, ...: every 5th from the first scored frame, whatever the chunks (with
    # --batch 1 the old rule made every frame a keyframe)
    keys = scored.loc[scored["seg_keyframe"], "frame"].tolist()
    assert keys == list(range(HISTORY, 30, 5))
    for batch in ("4", "7", "16"):  # K > batch, K between, a chunk holding three keyframes
        _scan(tmp_path, tmp_path / f"b{batch}", "--batch", batch)
        assert_same_tables(tmp_path / "b1", tmp_path / f"b{batch}")


def test_a_resumed_keyframe_scan_equals_an_uninterrupted_one(tmp_path):
    """Chunks of 2 frames, parts of 4: the resume must rebuild the carried map of the frame
    before its first chunk from a keyframe (K = 5 is more than one part back)."""
    vids = tmp_path / "vids"
    road_users_video(vids / "drive.mp4", 40)
    model = bright_segmenter(tmp_path / "bright.pt")
    args = [*FAST, "--segmenter", f"torchscript:{model}", "--seg-size", "128x64",
            "--seg-every", "5", "--checkpoint-frames", "4", "--batch", "2", "--quiet"]

    def command(out):
        return [sys.executable, "-m", "cornermine", "-v", "scan", str(vids), "--out", str(out), *args]

    ref, out = tmp_path / "ref", tmp_path / "out"
    done = subprocess.run(command(ref), cwd=REPO, env=cli_env(), capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    proc = subprocess.Popen(command(out), cwd=REPO, env=cli_env(), stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    assert _kill_when(proc, lambda: len(_parts(out)) >= 3), "the scan ended before the kill"
    proc.stderr.read()
    final = subprocess.run(command(out), cwd=REPO, env=cli_env(), capture_output=True, text=True,
                           timeout=300)
    assert final.returncode == 0 and "resuming" in final.stderr, final.stderr
    assert_same_tables(ref, out)
