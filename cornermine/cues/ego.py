"""Ego-motion shock: the camera's own motion per frame, from the optical flow, and how
abruptly it changes (hard braking, a swerve, an impact).

The flow from x_t back to x_{t-1} on the pixels that are *not* road users (they move on their
own) is fitted by one affine map, offset(x, y) = A [x, y, 1]^T, by least squares on a sparse
grid, refitted once without the worst residuals (moving objects the mask missed). The camera
motion of frame t is that map's displacement at a 3 x 3 grid of reference points; its size is
``ego_motion`` (pixels per frame) and the change from frame t-1's, the second difference of the
camera's image trajectory, is ``ego_shock`` (pixels per frame per frame). Steady driving,
even a steady turn, keeps the shock near 0; a jolt makes it jump.
No I/O here; shapes: H x W analysis grid, flows (H, W, 2) float32 (dx, dy).
"""

from __future__ import annotations

import numpy as np

SAMPLE_STEP = 8  # pixels between flow samples of the fit: ~2,000 samples at 512x256
MIN_SAMPLES = 24  # fewer background samples: the fit uses every sample instead
REFIT_RESIDUAL = 3.0  # drop samples whose residual exceeds this many times the median residual
REFERENCE = (0.2, 0.5, 0.8)  # reference points at these fractions of the width and height


def fit_camera_motion(flow: np.ndarray, background: np.ndarray | None = None,
                      step: int = SAMPLE_STEP) -> np.ndarray:
    """(2, 3) float64 affine map A with flow(x, y) ~ A @ [x, y, 1] (pixels, x right, y down).

    flow: (H, W, 2) offsets of frame t's pixels to where they were in frame t-1.
    background: (H, W) bool, the pixels to fit (not road users), or None for all; with fewer
    than MIN_SAMPLES such samples on the grid, all samples are used. One refit drops the samples
    whose residual exceeds REFIT_RESIDUAL times the median (a moving object the mask missed).
    """
    h, w = flow.shape[:2]
    ys, xs = np.mgrid[step // 2:h:step, step // 2:w:step]
    ys, xs = ys.ravel(), xs.ravel()
    if background is not None:
        keep = background[ys, xs]
        if keep.sum() >= MIN_SAMPLES:
            ys, xs = ys[keep], xs[keep]
    design = np.stack([xs, ys, np.ones_like(xs)], axis=1).astype(np.float64)  # (S, 3)
    target = flow[ys, xs].astype(np.float64)  # (S, 2)
    coef = np.linalg.lstsq(design, target, rcond=None)[0]  # (3, 2)
    resid = np.linalg.norm(design @ coef - target, axis=1)
    med = float(np.median(resid))
    inliers = resid <= REFIT_RESIDUAL * med if med > 0 else np.ones(len(resid), bool)
    if inliers.sum() >= 3 and not inliers.all():
        coef = np.linalg.lstsq(design[inliers], target[inliers], rcond=None)[0]
    return coef.T


def reference_points(height: int, width: int) -> np.ndarray:
    """(9, 3) homogeneous [x, y, 1] of the 3 x 3 reference grid (REFERENCE fractions)."""
    fx = [f * (width - 1) for f in REFERENCE]
    fy = [f * (height - 1) for f in REFERENCE]
    return np.array([[x, y, 1.0] for y in fy for x in fx])


def displacement(affine: np.ndarray, height: int, width: int) -> np.ndarray:
    """(9, 2) the camera motion of one frame at the reference points, pixels: where each point
    moves from frame t-1 to t (the negated backward flow)."""
    return -(reference_points(height, width) @ affine.T)


def motion_size(affine: np.ndarray, height: int, width: int) -> float:
    """ego_motion: mean length of :func:`displacement` over the reference points, px/frame."""
    return float(np.linalg.norm(displacement(affine, height, width), axis=1).mean())


def motion_shock(affine_now: np.ndarray, affine_prev: np.ndarray, height: int, width: int) -> float:
    """ego_shock: mean length of the change of :func:`displacement` from frame t-1 to t at the
    reference points, px/frame^2 (the second difference of the image trajectory)."""
    d = displacement(affine_now, height, width) - displacement(affine_prev, height, width)
    return float(np.linalg.norm(d, axis=1).mean())


SHOCK_SCALE = 2.0  # px/frame^2 at 512x256 where the corpus' ``ego`` column reaches 1 - 1/e


def shock_level(shock: np.ndarray, scale: float = SHOCK_SCALE) -> np.ndarray:
    """(N,) ego_shock mapped to [0, 1): 1 - exp(-shock / scale), NaN stays NaN.

    A fixed map, not a corpus statistic, so that the same jolt scores the same in every video
    and every corpus; ``export --score ego`` selects on it (a separate event kind: curation
    teams mine hard braking, swerves and impacts on their own).
    """
    return 1.0 - np.exp(-np.asarray(shock, dtype=np.float64) / scale)


# A sudden stop: the camera car that brakes hard or stops dead (a crash often ends so), measured
# against its own recent motion. Chosen on the real-footage benchmark (bench/real_footage.py).
STOP_HISTORY = 8  # frames of recent motion a stop is measured against
STOP_FLOOR = 0.5  # px/frame added to the recent motion: a car creeping along cannot "stop" hard
STOP_WINDOW = 5  # frames of the causal mean of the stop level


def stop_level(motion: np.ndarray, history: int = STOP_HISTORY, floor: float = STOP_FLOOR,
               window: int = STOP_WINDOW) -> np.ndarray:
    """(N,) ``ego_stop``: how suddenly the camera's motion falls away, in [0, 1).

    motion: (N,) one video's ``ego_motion`` in frame order, px/frame (NaN: unscored). Per frame
    t, recent = the mean of the finite motion over the ``history`` frames before t (0 where
    there is none), level = max(0, recent - motion_t) / (recent + floor); the result is the
    causal mean of the level over the last ``window`` frames. Only looks back; NaN where no
    frame of the window is scored.
    """
    from cornermine.score import causal_moving_average

    m = np.asarray(motion, dtype=np.float64)
    recent = np.concatenate([[np.nan], causal_moving_average(m, history)[:-1]]) if len(m) else m
    recent = np.where(np.isfinite(recent), recent, 0.0)
    level = np.maximum(recent - m, 0.0) / (recent + floor)  # NaN where motion_t is NaN
    return causal_moving_average(level, window)
