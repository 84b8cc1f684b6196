"""Predictors: the n previous frames -> a prediction x_hat_t of the current one.

A predictor is anything with ``name``, ``fingerprint`` and ``open_stream``;
see :class:`Predictor`. A stream holds one video's state: the window
predictors (``last``, ``flow``, ``flow-splat``, ``ae:PATH``, the paper's
predictive autoencoder, ``flowres:PATH``, a learned residual over ``flow``) keep the last
n frames in :class:`HistoryWindows` and map each window with ``predict``;
``prednet:PATH`` keeps its recurrent state.
``build_predictor`` turns a ``--predictor`` spec into a predictor.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Protocol

import cv2
import numpy as np

from .config import ScanConfig
from .errors import UsageError
from .relevance import pixel_grid


class Stream(Protocol):
    """One video's predictor state; chunks are pushed in order, none skipped."""

    def push(self, grey: np.ndarray,
             wanted: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """grey (N, H, W) uint8 -> (positions (M,) int64, x_hat (M, H, W) float32 0-255).

        Positions index the chunk's frames that have n predecessors and are
        ``wanted`` ((N,) bool; None = all). A chunk must be pushed even when
        nothing in it is wanted, so that the state stays that of the video.
        """
        ...


class Predictor(Protocol):
    """``name`` and ``fingerprint`` are recorded in every score table."""

    name: str
    fingerprint: str

    def open_stream(self, n: int) -> Stream:
        """A fresh state for the next video; its first n frames get no prediction."""
        ...


class WindowPredictor:
    """Base of predictors that map each window of n previous frames on its own."""

    def predict(self, windows: np.ndarray) -> np.ndarray:
        """windows: (B, n, H, W) uint8 grey, oldest first -> (B, H, W) float32, 0-255."""
        raise NotImplementedError

    def open_stream(self, n: int) -> "WindowStream":
        return WindowStream(self, n)


class WindowStream:
    """The stream of a :class:`WindowPredictor`: history windows, then ``predict``."""

    def __init__(self, predictor: WindowPredictor, n: int) -> None:
        self.predictor = predictor
        self.history = HistoryWindows(n)

    def push(self, grey: np.ndarray,
             wanted: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        windows, pos = self.history.push(grey)
        if wanted is not None:
            keep = wanted[pos]
            windows, pos = windows[keep], pos[keep]
        if not len(pos):
            return pos, np.empty((0,) + grey.shape[1:], dtype=np.float32)
        return pos, self.predictor.predict(windows)


class LastFramePredictor(WindowPredictor):
    """``--predictor last``: x_hat_t = x_{t-1}."""

    name = "last"
    fingerprint = "last"

    def predict(self, windows: np.ndarray) -> np.ndarray:
        return windows[:, -1].astype(np.float32)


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
        # to x_{t-2} of window k; --seg-every reuses them to carry class maps (keyframes.py).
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


def _last(cfg: ScanConfig, path: str) -> Predictor:
    return LastFramePredictor()


def _flow(cfg: ScanConfig, path: str) -> Predictor:
    if cfg.history < 2:
        raise UsageError("--predictor flow needs --history of at least 2")
    return FlowPredictor()


def _flow_splat(cfg: ScanConfig, path: str) -> Predictor:
    if cfg.history < 2:
        raise UsageError("--predictor flow-splat needs --history of at least 2")
    return SplatFlowPredictor()


def _ae(cfg: ScanConfig, path: str) -> Predictor:
    from .models.predae import load_predictor  # torch loads only when asked for

    return load_predictor(path, cfg)


def _prednet(cfg: ScanConfig, path: str) -> Predictor:
    from .models.prednet import load_predictor

    return load_predictor(path, cfg)


def _flowres(cfg: ScanConfig, path: str) -> Predictor:
    from .models.flowres import load_predictor

    return load_predictor(path, cfg)


@dataclass(frozen=True)
class PredictorKind:
    """One ``--predictor`` kind: how to build it from (config, model path), a help line,
    whether the spec names a model file (``kind:PATH``), the analysis-size rule (both
    sides of ``--size`` multiples of ``size_multiple`` pixels) and, for a learned
    predictor, its training recipe (imported only when training)."""

    build: Callable[[ScanConfig, str], Predictor]
    help: str
    takes_model: bool = False
    size_multiple: int = 1
    recipe: str | None = None  # "module:Class" that `cornermine train --arch KIND` runs

    def spec(self, kind: str) -> str:
        return f"{kind}:PATH" if self.takes_model else kind


# The registry: a new predictor is one class (in its own module) and one line here.
PREDICTORS: dict[str, PredictorKind] = {
    "last": PredictorKind(_last, "the previous frame"),
    "flow": PredictorKind(_flow, "the previous frame moved on by DIS optical flow (constant velocity)"),
    "flow-splat": PredictorKind(_flow_splat, "the same flow, each pixel moved forward by its own motion "
                                "(occlusion-aware: the nearer, faster pixel wins)"),
    "ae": PredictorKind(_ae, "the paper's predictive autoencoder (cornermine train)", True, 8,
                        "cornermine.training.run:AERecipe"),
    # PredNet's size rule (sides divisible by 2^(layers-1)) depends on the checkpoint: checked on load.
    "prednet": PredictorKind(_prednet, "PredNet (cornermine train --arch prednet)", True,
                             recipe="cornermine.training.prednet:PredNetRecipe"),
    "flowres": PredictorKind(_flowres, "a learned residual over the flow prediction "
                             "(cornermine train --arch flowres)", True, 8,
                             "cornermine.training.flowres:FlowResRecipe"),
}


def predictor_specs() -> str:
    """The ``--predictor`` choices as help and errors spell them: ``last | flow | ae:PATH ...``."""
    return " | ".join(k.spec(name) for name, k in PREDICTORS.items())


def learned_kinds() -> tuple[str, ...]:
    """The predictor kinds that ``cornermine train --arch`` can train."""
    return tuple(name for name, k in PREDICTORS.items() if k.recipe)


def build_predictor(cfg: ScanConfig) -> Predictor:
    """Turn ``cfg.predictor`` into a predictor; a model file is checked against cfg."""
    name, colon, path = cfg.predictor.partition(":")
    kind = PREDICTORS.get(name)
    if kind is None or kind.takes_model != bool(colon and path):
        raise UsageError(f"unknown --predictor {cfg.predictor!r}; choose {predictor_specs()}")
    w, h = cfg.size
    if w % kind.size_multiple or h % kind.size_multiple:
        raise UsageError(f"--predictor {name} needs --size with sides divisible by "
                         f"{kind.size_multiple}, got {w}x{h}")
    return kind.build(cfg, path)


class HistoryWindows:
    """The sliding history of n frames, carried across chunks of one video.

    ``push`` takes the next chunk of grey frames and returns, for every frame
    of that chunk that already has n predecessors, its window of those n
    previous frames. The first n frames of a video get none.
    """

    def __init__(self, n: int) -> None:
        self.n = n
        self._tail: np.ndarray | None = None

    def push(self, grey: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """grey: (N, H, W) uint8 -> (windows (M, n, H, W) uint8, positions (M,) int64).

        ``positions`` index the frames of this chunk that the windows predict.
        """
        seq = grey if self._tail is None else np.concatenate([self._tail, grey])
        offset = len(seq) - len(grey)  # frames carried over from earlier chunks
        targets = np.arange(max(self.n, offset), len(seq))
        if len(targets):
            view = np.lib.stride_tricks.sliding_window_view(seq, self.n, axis=0)
            # view[s] holds seq[s:s+n] with the frame axis last; move it to axis 1.
            windows = np.ascontiguousarray(np.moveaxis(view[targets - self.n], -1, 1))
        else:
            windows = np.empty((0, self.n) + grey.shape[1:], dtype=grey.dtype)
        self._tail = seq[-self.n:].copy()
        return windows, targets - offset
