"""The detector's pure maths (cornermine.detect.boxes, cornermine.detect.kalman) against values
computed by hand."""

from __future__ import annotations

import numpy as np
import pytest

from cornermine.detect import kalman
from cornermine.detect.boxes import decode_yolox, grid_cells, iou_matrix, letterbox, letterbox_ratio, nms


def test_letterbox_ratio_and_layout():
    assert letterbox_ratio(720, 1280, 416) == pytest.approx(0.325)  # 416 / 1280: the width binds
    frame = np.zeros((720, 1280, 3), np.uint8)
    frame[..., 0] = 200  # red in RGB
    boxed = letterbox(frame, 416)
    assert boxed.shape == (416, 416, 3)
    assert tuple(boxed[0, 0]) == (0, 0, 200)  # BGR: red is the last channel
    assert tuple(boxed[415, 0]) == (114, 114, 114)  # padded below the 416 x 234 image
    assert tuple(boxed[233, 415]) == (0, 0, 200) and tuple(boxed[234, 0]) == (114, 114, 114)


def test_grid_cells_are_strides_8_16_32_row_major():
    cells, strides = grid_cells(416)
    assert len(cells) == 52 * 52 + 26 * 26 + 13 * 13 == 3549
    assert tuple(cells[1]) == (1, 0) and tuple(cells[52]) == (0, 1) and strides[0] == 8
    assert tuple(cells[2704]) == (0, 0) and strides[2704] == 16 and strides[-1] == 32
    assert tuple(cells[-1]) == (12, 12)


def test_decode_one_row():
    raw = np.zeros((3549, 85))
    # cell 1 (x 1, y 0, stride 8): centre (1 + 0.5) * 8, 0.5 * 8 = (12, 4); size exp(0) * 8 = 8
    raw[1, :5] = [0.5, 0.5, 0.0, 0.0, 0.9]
    raw[1, 5 + 2] = 0.5  # car
    raw[1, 5 + 14] = 0.99  # bird: not a road user, not reported
    raw[2, 4], raw[2, 5 + 0] = 0.2, 0.2  # a person at 0.04, below the threshold
    boxes, scores, classes = decode_yolox(raw, 416, 0.5, {0: "person", 2: "car"}, 0.1)
    np.testing.assert_allclose(boxes, [[16.0, 0.0, 32.0, 16.0]])  # (8, 0, 16, 8) / 0.5
    np.testing.assert_allclose(scores, [0.45])
    assert classes.tolist() == [2]
    with pytest.raises(ValueError, match="3549"):
        decode_yolox(raw[:10], 416, 0.5, {2: "car"}, 0.1)


def test_iou_by_hand():
    iou = iou_matrix(np.array([[0, 0, 2, 2], [0, 0, 0, 5]]), np.array([[1, 1, 3, 3], [0, 0, 2, 2]]))
    np.testing.assert_allclose(iou, [[1 / 7, 1.0], [0.0, 0.0]])  # overlap 1 of 4 + 4 - 1; no area: 0


def test_nms_per_class():
    boxes = np.array([[0, 0, 10, 10], [1, 0, 11, 10], [1, 0, 11, 10], [50, 50, 60, 60]], float)
    scores = np.array([0.9, 0.8, 0.7, 0.6])
    classes = np.array([2, 2, 0, 2])
    # IoU(0, 1) = 90 / 110 = 0.82 > 0.45: box 1 goes; box 2 is a person; box 3 overlaps nothing
    assert nms(boxes, scores, classes, 0.45).tolist() == [0, 2, 3]
    assert nms(boxes, scores, classes, 0.9).tolist() == [0, 1, 2, 3]


def test_forward_affine_inverts_the_backward_flow_fit():
    shift = np.array([[0.0, 0.0, -2.0], [0.0, 0.0, 3.0]])  # a pixel of t was 2 left, 3 down in t-1
    np.testing.assert_allclose(kalman.forward_affine(shift), [[1, 0, 2], [0, 1, -3]])
    zoom = np.array([[-0.2, 0.0, 0.0], [0.0, -0.2, 0.0]])  # t's pixels came from 0.8 of their place
    np.testing.assert_allclose(kalman.forward_affine(zoom), [[1.25, 0, 0], [0, 1.25, 0]])


def test_predict_adds_velocity_and_size_scaled_noise():
    mean = np.array([10, 20, 4, 8, 1, 2, 0, 0], float)
    new, cov = kalman.predict(mean, np.zeros((8, 8)))
    np.testing.assert_allclose(new, [11, 22, 4, 8, 1, 2, 0, 0])
    # std 1/20 and 1/160 of (w, h, w, h) = (4, 8, 4, 8)
    np.testing.assert_allclose(np.diag(cov), [0.04, 0.16, 0.04, 0.16, 0.000625, 0.0025, 0.000625, 0.0025])


def test_ego_warp_moves_and_scales_the_prediction():
    mean = np.array([10, 20, 4, 8, 1, 0, 0, 0], float)
    motion = np.array([[1.25, 0, 2.0], [0, 1.25, -3.0]])
    new, cov = kalman.ego_warp(mean, np.eye(8), motion)
    np.testing.assert_allclose(new, [14.5, 22, 5, 10, 1.25, 0, 0, 0])  # 1.25 x (10, 20) + (2, -3)
    np.testing.assert_allclose(cov, np.eye(8) * 1.5625)


def test_update_and_mahalanobis_by_hand():
    mean = np.array([0, 0, 20, 20, 0, 0, 0, 0], float)  # R = (20 / 20)^2 = 1 on each of cx, cy, w, h
    new, cov, dist = kalman.update(mean, np.eye(8), np.array([2.0, 0, 20, 20]))
    # S = P + R = 2 I, gain 1/2: cx moves half way; d = sqrt(2^2 / 2)
    np.testing.assert_allclose(new, [1, 0, 20, 20, 0, 0, 0, 0])
    np.testing.assert_allclose(np.diag(cov), [0.5, 0.5, 0.5, 0.5, 1, 1, 1, 1])
    assert dist == pytest.approx(np.sqrt(2))
    assert kalman.mahalanobis(np.array([1.0, 2, 0, 0]), np.diag([1.0, 4, 1, 1])) == pytest.approx(np.sqrt(2))


def test_box_and_measurement_round_trip():
    z = kalman.box_to_measurement(np.array([10, 20, 30, 60]))
    np.testing.assert_allclose(z, [20, 40, 20, 40])
    np.testing.assert_allclose(kalman.state_to_box(np.concatenate([z, np.zeros(4)])), [10, 20, 30, 60])
