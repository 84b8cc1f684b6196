"""Feature-space prediction error (cornermine.cues.features), by hand."""

import numpy as np
import pytest

from cornermine.cues import features as ft


def test_cosine_distance_by_hand():
    a = np.array([[[1.0, 0.0], [1.0, 1.0], [0.0, 0.0], [0.0, 0.0], [2.0, 0.0]]])  # (1, 5, 2)
    b = np.array([[[0.0, 3.0], [2.0, 2.0], [0.0, 0.0], [0.0, 1.0], [-1.0, 0.0]]])
    got = ft.cosine_distance(a, b)
    # orthogonal, parallel (any length), both zero, one zero, opposite
    np.testing.assert_allclose(got, [[1.0, 0.0, 0.0, 1.0, 2.0]], atol=1e-12)


def test_cell_row_weights_at_the_centre_rows():
    # 16 rows in 2 cells of 8: centre rows 3.5 and 11.5 of 0..15
    np.testing.assert_allclose(ft.cell_row_weights(2, 16), [3.5 / 15, 11.5 / 15])
    np.testing.assert_allclose(ft.cell_row_weights(3, 1), [1.0, 1.0, 1.0])


def test_flow_and_masks_are_averaged_over_the_cells():
    flow = np.zeros((16, 32, 2), np.float32)
    flow[..., 0], flow[..., 1] = 8.0, 4.0  # 8 px right, 4 px down: 1 and 0.5 cells of 8x8
    flow[:8, :8, 0] = 0.0  # ... except half of the top-left cell, which has dx 0
    flow[:8, :4, 0] = 16.0
    cells = ft.flow_to_grid(flow, (2, 4))
    assert cells.shape == (2, 4, 2)
    np.testing.assert_allclose(cells[..., 1], 0.5)
    np.testing.assert_allclose(cells[..., 0], [[1.0, 1, 1, 1], [1, 1, 1, 1]])  # (16 + 0) / 2 / 8
    mask = np.zeros((16, 32), bool)
    mask[8:, :2] = True  # a quarter of the bottom-left cell
    np.testing.assert_allclose(ft.to_grid(mask, (2, 4)), [[0, 0, 0, 0], [0.25, 0, 0, 0]])


def test_warp_carries_features_by_whole_cells_with_borders_replicated():
    prev = np.arange(2 * 3 * 2, dtype=np.float32).reshape(2, 3, 2)
    flow = np.zeros((2, 3, 2), np.float32)
    flow[..., 0] = 1.0  # each cell of frame t was one cell to the right in frame t-1
    got = ft.warp_features(prev, flow)
    np.testing.assert_array_equal(got[:, :2], prev[:, 1:])
    np.testing.assert_array_equal(got[:, 2], prev[:, 2])  # past the border: the last column
    one = ft.warp_features(prev[..., :1], flow)  # one channel keeps its axis
    assert one.shape == (2, 3, 1)


def test_feature_error_identical_orthogonal_and_shares():
    now = np.zeros((2, 2, 2))
    now[..., 0] = 1.0
    rw = ft.cell_row_weights(2, 16)  # [3.5, 11.5] / 15
    full = np.ones((2, 2))
    assert ft.feature_error(now, now.copy(), full, rw) == 0.0
    carried = now.copy()
    carried[1, 0] = (0.0, 1.0)  # the bottom-left cell turned orthogonal
    bottom_left = np.zeros((2, 2))
    bottom_left[1, 0] = 1.0
    assert ft.feature_error(now, carried, bottom_left, rw) == pytest.approx(11.5 / 15)
    assert ft.feature_error(now, carried, full, rw) == pytest.approx(11.5 / 15)  # others agree
    assert ft.feature_error(now, carried, 0.5 * bottom_left, rw) == pytest.approx(0.5 * 11.5 / 15)
    carried[0, 1] = 0.0  # a top cell lost its features (zero vector): orthogonal, top weight
    assert ft.feature_error(now, carried, full, rw) == pytest.approx(11.5 / 15 + 3.5 / 15)
    assert ft.feature_error(now, carried, np.zeros((2, 2)), rw) == 0.0  # nothing relevant


def test_frame_feature_error_follows_the_flow():
    rng = np.random.default_rng(0)
    prev = rng.normal(size=(2, 4, 8)).astype(np.float32)  # a distinct vector per cell
    now = np.empty_like(prev)
    now[:, :3], now[:, 3] = prev[:, 1:], prev[:, 3]  # the scene moved one cell (8 px) left
    flow = np.zeros((16, 32, 2), np.float32)
    flow[..., 0] = 8.0  # and the flow says so
    relevant = np.zeros((16, 32), bool)
    relevant[8:, :16] = True  # the two bottom-left cells are road users
    assert ft.frame_feature_error(now, prev, flow, relevant, relevant) == pytest.approx(0.0, abs=1e-6)
    # the same features with a flow of 0: what was predicted is off by a cell
    still = np.zeros_like(flow)
    want = ft.cosine_distance(now, prev)[1, :2].sum() * 11.5 / 15
    assert ft.frame_feature_error(now, prev, still, relevant, relevant) == pytest.approx(want, rel=1e-5)
    assert want > 0.5
    # relevant in the carried mask only counts too
    none = np.zeros_like(relevant)
    assert ft.frame_feature_error(now, prev, still, none, relevant) == pytest.approx(want, rel=1e-5)


def test_warp_features_with_more_channels_than_one_opencv_call_takes():
    from cornermine.cues.features import warp_features

    rng = np.random.default_rng(0)
    f = rng.random((4, 6, 300)).astype(np.float32)  # OpenCV 5 remaps at most 128 channels at once
    np.testing.assert_array_equal(warp_features(f, np.zeros((4, 6, 2), np.float32)), f)
    one_right = np.zeros((4, 6, 2), np.float32)
    one_right[..., 0] = 1.0  # each cell came from the cell to its right
    got = warp_features(f, one_right)
    np.testing.assert_allclose(got[:, :-1], f[:, 1:], rtol=1e-6)
    np.testing.assert_allclose(got[:, -1], f[:, -1], rtol=1e-6)  # border replicated
