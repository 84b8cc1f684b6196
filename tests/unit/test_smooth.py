"""Temporal smoothing of eps' and the corpus column eps_smooth, by hand."""

import numpy as np
import pyarrow as pa
import pytest

from cornermine.corpus.build import build_corpus
from cornermine.corpus.modes import smooth_eps_prime, smooth_window
from cornermine.corpus.read import corpus_columns, read_corpus, stored_meta
from cornermine.store.layout import video_table_path
from cornermine.store.tables import (
    FLOAT_SCORE_COLUMNS,
    VIDEO_SCHEMA,
    with_meta,
    write_table_atomic,
)
from cornermine.video.identity import content_id


def test_window_from_timestamps():
    t25 = np.arange(100) / 25.0
    assert smooth_window(t25, 0.2) == 5
    assert smooth_window(t25, 0.5) == 13  # 12.5 rounds half up
    assert smooth_window(t25, 0.01) == 1
    assert smooth_window(t25, 0.0) == 1
    # Resampled to 10 fps by dropping frames: indices 0, 3, 5, 8, 10 ... of 25 fps.
    kept = np.array([0, 3, 5, 8, 10, 13, 15, 18, 20]) / 25.0
    assert smooth_window(kept, 0.3) == 3  # 8 gaps over 0.8 s = 10 fps
    assert smooth_window(np.array([0.0]), 1.0) == 1


def test_smooth_is_causal_and_keeps_nulls():
    v = np.array([np.nan, np.nan, 3.0, 6.0, 9.0, 0.0])
    t = np.arange(6) / 10.0  # 10 fps; 0.2 s -> 2 frames
    np.testing.assert_allclose(smooth_eps_prime(v, t, 0.2), [np.nan, np.nan, 3.0, 4.5, 7.5, 4.5])
    # A spike only raises what comes after it.
    s = smooth_eps_prime(np.array([0.0, 0.0, 8.0, 0.0]), np.arange(4) / 10.0, 0.4)
    np.testing.assert_allclose(s, [0.0, 0.0, 8 / 3, 2.0])


def _table(out, vid, eps_prime, fps=10.0, config=None, rel_path=None):
    n = len(eps_prime)
    mask = np.isnan(eps_prime)
    cols = {"video_id": [vid] * n, "path": [f"/v/{vid}.mp4"] * n, "frame": np.arange(n),
            "time_s": np.arange(n) / fps}
    for c in FLOAT_SCORE_COLUMNS:
        cols[c] = pa.array(np.asarray(eps_prime, float), mask=mask)
    cols["patch_eps_prime"] = pa.array([None if m else [float(e)] for m, e in zip(mask, eps_prime)],
                                       pa.list_(pa.float32()))
    cols["seg_keyframe"] = pa.array([None] * n, pa.bool_())  # no segmenter
    cols["objects"] = pa.array([None] * n, VIDEO_SCHEMA.field("objects").type)
    name = vid
    fingerprint = {"size": n, "mtime_ns": 0, "content": name}
    vid = content_id("file", fingerprint)  # tables are named by content
    cols["video_id"] = [vid] * n
    meta = {"video_id": vid, "path": f"/v/{name}.mp4", "rel_path": rel_path or f"v/{name}.mp4", "kind": "file",
            "source": {"fps": fps, "frame_count": n, "width": 64, "height": 32},
            "fingerprint": fingerprint,
            "config": config or {"smooth": 0.0}, "config_hash": "h", "patch_grid": [1, 1]}
    t = pa.Table.from_pydict(cols, schema=with_meta(VIDEO_SCHEMA, meta))
    write_table_atomic(t, video_table_path(out, vid))


def test_corpus_eps_smooth_column(tmp_path):
    _table(tmp_path, "a", [np.nan, 2.0, 4.0, 6.0])
    _table(tmp_path, "b", [np.nan, 10.0, 0.0, 0.0])
    meta = build_corpus(tmp_path, smooth=0.2, normalize="corpus")  # 2 frames at 10 fps
    corpus = read_corpus(tmp_path)
    # smoothed a: nan 2 3 5; b: nan 10 5 0 -> corpus range [0, 10]
    np.testing.assert_allclose(corpus["eps_smooth"], [np.nan, 0.2, 0.3, 0.5, np.nan, 1.0, 0.5, 0.0])
    np.testing.assert_allclose(corpus["eps"], [np.nan, 0.2, 0.4, 0.6, np.nan, 1.0, 0.0, 0.0])
    assert meta.smooth == 0.2 and meta.eps_smooth_max == 10.0
    # A later rebuild without a setting keeps the smoothing; 0 removes it.
    assert build_corpus(tmp_path, force=True).smooth == 0.2
    build_corpus(tmp_path, smooth=0.0)
    assert "eps_smooth" not in corpus_columns(tmp_path)


def test_scan_smooth_setting_is_used(tmp_path):
    _table(tmp_path, "a", [np.nan, 2.0, 4.0, 6.0], config={"smooth": 0.2})
    meta = build_corpus(tmp_path)
    assert meta.smooth == 0.2
    assert "eps_smooth" in corpus_columns(tmp_path)


def test_corpus_per_video_normalisation(tmp_path):
    _table(tmp_path, "a", [np.nan, 2.0, 4.0, 6.0])
    _table(tmp_path, "b", [np.nan, 10.0, 0.0, 5.0])
    meta = build_corpus(tmp_path, normalize="video")
    corpus = read_corpus(tmp_path)
    np.testing.assert_allclose(corpus["eps"], [np.nan, 0.0, 0.5, 1.0, np.nan, 1.0, 0.0, 0.5])
    assert meta.normalize == "video"
    assert [v.eps_prime_max for v in meta.videos] == [6.0, 10.0]
    assert stored_meta(tmp_path).to_dict()["normalize"] == "video"
    # The mode sticks until changed.
    assert build_corpus(tmp_path, force=True).normalize == "video"
    assert build_corpus(tmp_path, normalize="corpus").normalize == "corpus"


def test_bad_settings(tmp_path):
    from cornermine.errors import UsageError

    _table(tmp_path, "a", [np.nan, 2.0])
    with pytest.raises(UsageError):
        build_corpus(tmp_path, normalize="frame")
    with pytest.raises(UsageError):
        build_corpus(tmp_path, smooth=-1.0)


def test_corpus_robust_normalisation(tmp_path):
    # a: nan 1 2 3 4 100 (median 3, sigma 1.4826); b: nan 10 20 30 (median 20, sigma 14.826)
    _table(tmp_path, "a", [np.nan, 1.0, 2.0, 3.0, 4.0, 100.0])
    _table(tmp_path, "b", [np.nan, 10.0, 20.0, 30.0])
    meta = build_corpus(tmp_path, normalize="robust")
    corpus = read_corpus(tmp_path)
    z = np.array([-2, -1, 0, 1, 97]) / 1.4826
    zb = np.array([-10, 0, 10]) / 14.826
    lo, hi = z.min(), z.max()
    expected = np.concatenate([[np.nan], (z - lo) / (hi - lo), [np.nan], (zb - lo) / (hi - lo)])
    np.testing.assert_allclose(corpus["eps"], expected)
    assert meta.normalize == "robust"
    assert [v.eps_prime_median for v in meta.videos] == [3.0, 20.0]
    assert meta.videos[1].eps_prime_sigma == pytest.approx(14.826)
    # Robust extremes are not mistaken for raw ones when the mode changes back.
    build_corpus(tmp_path, normalize="corpus")
    corpus = read_corpus(tmp_path)
    assert corpus["eps"].max() == 1.0 and corpus["eps"].iloc[5] == 1.0
