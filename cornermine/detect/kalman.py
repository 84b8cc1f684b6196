"""Pure maths of a constant-velocity Kalman filter on a box's centre and size.

State x = (cx, cy, w, h, vcx, vcy, vw, vh): pixels and pixels per frame; covariance P (8, 8).
A measurement z = (cx, cy, w, h) observes the first four. The noise follows ByteTrack's: its
standard deviations are fractions of the box's own size, so a near (large) box may move more
pixels than a far one. The prediction can be moved by the camera's own motion first
(:func:`ego_warp`, FOL's ego compensation), so that a parked car seen from a turning car is
not a surprise. No I/O, no state: arrays in, arrays out.
"""

from __future__ import annotations

import numpy as np

POSITION_STD = 1.0 / 20  # of the box size: measurement and position process noise
VELOCITY_STD = 1.0 / 160  # of the box size, per frame: velocity process noise
MIN_SIZE = 1.0  # px: boxes are never thinner than this in the noise model

_F = np.eye(8)
_F[:4, 4:] = np.eye(4)  # x_t = x_{t-1} + v
_H = np.eye(4, 8)


def box_to_measurement(box: np.ndarray) -> np.ndarray:
    """(4,) (x0, y0, x1, y1) -> (4,) (cx, cy, w, h)."""
    x0, y0, x1, y1 = np.asarray(box, np.float64)
    return np.array([(x0 + x1) / 2, (y0 + y1) / 2, x1 - x0, y1 - y0])


def state_to_box(mean: np.ndarray) -> np.ndarray:
    """(4,) (x0, y0, x1, y1) of a state's (or measurement's) centre and size."""
    cx, cy, w, h = mean[:4]
    return np.array([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2])


def _size_scale(mean: np.ndarray) -> np.ndarray:
    """(4,) the scale of each of (cx, cy, w, h)'s noise: the box's width for x-like entries,
    its height for y-like ones."""
    w, h = max(float(mean[2]), MIN_SIZE), max(float(mean[3]), MIN_SIZE)
    return np.array([w, h, w, h])


def initiate(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(mean (8,), covariance (8, 8)) of a new track at measurement z, at rest: position std
    2 x POSITION_STD and velocity std 10 x VELOCITY_STD of its size (ByteTrack's)."""
    mean = np.concatenate([np.asarray(z, np.float64), np.zeros(4)])
    s = _size_scale(mean)
    std = np.concatenate([2 * POSITION_STD * s, 10 * VELOCITY_STD * s])
    return mean, np.diag(std ** 2)


def predict(mean: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One frame ahead: x' = F x, P' = F P F^T + Q, Q from the box's size."""
    s = _size_scale(mean)
    q = np.diag(np.concatenate([POSITION_STD * s, VELOCITY_STD * s]) ** 2)
    return _F @ mean, _F @ cov @ _F.T + q


def forward_affine(backward: np.ndarray) -> np.ndarray:
    """(2, 3) map M of pixels from frame t-1 to frame t, from the (2, 3) affine fit of the flow
    from t back to t-1 (:func:`cornermine.cues.ego.fit_camera_motion`: a pixel p of frame t was
    at p + A [p, 1] in t-1). Solves (I + A_lin) p + a = q for p: M = (I + A_lin)^-1 [I | -a]."""
    a = np.asarray(backward, np.float64)
    lin_inv = np.linalg.inv(np.eye(2) + a[:, :2])
    return np.concatenate([lin_inv, -(lin_inv @ a[:, 2:3])], axis=1)


def ego_warp(mean: np.ndarray, cov: np.ndarray, motion: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
    """Move a state by the camera's motion M ((2, 3), frame t-1 -> t pixels): the centre is
    mapped by M, the width and height scaled by the lengths of M's columns (the zoom of a
    camera moving forward), the velocities by the same linear part; P' = J P J^T."""
    lin = np.asarray(motion, np.float64)[:, :2]
    sx, sy = float(np.hypot(*lin[:, 0])), float(np.hypot(*lin[:, 1]))
    j = np.zeros((8, 8))
    j[0:2, 0:2] = lin
    j[2, 2], j[3, 3] = sx, sy
    j[4:6, 4:6] = lin
    j[6, 6], j[7, 7] = sx, sy
    out = j @ mean
    out[0:2] += np.asarray(motion, np.float64)[:, 2]
    return out, j @ cov @ j.T


def innovation(mean: np.ndarray, cov: np.ndarray, z: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """(y = z - H x (4,), S = H P H^T + R (4, 4)) of measurement z against a predicted state."""
    r = np.diag((POSITION_STD * _size_scale(mean)) ** 2)
    return np.asarray(z, np.float64) - _H @ mean, _H @ cov @ _H.T + r


def mahalanobis(y: np.ndarray, s: np.ndarray) -> float:
    """sqrt(y^T S^-1 y): the innovation in standard deviations (4 degrees of freedom: about 2
    for a box that moved as predicted, chi-square 95 % below 3.08)."""
    return float(np.sqrt(max(0.0, float(y @ np.linalg.solve(s, y)))))


def update(mean: np.ndarray, cov: np.ndarray, z: np.ndarray
           ) -> tuple[np.ndarray, np.ndarray, float]:
    """(mean, covariance, Mahalanobis distance of the innovation) after measurement z."""
    y, s = innovation(mean, cov, z)
    gain = np.linalg.solve(s, _H @ cov).T  # P H^T S^-1 (S symmetric)
    new_cov = cov - gain @ s @ gain.T
    return mean + gain @ y, (new_cov + new_cov.T) / 2, mahalanobis(y, s)
