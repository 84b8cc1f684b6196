"""How a chunk is segmented by a network (:class:`NetSegmenter`).

Each frame is resized to the network size with ``cv2.INTER_LINEAR`` on uint8 RGB, scaled to
[0, 1] and normalised with the model's mean/std. For each scale of ``--seg-scales`` the
network input is ``seg_size * scale`` (rounded to multiples of 16). The logits are brought
to the analysis size by an antialiased bilinear resize ("score averaging", not
nearest-neighbour on labels); with several scales the per-scale softmax probabilities at
the analysis size are summed. Then the argmax over the model's outputs is taken and the
class map turns output indices into trainIds (ESPNetv2's index 19, background, becomes 255).

A network that also hands over one level of its features (``feature_level``: its runner
returns (logits, features) from one call) gives them from the first of the scales, as they
come out (float32, no resize): :meth:`NetSegmenter.segment_features`.

Where the network's output is the analysis size and one scale runs (the default, 512x256 at
512x256), an exported runtime computes the argmax and the relevant-class probability inside
its compiled graph (``post``, :mod:`cornermine.models.postprocess`), so the logits never
reach Python; the class maps are the same, the probability agrees to float rounding (the
softmax's order of operations). Any other request (another output size, other relevant
classes, the scores themselves) runs the logits network, compiled on first use.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import torch
import torch.nn.functional as F

from cornermine.errors import ModelError
from cornermine.segment.base import (
    IMAGENET_MEAN,
    IMAGENET_STD,
    INPUT_ROUNDING,
    preprocess,
    resize_frames,
)
from cornermine.segment.scores import labels_and_relevant_probability


class NetSegmenter:
    """Any network that maps normalised RGB to per-class logits, run in micro-batches.

    run: (n, 3, h, w) float32 on ``device`` -> (n, C, h', w') float32 logits; with
    ``feature_level`` set, -> (logits, (n, C_f, h_f, w_f) float32 features of that level).
    class_ids: trainId (or 255) for each of the C outputs.
    seg_size: (w, h) network input at scale 1; scales: multi-scale factors.
    """

    def __init__(self, run: Callable[[torch.Tensor], torch.Tensor], *, name: str, fingerprint: str,
                 class_ids: Sequence[int], seg_size: tuple[int, int], scales: Sequence[float] = (1.0,),
                 mean: Sequence[float] = IMAGENET_MEAN, std: Sequence[float] = IMAGENET_STD,
                 device: torch.device | str = "cpu", max_batch: int = 4,
                 align_corners: bool = False, feature_level: str | None = None) -> None:
        self.run = run
        self.feature_level = feature_level  # None: run gives logits only
        self.align_corners = align_corners  # when upsampling logits (as the network would)
        self.name = name
        self.fingerprint = fingerprint
        self.seg_size = tuple(seg_size)
        self.scales = tuple(scales)
        self.mean, self.std = tuple(mean), tuple(std)
        self.device = torch.device(device)
        self.max_batch = max(1, int(max_batch))
        self.lut = np.asarray(class_ids, dtype=np.uint8)  # output index -> trainId / 255
        self.num_outputs = len(class_ids)
        # (n, 3, h, w) -> ((n, h, w) uint8 output index, (n, h, w) float32 probability of
        # post_relevant[, features]), for one scale at the network's input size; None: none
        self.post: Callable | None = None
        self.post_relevant: frozenset[int] = frozenset()

    def input_sizes(self) -> list[tuple[int, int]]:
        """Network input (w, h) per scale; scaled sizes are rounded to multiples of 16."""
        w, h = self.seg_size
        out = []
        for s in self.scales:
            if s == 1.0:
                out.append((w, h))
            else:
                out.append((max(INPUT_ROUNDING, round(w * s / INPUT_ROUNDING) * INPUT_ROUNDING),
                            max(INPUT_ROUNDING, round(h * s / INPUT_ROUNDING) * INPUT_ROUNDING)))
        return out

    def network_frames(self, frames_rgb: np.ndarray) -> np.ndarray:
        """(N, h, w, 3) uint8: the frames as the network's input resize makes them, for a scan
        to hold instead of the source frames (segmenting them gives the same maps: the resize
        is then a no-op). Unchanged with several scales (each resizes from the source) or where
        the network input has as many pixels as the source or more."""
        sizes = self.input_sizes()
        if len(sizes) != 1 or sizes[0][0] * sizes[0][1] >= frames_rgb.shape[1] * frames_rgb.shape[2]:
            return frames_rgb
        return resize_frames(frames_rgb, sizes[0])

    def scores(self, frames_rgb: np.ndarray, out_hw: tuple[int, int]) -> torch.Tensor:
        """(n, C, out_h, out_w) float32 scores: logits for one scale, summed softmax for several."""
        return self._scores_and_features(frames_rgb, out_hw)[0]

    @torch.inference_mode()
    def _scores_and_features(self, frames_rgb: np.ndarray, out_hw: tuple[int, int]
                             ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """(:meth:`scores`, (n, C_f, h_f, w_f) features of the first scale or None)."""
        total = features = None
        for size in self.input_sizes():
            x = preprocess(frames_rgb, size, self.mean, self.std, self.device)
            y = self.run(x)
            if self.feature_level is not None:
                y, f = y
                features = f if features is None else features
            if y.ndim != 4 or y.shape[1] != self.num_outputs:
                raise ModelError(f"{self.name} returned shape {tuple(y.shape)}, expected "
                                 f"(N, {self.num_outputs}, H, W)")
            if tuple(y.shape[-2:]) != tuple(out_hw):
                shrink = y.shape[-2] > out_hw[0] or y.shape[-1] > out_hw[1]
                y = F.interpolate(y, size=out_hw, mode="bilinear", antialias=shrink,
                                  align_corners=self.align_corners and not shrink)
            if len(self.scales) > 1:
                y = torch.softmax(y, dim=1)
            total = y if total is None else total + y
        return total, features

    def segment(self, frames_rgb: np.ndarray, out_hw: tuple[int, int]) -> np.ndarray:
        """(N, H, W, 3) uint8 RGB -> (N, out_h, out_w) uint8 trainIds, 255 = void."""
        return self.segment_soft(frames_rgb, out_hw, None)[0]

    def segment_soft(self, frames_rgb: np.ndarray, out_hw: tuple[int, int],
                     relevant_ids: Sequence[int] | None) -> tuple[np.ndarray, np.ndarray | None]:
        """(trainIds as :meth:`segment`, (N, out_h, out_w) float32 probability that the pixel
        is of one of ``relevant_ids``, from the same scores; None when relevant_ids is None).

        The probability is the softmax over all outputs of the logits at the analysis size
        (for several scales: the mean of their softmax maps), summed over the relevant outputs.
        """
        return self.segment_features(frames_rgb, out_hw, relevant_ids)[:2]

    def segment_features(self, frames_rgb: np.ndarray, out_hw: tuple[int, int],
                         relevant_ids: Sequence[int] | None
                         ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """(as :meth:`segment_soft`, (N, h_f, w_f, C_f) float32 channels-last features of
        ``feature_level`` from the same network calls, or None without a feature level)."""
        if self._post_fits(out_hw, relevant_ids):
            return self._post_processed(frames_rgb, out_hw, relevant_ids is not None)
        n = len(frames_rgb)
        out = np.empty((n, *out_hw), dtype=np.uint8)
        prob = None if relevant_ids is None else np.empty((n, *out_hw), dtype=np.float32)
        feats = None
        rel = np.isin(self.lut, list(relevant_ids or ()))
        for i in range(0, n, self.max_batch):
            scores, f = self._scores_and_features(frames_rgb[i:i + self.max_batch], out_hw)
            if f is not None:
                if feats is None:
                    feats = np.empty((n, *f.shape[2:], f.shape[1]), dtype=np.float32)
                feats[i:i + len(f)] = f.permute(0, 2, 3, 1).float().cpu().numpy()
            if scores.device.type != "cpu" and prob is None:  # the device's argmax is fast
                idx, soft = scores.argmax(dim=1).cpu().numpy(), None
            else:
                idx, soft = labels_and_relevant_probability(
                    scores.float().cpu().numpy(), None if prob is None else rel,
                    logits=len(self.scales) == 1, n_summed=len(self.scales))
            out[i:i + len(idx)] = self.lut[idx]
            if prob is not None:
                prob[i:i + len(idx)] = soft
        return out, prob, feats

    def _post_fits(self, out_hw: tuple[int, int], relevant_ids: Sequence[int] | None) -> bool:
        """Whether :attr:`post` gives what is asked: one scale whose network output is
        ``out_hw``, and the relevant classes it was compiled for (or none asked)."""
        w, h = self.seg_size
        return (self.post is not None and len(self.scales) == 1 and self.scales[0] == 1.0
                and tuple(out_hw) == (h, w)
                and (relevant_ids is None or frozenset(relevant_ids) == self.post_relevant))

    @torch.inference_mode()
    def _post_processed(self, frames_rgb: np.ndarray, out_hw: tuple[int, int], soft: bool
                        ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """:meth:`segment_features` from the post-processed network (:attr:`post`)."""
        n = len(frames_rgb)
        out = np.empty((n, *out_hw), dtype=np.uint8)
        prob = np.empty((n, *out_hw), dtype=np.float32) if soft else None
        feats = None
        for i in range(0, n, self.max_batch):
            x = preprocess(frames_rgb[i:i + self.max_batch], self.seg_size, self.mean, self.std,
                           self.device)
            got = self.post(x)
            idx = got[0].cpu().numpy()
            if idx.shape != (len(x), *out_hw):
                raise ModelError(f"{self.name} post-processed to shape {idx.shape}, expected "
                                 f"({len(x)}, {out_hw[0]}, {out_hw[1]})")
            out[i:i + len(idx)] = self.lut[idx]
            if prob is not None:
                prob[i:i + len(idx)] = got[1].float().cpu().numpy()
            if self.feature_level is not None:
                f = got[2]
                if feats is None:
                    feats = np.empty((n, *f.shape[2:], f.shape[1]), dtype=np.float32)
                feats[i:i + len(f)] = f.permute(0, 2, 3, 1).float().cpu().numpy()
        return out, prob, feats
