"""The labels and figures of the real-footage benchmark (bench/real_footage.py), on hand-made arrays."""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

BENCH = Path(__file__).resolve().parents[2] / "bench"


@pytest.fixture(scope="module")
def rf():
    spec = importlib.util.spec_from_file_location("real_footage", BENCH / "real_footage.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault(spec.name, mod)
    spec.loader.exec_module(mod)
    return mod


def test_frame_truth_positive_left_out_negative(rf):
    crash = np.array([True, True, True, True, True, False])
    frame = np.array([0, 59, 60, 89, 90, 95])
    assert rf.frame_truth(crash, frame).tolist() == [0, 0, -1, -1, 1, 0]


def test_robust_per_video_median_mad_and_fallbacks(rf):
    video = np.array(["a", "a", "a", "b", "b", "c", "c", "c"])
    x = np.array([1.0, 2.0, 3.0, 5.0, 5.0, 0.0, 0.0, 3.0])
    z = rf.robust_per_video(video, x)
    # a: median 2, MAD 1 -> scale 1.4826
    assert z[:3] == pytest.approx([-1 / 1.4826, 0.0, 1 / 1.4826])
    # b: MAD 0 and mean absolute deviation 0 -> scale 1
    assert z[3:5].tolist() == [0.0, 0.0]
    # c: median 0, MAD 0, mean absolute deviation 1 -> (x - 0) / 1
    assert z[5:].tolist() == [0.0, 0.0, 3.0]


def _clips():
    """Two crash clips of 100 frames and one normal clip of 100 frames, 20 frames/s."""
    n = 100
    video = np.repeat(["c1", "c2", "n1"], n)
    frame = np.tile(np.arange(n), 3)
    time_s = frame / 20.0
    is_crash = video != "n1"
    return video, frame, time_s, is_crash


def test_score_row_counts_hits_and_top_k(rf):
    video, frame, time_s, is_crash = _clips()
    x = np.zeros(len(frame))
    x[95] = 10.0  # c1: peak in the crash
    x[100 + 30] = 8.0  # c2: peak early, a false alarm
    x[200 + 50] = 9.0  # normal clip: a false alarm
    row = rf.score_row("x", video, frame, time_s, is_crash, x, min_gap=2.0)
    assert row.top_frame_hits == 1 and row.crash_clips == 2 and row.k == 2
    # the two events kept (k = 2 crash clips) are c1@95 and n1@50: one crash
    assert row.top_k_crashes == 1
    # positives: 20 frames (90..99 of both crash clips); one scores 10, above all 240 negatives
    # (frames 0..59 of the crash clips and the normal clip); the others tie the zeros.
    pos, neg = 20, 120 + 100
    expected = (1 * neg + 19 * (neg - 2) * 0.5) / (pos * neg)
    assert row.auc_raw == pytest.approx(expected)


def test_frame_index_row_is_perfect_on_end_of_clip_crashes(rf):
    video, frame, time_s, is_crash = _clips()
    df = pd.DataFrame({"video_id": video, "frame": frame, "time_s": time_s, "is_crash": is_crash})
    rows = rf.benchmark_rows(df, [], None)
    assert [r.score for r in rows] == [rf.FRAME_INDEX]
    # positives: frames 90..99 of both crash clips. A positive at frame p beats the 120 negative
    # frames 0..59 of the crash clips and the normal clip's frames 0..p-1, ties its frame p:
    # sum over p of (120 + p + 0.5), twice, over 20 x 220 pairs.
    r = rows[0]
    assert r.top_frame_hits == 2
    expected = 2 * sum(120 + p + 0.5 for p in range(90, 100)) / (20 * 220)
    assert r.auc_raw == pytest.approx(expected)


def test_missing_sources_print_the_pinned_clone(rf, tmp_path):
    lines = rf.missing_sources(tmp_path)
    assert len(lines) == len(rf.SOURCES)
    assert any("smallcorgi/Anticipating-Accidents" in line and
               "abb23432b4af5d8b88ea877f621c3d3cb5699389" in line for line in lines)
