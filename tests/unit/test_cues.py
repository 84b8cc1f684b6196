"""Semantic prediction error and ego-motion shock (cornermine.cues.semantic, .ego), by hand."""

import math

import numpy as np
import pytest

from cornermine.cues import ego, semantic

REL = (11, 12, 13)  # person, rider, car: bins 0, 1, 2; anything else: bin 3


def test_js_terms_by_hand():
    # 0.5 * 1 * log2(2 * 1 / 1) = 0.5; q's term is 0
    assert semantic.js_terms(np.array(1.0), np.array(0.0)) == pytest.approx(0.5)
    # p = q: no divergence
    assert semantic.js_terms(np.array(0.3), np.array(0.3)) == pytest.approx(0.0)
    # p = 0.5, q = 0: 0.5 * 0.5 * log2(2) = 0.25
    assert semantic.js_terms(np.array(0.5), np.array(0.0)) == pytest.approx(0.25)


def test_bins():
    labels = np.array([11, 13, 0, 255, 12], dtype=np.uint8)
    assert semantic.semantic_bins(labels, REL).tolist() == [0, 2, 3, 3, 1]


@pytest.mark.parametrize("b_now, p, b_prev, q, want", [
    (2, 0.8, 2, 0.8, 0.0),  # the same class and mass: nothing unpredicted
    (2, 1.0, 2, 0.0, 1.0),  # a certain car where none was: JS of (1, 0) against (0, 1)
    (0, 1.0, 2, 1.0, 1.0),  # a certain car became a certain person
    (0, 0.5, 2, 0.5, 0.5),  # half person vs half car: 0.25 + 0.25, the "not relevant" halves agree
])
def test_pixel_divergence_by_hand(b_now, p, b_prev, q, want):
    got = semantic.pixel_divergence(np.array([b_now]), np.array([p]), np.array([b_prev]), np.array([q]))
    assert got[0] == pytest.approx(want, abs=1e-6)


def test_pixel_divergence_bounded_and_symmetric():
    rng = np.random.default_rng(0)
    b1, b2 = rng.integers(0, 4, 500), rng.integers(0, 4, 500)
    p, q = rng.random(500), rng.random(500)
    d12 = semantic.pixel_divergence(b1, p, b2, q)
    assert np.all(d12 >= -1e-7) and np.all(d12 <= 1 + 1e-6)
    np.testing.assert_allclose(d12, semantic.pixel_divergence(b2, q, b1, p), atol=1e-6)


def test_semantic_error_row_weighted_on_relevant_pixels():
    h, w = 3, 4  # row weights 0, 0.5, 1
    road = np.zeros((1, h, w), np.uint8)  # trainId 0: not relevant
    now, prev = road.copy(), road.copy()
    soft_now, soft_prev = np.zeros((1, h, w), np.float32), np.zeros((1, h, w), np.float32)
    now[0, 2, 1] = 13  # a car appears in the bottom row ...
    soft_now[0, 2, 1] = 1.0
    now[0, 1, 3] = prev[0, 1, 3] = 11  # ... and a person stays put, half certain, mid-height
    soft_now[0, 1, 3] = soft_prev[0, 1, 3] = 0.5
    soft_now[0, 0, 0] = 0.9  # background-argmax pixels do not count, whatever their mass
    got = semantic.semantic_error(now, soft_now, prev, soft_prev, REL)
    assert got.shape == (1,)
    assert got[0] == pytest.approx(1.0 * 1.0 + 0.0 * 0.5)
    # the car one row higher costs half
    now2, soft2 = road.copy(), np.zeros_like(soft_now)
    now2[0, 1, 1], soft2[0, 1, 1] = 13, 1.0
    assert semantic.semantic_error(now2, soft2, road, np.zeros_like(soft2), REL)[0] == pytest.approx(0.5)


def _affine_flow(h, w, a):
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    fx = a[0, 0] * xs + a[0, 1] * ys + a[0, 2]
    fy = a[1, 0] * xs + a[1, 1] * ys + a[1, 2]
    return np.stack([fx, fy], axis=-1).astype(np.float32)


def test_fit_recovers_an_affine_flow_despite_a_moving_object():
    h, w = 64, 128
    a = np.array([[-0.02, 0.0, 1.3], [0.0, -0.02, 0.6]])  # a zoom (driving ahead) plus a pan
    flow = _affine_flow(h, w, a)
    flow[20:40, 30:60] = (9.0, -4.0)  # a car moving on its own
    background = np.ones((h, w), bool)
    background[20:40, 30:60] = False
    np.testing.assert_allclose(ego.fit_camera_motion(flow, background), a, atol=1e-4)
    # unmasked, the refit without the worst residuals still finds it
    np.testing.assert_allclose(ego.fit_camera_motion(flow, None), a, atol=1e-3)


def test_motion_size_and_shock_by_hand():
    h, w = 50, 100
    pan2 = np.array([[0.0, 0.0, 2.0], [0.0, 0.0, 0.0]])  # every pixel came from 2 px right
    pan5 = np.array([[0.0, 0.0, -3.0], [0.0, 0.0, 4.0]])
    assert ego.motion_size(pan2, h, w) == pytest.approx(2.0)
    assert ego.motion_size(pan5, h, w) == pytest.approx(5.0)
    # change at every reference point: (3, -4) - (-2, 0) = (5, -4)
    assert ego.motion_shock(pan5, pan2, h, w) == pytest.approx(math.hypot(5, 4))
    assert ego.motion_shock(pan2, pan2, h, w) == pytest.approx(0.0)
    np.testing.assert_allclose(ego.displacement(pan2, h, w), np.tile([-2.0, 0.0], (9, 1)))


def test_positive_robust_z_by_hand():
    from cornermine.cues.fuse import positive_robust_z

    # median 2, |v - 2| = 1 1 0 1 8 -> MAD 1, sigma 1.4826
    v = np.array([1.0, 3.0, 2.0, 1.0, 10.0, np.nan])
    z = positive_robust_z(v)
    np.testing.assert_allclose(z[:5], [0.0, 1 / 1.4826, 0.0, 0.0, 8 / 1.4826])
    assert np.isnan(z[5])


def test_fuse_weights_and_nan():
    from cornermine.cues.fuse import fuse

    a = np.array([1.0, 3.0, 2.0, 1.0, 10.0])
    b = np.array([0.0, 0.0, 0.0, 5.0, np.nan])  # MAD 0: mean absolute deviation from 0 = 1.25
    got = fuse({"a": a, "b": b, "c": a}, {"a": 1.0, "b": 2.0, "c": 0.0})
    want_b = np.array([0.0, 0.0, 0.0, 5.0 / (1.2533 * 1.25), np.nan])
    np.testing.assert_allclose(got[:4], (np.maximum(a - 2, 0) / 1.4826 + 2 * want_b)[:4])
    assert np.isnan(got[4])
    with pytest.raises(ValueError):
        fuse({"a": a}, {"a": 0.0})
