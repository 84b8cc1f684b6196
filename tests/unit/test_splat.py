"""Occlusion-aware constant-velocity extrapolation (forward splatting), with hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

from cornermine.config import ScanConfig
from cornermine.predict.flow import FlowPredictor, SplatFlowPredictor, splat_flow
from cornermine.predict.registry import build_predictor
from cornermine.score import score_frames


def _row_flow(dx: list[float]) -> np.ndarray:
    """(1, W, 2) flow back to the frame before, horizontal only."""
    f = np.zeros((1, len(dx), 2), np.float32)
    f[0, :, 0] = dx
    return f


def test_an_object_moving_right_lands_ahead_and_its_old_place_keeps_the_backward_flow():
    # x_{t-1} = [a, b, O1, O2, c, d]: the object (pixels 2, 3) came from 2 px to the left,
    # so back = -2 there. At t it lies at 4, 5, over the static c, d (larger motion wins);
    # nothing lands on 2, 3, which keep their own back = -2.
    got = splat_flow(_row_flow([0, 0, -2, -2, 0, 0]))[0, :, 0]
    np.testing.assert_array_equal(got, [0, 0, -2, -2, -2, -2])
    # Sampling x_{t-1} at p + got(p): [a, b, a, b, O1, O2]; the backward warp (p + back(p))
    # would give [a, b, a, b, c, d] and lose the object's leading edge.
    np.testing.assert_array_equal(np.arange(6) + got, [0, 1, 0, 1, 2, 3])


def test_the_faster_pixel_wins_a_collision_and_pixels_leaving_the_frame_are_dropped():
    # pixel 0 moves right by 1 (to 1), pixel 1 by 0.4 (rounds to 1, slower: loses);
    # pixel 3 moves right by 2, out of a 4-pixel row; pixel 2 stays.
    got = splat_flow(_row_flow([-1, -0.4, 0, -2]))[0, :, 0]
    np.testing.assert_allclose(got, [-1, -1, 0, -2])  # 0 and 3: holes keep back


def test_a_vertical_motion_and_the_flow_units():
    back = np.zeros((3, 1, 2), np.float32)
    back[0, 0, 1] = -1.0  # the top pixel came from above: it moves down by 1
    got = splat_flow(back)
    np.testing.assert_allclose(got[..., 1].ravel(), [-1, -1, 0])
    np.testing.assert_allclose(got[..., 0], 0)


def test_the_splat_prediction_of_a_block_at_constant_velocity_is_exact_where_it_lands():
    rng = np.random.default_rng(0)
    h, w, v = 24, 40, 3
    background = rng.integers(0, 255, (h, w)).astype(np.uint8)
    block = rng.integers(0, 255, (8, 10)).astype(np.uint8)

    def frame(t):
        f = background.copy()
        f[8:16, 5 + v * t:15 + v * t] = block
        return f

    prev1, now = frame(1), frame(2)
    back = np.zeros((h, w, 2), np.float32)
    back[8:16, 5 + v:15 + v, 0] = -v  # the exact flow from x_{t-1} back to x_{t-2}
    flow = FlowPredictor()
    splat = flow.warp(prev1, splat_flow(back))
    plain = flow.warp(prev1, back)
    where = np.s_[8:16, 5 + 2 * v:15 + 2 * v]  # the block at t
    np.testing.assert_array_equal(splat[where], now[where])
    assert (plain[where] != now[where]).any()  # its leading 3 columns show the background
    uncovered = np.s_[8:16, 5 + v:5 + 2 * v]  # background no frame has shown yet: no claim
    rest = np.ones((h, w), bool)
    rest[uncovered] = False
    rest[where] = False
    np.testing.assert_array_equal(splat[rest], now[rest])


def test_flow_splat_predictor_is_registered_and_both_predictors_share_the_flow():
    cfg = ScanConfig(predictor="flow-splat", segmenter="none", size=(64, 32))
    pred = build_predictor(cfg)
    assert isinstance(pred, SplatFlowPredictor) and pred.fingerprint != FlowPredictor.fingerprint
    rng = np.random.default_rng(1)
    windows = rng.integers(0, 255, (2, 2, 32, 64)).astype(np.uint8)
    plain = FlowPredictor()
    out_plain = plain.predict(windows)
    out_splat = pred.predict(windows)
    np.testing.assert_array_equal(out_splat, plain.splat_predictions)
    np.testing.assert_array_equal(pred.flows, plain.flows)
    assert out_plain.shape == out_splat.shape == (2, 32, 64)
    lean = FlowPredictor(splat=False)
    np.testing.assert_array_equal(lean.predict(windows), out_plain)
    assert lean.splat_predictions is None


def test_eps_prime_splat_is_the_exposure_score_of_the_splat_prediction_or_nan():
    rng = np.random.default_rng(2)
    x_hat, x = rng.uniform(0, 255, (2, 2, 32, 32))
    rel = np.ones(x.shape, bool)
    s = score_frames(x_hat, x, rel, 10, 16, splat=x_hat)
    np.testing.assert_allclose(s.eps_prime_splat, s.eps_prime_exposure)
    better = score_frames(x_hat, x, rel, 10, 16, splat=x)
    np.testing.assert_allclose(better.eps_prime_splat, 0.0, atol=1e-6)
    assert np.isnan(score_frames(x_hat, x, rel, 10, 16).eps_prime_splat).all()
    with pytest.raises(ValueError):
        score_frames(x_hat, x, rel, 10, 16, splat=x[:1])


def test_a_splat_that_is_the_prediction_is_scored_once_with_the_same_value():
    """--predictor flow-splat hands the same array as prediction and splat: eps_prime_splat
    then reuses the prediction's blur and exposure fit, and equals eps_prime_exposure, as a
    separate computation on an equal copy gives."""
    from cornermine.score import score_frames

    rng = np.random.default_rng(3)
    act = rng.integers(0, 256, (2, 32, 64)).astype(np.float32)
    pred = np.clip(act * 0.9 + 12 + rng.normal(0, 6, act.shape), 0, 255).astype(np.float32)
    rel = rng.random(act.shape) < 0.3
    shared = score_frames(pred, act, rel, 5, 16, splat=pred)
    copied = score_frames(pred, act, rel, 5, 16, splat=pred.copy())
    np.testing.assert_array_equal(shared.eps_prime_splat, shared.eps_prime_exposure)
    np.testing.assert_allclose(shared.eps_prime_splat, copied.eps_prime_splat, rtol=1e-12)
