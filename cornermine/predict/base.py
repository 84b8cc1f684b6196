"""The predictor protocol, the history windows and the ``last`` predictor.

A predictor is anything with ``name``, ``fingerprint`` and ``open_stream``; see
:class:`Predictor`. A stream holds one video's state: the window predictors keep the last
n frames in :class:`HistoryWindows` and map each window with ``predict``; ``prednet:PATH``
keeps its recurrent state. ``Stream.push`` returns a :class:`Prediction`: the predicted
frames and, for the flow predictors, the flows and the splat prediction that scoring and
relevance reuse.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np


class Stream(Protocol):
    """One video's predictor state; chunks are pushed in order, none skipped."""

    def push(self, grey: np.ndarray,
             wanted: np.ndarray | None = None) -> Prediction:
        """grey (N, H, W) uint8 -> :class:`Prediction` (positions (M,) int64, x_hat (M, H, W)
        float32 0-255, and the flows where the predictor computed them).

        Positions index the chunk's frames that have n predecessors and are
        ``wanted`` ((N,) bool; None = all). A chunk must be pushed even when
        nothing in it is wanted, so that the state stays that of the video.
        """
        ...


class Prediction(tuple):
    """What a stream's ``push`` returns: the pair ``(positions, x_hat)``, which unpacks as
    such, carrying what the predictor computed on the way for scoring and relevance to
    reuse.

    positions: (M,) int64 chunk indices of the predicted frames; x_hat: (M, H, W) float32
    0-255; flows: (M, H, W, 2) float32 flows from x_{t-1} back to x_{t-2} (the flow
    predictors) or None; splat: (M, H, W) float32 occlusion-aware prediction or None.
    """

    def __new__(cls, positions: np.ndarray, x_hat: np.ndarray, flows: np.ndarray | None = None,
                splat: np.ndarray | None = None) -> Prediction:
        self = super().__new__(cls, (positions, x_hat))
        self.flows, self.splat = flows, splat
        return self

    @property
    def positions(self) -> np.ndarray:
        return self[0]

    @property
    def x_hat(self) -> np.ndarray:
        return self[1]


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

    def forecast(self, windows: np.ndarray) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """(x_hat, flows or None, splat prediction or None) of ``windows`` (see
        :class:`Prediction`); predictors without optical flow return ``predict``'s alone."""
        return self.predict(windows), None, None

    def open_stream(self, n: int) -> WindowStream:
        return WindowStream(self, n)


class WindowStream:
    """The stream of a :class:`WindowPredictor`: history windows, then ``predict``."""

    def __init__(self, predictor: WindowPredictor, n: int) -> None:
        self.predictor = predictor
        self.history = HistoryWindows(n)

    def push(self, grey: np.ndarray, wanted: np.ndarray | None = None) -> Prediction:
        windows, pos = self.history.push(grey)
        if wanted is not None:
            keep = wanted[pos]
            windows, pos = windows[keep], pos[keep]
        if not len(pos):
            return Prediction(pos, np.empty((0,) + grey.shape[1:], dtype=np.float32))
        return Prediction(pos, *self.predictor.forecast(windows))


class LastFramePredictor(WindowPredictor):
    """``--predictor last``: x_hat_t = x_{t-1}."""

    name = "last"
    fingerprint = "last"

    def predict(self, windows: np.ndarray) -> np.ndarray:
        return windows[:, -1].astype(np.float32)


def build_last(path: str, cfg) -> LastFramePredictor:
    """``--predictor last`` (the registry's builder; cfg and path are not needed)."""
    return LastFramePredictor()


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
