"""The ego vehicle's sudden stop (cues.ego.stop_level) and the default ranking that adds it to
eps (cues.fuse.ego_score), on hand-computed arrays."""

import math

import numpy as np
import pytest

from cornermine.corpus.events import resolve_score
from cornermine.cues.ego import stop_level
from cornermine.cues.fuse import EGO_Z_RANGE, ego_score


def test_a_stop_is_the_fall_below_the_recent_motion_over_recent_plus_floor():
    # recent motion 2 px/frame; then 0: (2 - 0) / (2 + 0.5) = 0.8; no fall: 0; speeding up: 0
    level = stop_level(np.array([2.0, 2.0, 2.0, 2.0, 0.0, 3.0]), window=1)
    assert level.tolist() == pytest.approx([0.0, 0.0, 0.0, 0.0, 0.8, 0.0])


def test_the_stop_is_averaged_causally_and_recent_counts_only_the_frames_before():
    level = stop_level(np.array([2.0, 2.0, 2.0, 2.0, 0.0]), window=5)
    assert level[-1] == pytest.approx(0.8 / 5)
    # history 2: frame 3's recent is the mean of frames 1..2 = (4 + 0) / 2
    level = stop_level(np.array([9.0, 4.0, 0.0, 1.0]), history=2, window=1)
    assert level[3] == pytest.approx((2.0 - 1.0) / 2.5)


def test_unscored_frames_stay_nan_and_do_not_count_as_motion():
    level = stop_level(np.array([np.nan, 2.0, 0.0]), window=1)
    assert math.isnan(level[0])
    assert level[1:].tolist() == pytest.approx([0.0, 0.8])
    assert stop_level(np.array([])).shape == (0,)


def test_ego_score_is_the_clipped_robust_z_sum_mapped_to_0_1():
    eps = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    stop = np.zeros(5)  # all equal: z 0
    # eps: median 2, MAD 1, sigma 1.4826; sum range [-6, 20]
    z = (eps - 2.0) / 1.4826
    assert ego_score(eps, stop) == pytest.approx((z + 6.0) / 26.0)
    assert EGO_Z_RANGE == (-3.0, 10.0)


def test_ego_score_clips_each_cue_so_one_extreme_frame_cannot_dominate():
    # median 0, MAD 0 -> sigma 1.2533 * mean absolute deviation = 1.2533 * 1001 / 32, so the last
    # frame's z is 25.5: clipped to 10
    eps = np.r_[np.zeros(30), 1.0, 1000.0]
    stop = np.zeros(32)
    s = ego_score(eps, stop)
    assert s[-1] == pytest.approx((10.0 + 6.0) / 26.0)  # clipped at z = 10
    assert np.all((s >= 0) & (s <= 1))
    assert math.isnan(ego_score(np.array([np.nan, 1.0]), np.array([0.0, 0.0]))[0])


def test_auto_ranks_by_eps_ego_and_falls_back_for_older_corpora():
    assert resolve_score("auto", ["eps", "eps_smooth", "eps_ego"]) == "eps_ego"
    assert resolve_score("auto", ["eps", "eps_smooth"]) == "eps_smooth"
    assert resolve_score("auto", ["eps"]) == "eps"
    assert resolve_score("ego", ["eps", "eps_ego"]) == "ego"
