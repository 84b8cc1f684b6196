"""Optical-flow predictors: ``flow`` warps x_{t-1} by the DIS flow from x_{t-1} to x_{t-2},
reversed; ``flow-splat`` moves each pixel forward by its own flow (occlusion-aware).
"""

from __future__ import annotations

import functools

import cv2
import numpy as np

from cornermine.errors import UsageError
from cornermine.predict.base import WindowPredictor


@functools.lru_cache(maxsize=8)
def pixel_grid(h: int, w: int) -> np.ndarray:
    """(2, h, w) float32 row and column index of every pixel, read-only (built once per size)."""
    grid = np.mgrid[0:h, 0:w].astype(np.float32)
    grid.setflags(write=False)
    return grid


class FlowPredictor(WindowPredictor):
    """``--predictor flow``: constant-velocity extrapolation by dense optical flow.

    DIS flow from x_{t-1} back to x_{t-2} tells, for each pixel q of x_{t-1},
    where it came from: q + f(q). Assuming each pixel keeps its velocity, the
    pixel at q in x_t comes from q + f(q) in x_{t-1}, so x_hat_t is x_{t-1}
    backward-warped by f (bilinear, borders replicated). That reads the flow at
    the pixel's position in x_{t-1}, not at its source: along the leading edge of
    a moving object, x_hat_t keeps the background that the object covers by now.
    ``splat_predictions`` holds the occlusion-aware alternative of every call
    (:func:`splat_flow`, no extra DIS call), which ``--predictor flow-splat``
    uses as its prediction and the scan scores as ``eps_prime_splat``.
    """

    name = "flow"
    fingerprint = "flow-dis-medium-v1"

    def __init__(self, splat: bool = True) -> None:
        # splat=False: no splat_predictions (a flow inside a learned predictor, which reads
        # only the flows and the backward prediction; saves the splat's time per window)
        self._splat = splat
        self._dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
        # (B, H, W, 2) float32 flows of the last predict call, flows[k] from x_{t-1} back
        # to x_{t-2} of window k; --seg-every reuses them to carry class maps (relevance/keyframes.py).
        self.flows: np.ndarray | None = None
        # (B, H, W) float32: x_{t-1} warped by the forward-splatted flow, same windows.
        self.splat_predictions: np.ndarray | None = None

    def _base_grid(self, h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
        ys, xs = pixel_grid(h, w)
        return xs, ys

    def predict(self, windows: np.ndarray) -> np.ndarray:
        if windows.shape[1] < 2:
            raise UsageError("--predictor flow needs --history of at least 2")
        b, _, h, w = windows.shape
        out = np.empty((b, h, w), dtype=np.float32)
        self.flows = np.empty((b, h, w, 2), dtype=np.float32)
        self.splat_predictions = np.empty((b, h, w), dtype=np.float32) if self._splat else None
        for k in range(b):
            prev2 = np.ascontiguousarray(windows[k, -2], dtype=np.uint8)
            prev1 = np.ascontiguousarray(windows[k, -1], dtype=np.uint8)
            back = self.flows[k] = self._dis.calc(prev1, prev2, None)  # flow t-1 -> t-2
            out[k] = self.warp(prev1, back)
            if self._splat:
                self.splat_predictions[k] = self.warp(prev1, splat_flow(back))
        return out

    def forecast(self, windows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """(x_hat, flows, splat prediction) of ``windows``: the scan scores the splat
        prediction as ``eps_prime_splat`` and reuses the flows for keyframes and relevance."""
        x_hat = self.predict(windows)
        return x_hat, self.flows, self.splat_predictions

    def warp(self, frame: np.ndarray, flow: np.ndarray) -> np.ndarray:
        """frame (H, W) uint8 sampled at q + flow(q) (bilinear, borders replicated) -> (H, W) uint8.

        ``warp(x_{t-1}, flows[k])`` is the prediction; ``warp(x_{t-2}, flows[k])``
        reconstructs x_{t-1}, which tells how well the flow explains the last step.
        """
        xs, ys = self._base_grid(*frame.shape)
        return cv2.remap(frame, xs + flow[..., 0], ys + flow[..., 1],
                         interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


class SplatFlowPredictor(FlowPredictor):
    """``--predictor flow-splat``: the same DIS flow, extrapolated occlusion-aware
    (:func:`splat_flow`), so an object moving at constant velocity, large vehicles
    passing close included, is predicted where it is now."""

    name = "flow-splat"
    fingerprint = "flow-dis-medium-splat-v1"

    def predict(self, windows: np.ndarray) -> np.ndarray:
        super().predict(windows)
        return self.splat_predictions


def build_flow(path: str, cfg) -> FlowPredictor:
    """``--predictor flow`` (the registry's builder): needs two frames of history."""
    if cfg.history < 2:
        raise UsageError("--predictor flow needs --history of at least 2")
    return FlowPredictor()


def build_flow_splat(path: str, cfg) -> SplatFlowPredictor:
    """``--predictor flow-splat`` (the registry's builder): needs two frames of history."""
    if cfg.history < 2:
        raise UsageError("--predictor flow-splat needs --history of at least 2")
    return SplatFlowPredictor()


SPLAT_MOTION_STEPS = 64  # displacements are ranked in 1/64 px (uint16: up to 1,024 px)


def splat_flow(back: np.ndarray) -> np.ndarray:
    """The constant-velocity flow of frame t, by forward splatting the flow of frame t-1.

    back: (H, W, 2) float32 (dx, dy) pixels, flow from x_{t-1} back to x_{t-2}: pixel q
    of x_{t-1} moved by -back(q) in the last step, so at t it lies at q - back(q).
    Returns (H, W, 2) float32: for each pixel p of x_t, back(q) of the pixel q that
    lands there (q - back(q) rounded to the nearest pixel), so that sampling x_{t-1} at
    p + result(p) moves every pixel forward by its own motion. Where several land, the
    one with the largest displacement wins (the nearer, occluding object; ties: the
    later pixel in row-major order). Where none lands (background that the object
    uncovers, which no earlier frame shows either), back(p) is kept: there the result
    is the plain backward flow.
    """
    h, w = back.shape[:2]
    back = np.ascontiguousarray(back, dtype=np.float32)
    tx = np.rint(np.arange(w, dtype=np.float32)[None, :] - back[..., 0]).astype(np.int32).ravel()
    ty = np.rint(np.arange(h, dtype=np.float32)[:, None] - back[..., 1]).astype(np.int32).ravel()
    inside = np.flatnonzero((tx >= 0) & (tx < w) & (ty >= 0) & (ty < h))
    motion = np.sqrt(back[..., 0] ** 2 + back[..., 1] ** 2).ravel()[inside]
    ranked = np.minimum(motion * SPLAT_MOTION_STEPS, np.iinfo(np.uint16).max).astype(np.uint16)
    order = inside[np.argsort(ranked, kind="stable")]  # radix sort; later writes win
    source = np.arange(h * w, dtype=np.int32)
    source[(ty * w + tx)[order]] = order
    # gather (dx, dy) pairs as one complex64 each: one indexed read per pixel, not two
    return np.take(back.view(np.complex64).ravel(), source).view(np.float32).reshape(h, w, 2)
