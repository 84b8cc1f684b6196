"""Causal robust normalisation (median/MAD of the frames before each frame), hand-computed."""

from __future__ import annotations

import numpy as np
import pytest

from cornermine.corpus.build import build_corpus
from cornermine.corpus.read import read_corpus
from cornermine.evaluation.ablations import minmax_by_video
from cornermine.score import causal_robust_standardize

from .test_smooth import _table


def test_causal_robust_standardize_by_hand():
    v = np.array([1.0, 2.0, 3.0, 10.0, np.nan, 4.0])
    z = causal_robust_standardize(v, window=3, min_past=2)
    # t0, t1: fewer than 2 frames before -> 0
    # t2: past 1 2 -> median 1.5, MAD 0.5 -> sigma 0.7413 -> (3 - 1.5) / 0.7413
    # t3: past 1 2 3 -> median 2, MAD 1 -> sigma 1.4826 -> (10 - 2) / 1.4826
    # t4: NaN stays NaN
    # t5: past 3 10 NaN -> median 6.5, MAD 3.5 -> sigma 5.1891 -> (4 - 6.5) / 5.1891
    np.testing.assert_allclose(z, [0.0, 0.0, 1.5 / 0.7413, 8 / 1.4826, np.nan, -2.5 / 5.1891], rtol=1e-9)


def test_causal_robust_fallbacks_and_causality():
    # past 5 5 9: MAD 0 -> 1.2533 * mean |dev| (0 0 4 -> 4/3); past 5 5 5: all equal -> sigma 1
    z = causal_robust_standardize(np.array([5.0, 5.0, 9.0, 7.0]), window=3)
    assert z[3] == pytest.approx((7 - 5) / (1.2533 * 4 / 3))
    assert causal_robust_standardize(np.array([5.0, 5, 5, 9]), window=3)[3] == pytest.approx(4.0)
    # a frame's value never depends on later frames
    rng = np.random.default_rng(0)
    a = rng.normal(size=50)
    b = a.copy()
    b[30:] += 100
    np.testing.assert_array_equal(causal_robust_standardize(a, window=10)[:30],
                                  causal_robust_standardize(b, window=10)[:30])
    # blocks give the same result as one pass
    np.testing.assert_allclose(causal_robust_standardize(a, window=10, block=7),
                               causal_robust_standardize(a, window=10))


def test_robust_causal_mode_in_evaluate_and_corpus(tmp_path):
    # a: nan 1 2 3 10 -> z = nan 0 0 2.0235 5.3959 (min_past 2; window 750 covers all)
    # b: nan 10 20 40 -> z = nan 0 0 (40 - 15) / 7.413 = 3.3725
    za = np.array([np.nan, 0, 0, 1.5 / 0.7413, 8 / 1.4826])
    zb = np.array([np.nan, 0, 0, 25 / 7.413])
    lo, hi = 0.0, 8 / 1.4826
    v = np.array([np.nan, 1, 2, 3, 10, np.nan, 10, 20, 40])
    out = minmax_by_video(v, np.array(list("aaaaabbbb")), "robust-causal")
    np.testing.assert_allclose(out, (np.concatenate([za, zb]) - lo) / (hi - lo), rtol=1e-9)
    _table(tmp_path, "a", [np.nan, 1.0, 2.0, 3.0, 10.0])
    _table(tmp_path, "b", [np.nan, 10.0, 20.0, 40.0])
    meta = build_corpus(tmp_path, normalize="robust-causal", smooth=0.2)
    corpus = read_corpus(tmp_path)
    assert meta.normalize == "robust-causal"
    by_path = {p: g["eps"].to_numpy() for p, g in corpus.groupby("path")}
    np.testing.assert_allclose(np.concatenate([by_path["/v/a.mp4"], by_path["/v/b.mp4"]]),
                               (np.concatenate([za, zb]) - lo) / (hi - lo), rtol=1e-9)
    assert corpus["eps_smooth"].max() == pytest.approx(1.0)
    # switching back to corpus min-max does not reuse the causal extremes
    build_corpus(tmp_path, normalize="corpus")
    assert read_corpus(tmp_path)["eps"].max() == 1.0
