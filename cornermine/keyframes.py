"""``--seg-every K``: segment every K-th scored frame, carry the class map to the frames between.

Within each decoded chunk the scored frames are numbered 0, 1, 2, ...; frames 0, K, 2K, ...
are *keyframes* and go through the segmenter. Every other frame t takes the class map of
frame t-1, remapped by the dense optical flow from x_t back to x_{t-1} (DIS, OpenCV's
``medium`` preset, on the analysis-size grey frames) with nearest-neighbour sampling, so
labels stay labels. Keyframes restart at every chunk, so a chunk's class maps depend on that
chunk alone: a resumed scan (which restarts at a chunk boundary) and an uninterrupted one
give identical maps. ``--batch`` therefore changes where keyframes fall and, with K > 1,
enters the config hash.

The flow x_t -> x_{t-1} is exactly what the ``flow`` predictor computes to predict frame
t+1, so with that predictor it is reused (:attr:`cornermine.predict.FlowPredictor.flows`);
only the last frame of a chunk, or every frame with another predictor, costs one DIS call.
"""

from __future__ import annotations

import cv2
import numpy as np

DIS_PRESET = cv2.DISOPTICAL_FLOW_PRESET_MEDIUM  # the flow predictor's; see its fingerprint


def propagate(labels: np.ndarray, flow: np.ndarray) -> np.ndarray:
    """Carry a class map one frame forward.

    labels: (H, W) uint8 trainIds of frame t-1. flow: (H, W, 2) float32, for each pixel q
    of frame t the offset (dx, dy) to where it was in frame t-1 (DIS from x_t to x_{t-1}).
    Returns (H, W) uint8: labels[q + flow(q)], nearest neighbour, borders replicated.
    """
    h, w = labels.shape
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    return cv2.remap(labels, xs + flow[..., 0], ys + flow[..., 1], interpolation=cv2.INTER_NEAREST,
                     borderMode=cv2.BORDER_REPLICATE)


class Keyframes:
    """Class maps of a chunk's scored frames with the segmenter run on keyframes only.

    every: K >= 1 (1 segments every frame, as the paper does).
    """

    def __init__(self, every: int) -> None:
        self.every = max(1, int(every))
        self._dis = cv2.DISOpticalFlow_create(DIS_PRESET)

    def flow_back(self, cur: np.ndarray, prev: np.ndarray) -> np.ndarray:
        """(H, W, 2) float32 DIS flow from grey frame ``cur`` back to ``prev`` (both uint8)."""
        return self._dis.calc(np.ascontiguousarray(cur), np.ascontiguousarray(prev), None)

    def maps(self, segmenter, rgb: np.ndarray, grey: np.ndarray, pos: np.ndarray,
             out_hw: tuple[int, int], predictor_flows: np.ndarray | None = None
             ) -> tuple[np.ndarray | None, np.ndarray]:
        """(class maps (M, h, w) uint8 or None, computed (M,) bool) for the frames at ``pos``.

        rgb: (N, H, W, 3) uint8 chunk at source size; grey: (N, h, w) uint8 at the analysis
        size; pos: (M,) increasing chunk positions of the scored frames.
        predictor_flows: (M, h, w, 2) the flow predictor's flows for the same frames
        (``flows[j]`` goes from x at pos[j]-1 back to pos[j]-2), or None.
        ``computed[i]`` is True where the segmenter ran, False where the map was carried.
        """
        m = len(pos)
        key = np.zeros(m, dtype=bool)
        key[:: self.every] = True
        gaps = np.flatnonzero(np.diff(pos) != 1) + 1  # a non-consecutive frame starts afresh
        key[gaps] = True
        if self.every == 1 or segmenter.name == "none":
            return segmenter.segment(rgb[pos], out_hw), np.ones(m, dtype=bool)
        seg = segmenter.segment(rgb[pos[key]], out_hw)
        if seg is None:
            return None, np.ones(m, dtype=bool)
        out = np.empty((m, *out_hw), dtype=np.uint8)
        out[key] = seg
        for i in np.flatnonzero(~key):
            # the predictor's flow for frame pos[i]+1 runs from pos[i] back to pos[i]-1
            if predictor_flows is not None and i + 1 < m and pos[i + 1] == pos[i] + 1:
                flow = predictor_flows[i + 1]
            else:
                flow = self.flow_back(grey[pos[i]], grey[pos[i] - 1])
            out[i] = propagate(out[i - 1], flow)
        return out, key
