"""Robust standardisation of a video whose MAD is 0 (a static camera), by hand: its sigma is
at least the corpus' floor, so that a codec blip cannot outrank a real change."""

import numpy as np
import pytest

from cornermine.corpus.build import build_corpus
from cornermine.corpus.modes import normalize_by_group
from cornermine.corpus.read import read_corpus
from cornermine.score import floored_sigma, robust_spread, sigma_floor

from .test_smooth import _table

S = 1.4826  # MAD -> sigma
# A static video: nine equal frames and one blip of 2; a moving one: 0 2 4 6 20.
STATIC = [np.nan] + [0.0] * 9 + [2.0]
MOVING = [np.nan, 0.0, 2.0, 4.0, 6.0, 20.0]
# MOVING: median 4, MAD 2 -> sigma 2S; STATIC: MAD 0, so its sigma is the floor 2S (the
# mean-AD fallback, 1.2533 x 0.2, is smaller). z: STATIC 0 and 1/S, MOVING (v - 4) / 2S;
# min-max over [-2/S, 8/S]: STATIC 0.2 and 0.3, MOVING v / 20.
EXPECTED = {"static": [np.nan] + [0.2] * 9 + [0.3], "moving": [np.nan, 0.0, 0.1, 0.2, 0.3, 1.0]}


def test_spread_and_floor_by_hand():
    med, mad_sigma, sigma = robust_spread(np.array(STATIC))
    assert (med, mad_sigma) == (0.0, 0.0) and sigma == pytest.approx(1.2533 * 0.2)
    assert robust_spread(np.array(MOVING)) == (4.0, pytest.approx(2 * S), pytest.approx(2 * S))
    assert sigma_floor(np.array([0.0, 2.0, np.nan, 4.0, 9.0])) == 4.0  # median of 2, 4, 9
    assert np.isnan(sigma_floor(np.array([0.0, np.nan])))
    assert floored_sigma(0.0, 0.25, 3.0) == 3.0  # MAD 0: raised to the floor
    assert floored_sigma(0.0, 5.0, 3.0) == 5.0  # already above it
    assert floored_sigma(1.0, 1.0, 3.0) == 1.0  # a video with a MAD of its own keeps it
    assert floored_sigma(0.0, 0.25, np.nan) == 0.25  # no floor: the fallback


def test_a_blip_in_a_static_video_ranks_below_real_change_in_memory():
    values = np.array(STATIC + MOVING)
    groups = np.array(["static"] * len(STATIC) + ["moving"] * len(MOVING))
    eps = normalize_by_group(values, groups, "robust")
    np.testing.assert_allclose(eps[:len(STATIC)], EXPECTED["static"], rtol=1e-12)
    np.testing.assert_allclose(eps[len(STATIC):], EXPECTED["moving"], rtol=1e-12)


@pytest.mark.parametrize("group_by", ["video", "folder"])
def test_the_corpus_build_standardises_a_static_video_the_same(tmp_path, group_by):
    _table(tmp_path, "static", STATIC, rel_path="arch/cam1/static.mp4")
    _table(tmp_path, "moving", MOVING, rel_path="arch/cam2/moving.mp4")
    meta = build_corpus(tmp_path, normalize="robust", smooth=0.0, group_by=group_by)
    t = read_corpus(tmp_path)
    eps = {p.rsplit("/", 1)[1][:-4]: g["eps"].to_numpy() for p, g in t.groupby("path")}
    for name, want in EXPECTED.items():
        np.testing.assert_allclose(eps[name], want, rtol=1e-12)
    sigmas = {v.rel_path.rsplit("/", 1)[1]: v.eps_prime_sigma for v in meta.videos}
    assert sigmas == {"static.mp4": pytest.approx(2 * S), "moving.mp4": pytest.approx(2 * S)}
