"""Detection metrics on crafted scores and labels, with answers worked out by hand."""

import math

import numpy as np
import pytest

from cornermine.corpus.events import Selection
from cornermine.errors import UsageError
from cornermine.evaluation.detection import (
    EvalConfig,
    average_precision,
    event_hits,
    far_frr,
    minmax_by_video,
    roc_auc,
    theta_at_far,
)

# Negatives 0.1 0.2 0.3 0.4, positives 0.35 0.5.
SCORES = np.array([0.1, 0.35, 0.2, 0.3, 0.5, 0.4])
Y = np.array([0, 1, 0, 0, 1, 0], dtype=bool)


def test_auc_counts_correctly_ordered_pairs():
    # Pairs (pos, neg) with pos > neg: 0.35 beats 0.1 0.2 0.3 (3), 0.5 beats all 4: 7 of 8.
    assert roc_auc(SCORES, Y) == pytest.approx(7 / 8)


def test_auc_ties_count_half():
    # One positive and one negative at 0.5, one negative at 0.0: (1 + 0.5) / 2.
    assert roc_auc(np.array([0.5, 0.5, 0.0]), np.array([1, 0, 0], bool)) == pytest.approx(0.75)


def test_average_precision_by_hand():
    # Ranked: 0.5(+) 0.4(-) 0.35(+) ...: precision at the recall steps is 1/1 and 2/3.
    assert average_precision(SCORES, Y) == pytest.approx(0.5 * 1 + 0.5 * 2 / 3)


def test_undefined_metrics_are_nan():
    assert math.isnan(roc_auc(np.array([0.1, 0.2]), np.array([0, 0], bool)))
    assert math.isnan(roc_auc(np.array([0.1, 0.2]), np.array([1, 1], bool)))
    assert math.isnan(average_precision(np.array([0.1, 0.2]), np.array([0, 0], bool)))


def test_far_frr_at_theta_flags_strictly_above():
    # theta 0.3: negatives above: 0.4 -> FAR 1/4; positives at or below: none -> FRR 0.
    assert far_frr(SCORES, Y, 0.3) == (0.25, 0.0)
    # theta 0.35 equals a positive, which is then not flagged: FRR 1/2.
    assert far_frr(SCORES, Y, 0.35) == (0.25, 0.5)
    assert far_frr(SCORES, Y, 0.0) == (1.0, 0.0)
    assert far_frr(SCORES, Y, 1.0) == (0.0, 1.0)


def test_theta_at_far_is_the_smallest_theta_within_the_target():
    # 4 negatives, target 0.25: one may pass -> theta = 2nd largest negative 0.3.
    p = theta_at_far(SCORES, Y, 0.25)
    assert (p.theta, p.far, p.frr) == (0.3, 0.25, 0.0)
    # target 0: no negative may pass -> theta = largest negative 0.4; 0.35 is lost.
    p = theta_at_far(SCORES, Y, 0.0)
    assert (p.theta, p.far, p.frr) == (0.4, 0.0, 0.5)
    # target 0.2 < 1/4 still allows none.
    assert theta_at_far(SCORES, Y, 0.2).theta == 0.4
    # target 0.5: two may pass -> theta 0.2, FAR exactly 0.5.
    p = theta_at_far(SCORES, Y, 0.5)
    assert (p.theta, p.far) == (0.2, 0.5)


def test_theta_at_far_with_tied_negatives():
    s = np.array([0.7, 0.7, 0.7, 0.1, 0.9])
    y = np.array([0, 0, 0, 0, 1], bool)
    # Target 0.5 allows 2 of 4 above, but the three 0.7s tie: theta must be 0.7 (none above).
    p = theta_at_far(s, y, 0.5)
    assert (p.theta, p.far, p.frr) == (0.7, 0.0, 0.0)


def test_theta_at_far_rejects_out_of_range():
    with pytest.raises(UsageError):
        theta_at_far(SCORES, Y, 1.0)
    with pytest.raises(UsageError):
        theta_at_far(SCORES, Y, -0.1)


def test_event_hits_peak_inside_span():
    labelled = [("a", 10, 20), ("a", 40, 45), ("b", 0, 5)]
    peaks = [("a", 20), ("a", 46), ("b", 3), ("c", 12)]
    # a:10-20 has peak 20 (ends included); a:40-45 has none (46 is outside); b has 3.
    assert event_hits(labelled, peaks) == (2, 2)


def test_minmax_by_video():
    v = np.array([1.0, 3.0, np.nan, 10.0, 20.0])
    g = np.array(["a", "a", "a", "b", "b"])
    np.testing.assert_allclose(minmax_by_video(v, g, "corpus"), [0, 2 / 19, np.nan, 9 / 19, 1])
    np.testing.assert_allclose(minmax_by_video(v, g, "video"), [0, 1, np.nan, 0, 1])
    with pytest.raises(UsageError):
        minmax_by_video(v, g, "frame")


def test_eval_config_validates():
    with pytest.raises(UsageError, match="normalize"):
        EvalConfig(normalize="global")
    with pytest.raises(UsageError, match="smooth"):
        EvalConfig(smooth=-1)
    with pytest.raises(UsageError, match="theta"):
        EvalConfig(theta=1.5)
    with pytest.raises(UsageError, match="top"):
        EvalConfig(selection=Selection(top=0))
