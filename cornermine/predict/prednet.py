"""PredNet, the paper's other predictor (Table II).

Paper: Lotter, Kreiman, Cox, "Deep Predictive Coding Networks for Video
Prediction and Unsupervised Learning", ICLR 2017 (arXiv:1605.08104); used by
Bolte et al. (IEEE IV 2019, section V.C) "with the standard architecture and
training protocol".

A stack of L layers. Layer l holds a target A_l, a prediction Â_l, a
representation R_l (a convolutional LSTM) and an error E_l = [ReLU(A_l - Â_l),
ReLU(Â_l - A_l)]. Per time step the R units are updated top-down (R_l sees its
own last state, its last error and the upsampled new R_{l+1}), then the errors
bottom-up: A_0 is the frame, Â_l = ReLU(conv(R_l)) (Â_0 saturated at the pixel
maximum), A_{l+1} = maxpool(ReLU(conv(E_l))). Â_0 at step t is computed before
x_t is seen, so it is the prediction of frame t from frames 0..t-1.

The ``paper`` preset is Lotter's standard configuration: 4 layers, stack sizes
(1, 48, 96, 192) with R sizes equal, 3 x 3 filters everywhere, Keras' hard
sigmoid for the LSTM gates and tanh for the cell. It has 6,909,818 parameters,
exactly Table II's count; with RGB input, stack sizes (3, 48, 96, 192), it would
have 6,915,948, so the paper ran PredNet on greyscale frames, like its AE.

Written for cornermine after the paper (no third-party code). Order: blocks,
model, presets, checkpoint I/O, the scan-time predictor.
"""

from __future__ import annotations

import dataclasses
import logging
import os
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from torch.utils.checkpoint import checkpoint

from cornermine.errors import ModelError, UsageError
from cornermine.models.checkpoint import (
    check_preprocess,
    count_parameters,
    preprocess_dict,
    read_checkpoint,
    save_blob,
)
from cornermine.models.loading import pick_device
from cornermine.models.registry import sha256_file as file_sha256
from cornermine.predict.base import Prediction

log = logging.getLogger(__name__)

CHECKPOINT_FORMAT = "cornermine.prednet/1"
PIXEL_MAX = 1.0  # inputs are scaled to [0, 1]; Â_0 saturates here


# --- blocks -------------------------------------------------------------------------------


def hard_sigmoid(x: torch.Tensor) -> torch.Tensor:
    """Keras' hard sigmoid, clip(0.2 x + 0.5, 0, 1), as in the original PredNet."""
    return torch.clamp(0.2 * x + 0.5, 0.0, 1.0)


class ConvLSTMCell(nn.Module):
    """R_l: gates i, f, o (hard sigmoid) and candidate c (tanh) from one k x k convolution.

    forward(inputs (B, c_in, h, w), (r, c) each (B, c_hidden, h, w)) -> (r', c').
    One convolution with 4 * c_hidden outputs holds the four gate convolutions.
    """

    def __init__(self, c_in: int, c_hidden: int, k: int) -> None:
        super().__init__()
        self.conv = nn.Conv2d(c_in, 4 * c_hidden, k, padding=k // 2)

    def forward(self, inputs: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor]):
        i, f, o, g = self.conv(inputs).chunk(4, dim=1)
        c = hard_sigmoid(f) * state[1] + hard_sigmoid(i) * torch.tanh(g)
        return hard_sigmoid(o) * torch.tanh(c), c


class PredNetLayer(nn.Module):
    """One layer's convolutions: the R cell, Â = ReLU(conv(R)) and, below the top, A_{l+1}."""

    def __init__(self, a: int, r: int, r_above: int, a_above: int, k: int) -> None:
        super().__init__()
        self.cell = ConvLSTMCell(r + 2 * a + r_above, r, k)
        self.a_hat = nn.Conv2d(r, a, k, padding=k // 2)
        self.a_next = nn.Conv2d(2 * a, a_above, k, padding=k // 2) if a_above else None


# --- the model ----------------------------------------------------------------------------


@dataclass(frozen=True)
class PredNetArch:
    """stack_sizes: A/Â channels per layer, [0] = image channels; r_sizes: R channels per layer."""

    preset: str
    stack_sizes: tuple[int, ...]
    r_sizes: tuple[int, ...]
    kernel: int = 3

    def __post_init__(self) -> None:
        if len(self.stack_sizes) < 1 or len(self.stack_sizes) != len(self.r_sizes) or \
                min(self.stack_sizes + self.r_sizes) < 1 or self.kernel % 2 == 0:
            raise UsageError(f"invalid PredNet architecture {self}")

    @property
    def layers(self) -> int:
        return len(self.stack_sizes)

    @property
    def stride(self) -> int:
        """Frame sides must be multiples of this (one 2 x 2 pooling per layer above 0)."""
        return 2 ** (self.layers - 1)

    def to_dict(self) -> dict:
        """Plain types only, so a checkpoint loads with weights_only=True."""
        d = dataclasses.asdict(self)
        d["stack_sizes"], d["r_sizes"] = list(self.stack_sizes), list(self.r_sizes)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> PredNetArch:
        return cls(preset=str(d["preset"]), stack_sizes=tuple(int(s) for s in d["stack_sizes"]),
                   r_sizes=tuple(int(s) for s in d["r_sizes"]), kernel=int(d["kernel"]))


State = list  # per layer [r, c, e]: (B, R_l, h_l, w_l), (B, R_l, h_l, w_l), (B, 2 A_l, h_l, w_l)


class PredNet(nn.Module):
    """The predictive-coding network over greyscale frames on the 0-255 scale.

    ``step`` advances one frame; ``forward`` runs whole sequences from a zero state.
    """

    def __init__(self, arch: PredNetArch) -> None:
        super().__init__()
        self.arch = arch
        a, r, top = arch.stack_sizes, arch.r_sizes, arch.layers - 1
        self.layers = nn.ModuleList(
            PredNetLayer(a[l], r[l], r[l + 1] if l < top else 0, a[l + 1] if l < top else 0,
                         arch.kernel) for l in range(arch.layers))
        for m in self.modules():  # Keras' defaults, as in the original implementation
            if isinstance(m, nn.Conv2d):
                nn.init.xavier_uniform_(m.weight)
                nn.init.zeros_(m.bias)
        # Ours: Â_0 starts mid-grey. With one grey R_0 channel a zero bias often
        # leaves ReLU(conv(R_0)) dead everywhere, and the network never trains.
        nn.init.constant_(self.layers[0].a_hat.bias, 0.5 * PIXEL_MAX)

    def initial_state(self, batch: int, h: int, w: int, device=None) -> State:
        """Zeros for every R, LSTM cell and E; h, w are frame sides (multiples of the stride)."""
        if h % self.arch.stride or w % self.arch.stride:
            raise UsageError(f"PredNet needs frame sides divisible by {self.arch.stride}, "
                             f"got {w}x{h}")
        state = []
        for l in range(self.arch.layers):
            s, rl, al = 2 ** l, self.arch.r_sizes[l], self.arch.stack_sizes[l]
            state.append([torch.zeros(batch, c, h // s, w // s, device=device) for c in (rl, rl, 2 * al)])
        return state

    def step(self, frame: torch.Tensor, state: State):
        """frame (B, 1, H, W) in [0, 1] -> (Â_0 (B, 1, H, W), errors (B, L), new state).

        Â_0 is the prediction of ``frame`` made from the state alone; errors[:, l]
        is the mean of E_l over its units.
        """
        new: State = [None] * self.arch.layers
        r_up = None
        for l in reversed(range(self.arch.layers)):  # R top-down
            r, c, e = state[l]
            parts = [r, e] if r_up is None else [r, e, r_up]
            r, c = self.layers[l].cell(torch.cat(parts, dim=1), (r, c))
            new[l] = [r, c, None]
            r_up = F.interpolate(r, scale_factor=2, mode="nearest") if l else None
        a, prediction, errors = frame, None, []
        for l, layer in enumerate(self.layers):  # E bottom-up
            a_hat = F.relu(layer.a_hat(new[l][0]))
            if l == 0:
                a_hat = torch.clamp(a_hat, max=PIXEL_MAX)
                prediction = a_hat
            e = torch.cat([F.relu(a_hat - a), F.relu(a - a_hat)], dim=1)
            new[l][2] = e
            errors.append(e.mean(dim=(1, 2, 3)))
            if layer.a_next is not None:
                a = F.max_pool2d(F.relu(layer.a_next(e)), 2)
        return prediction, torch.stack(errors, dim=1), new

    def forward(self, frames: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """frames (B, T, H, W) float 0..255 -> (predictions (B, T, H, W) 0..255, errors (B, T, L)).

        predictions[:, t] is made from frames[:, :t]; the one at t = 0 from nothing.
        While gradients are recorded, each time step is checkpointed: autograd keeps only
        the state between steps (R, c, E of every layer) and recomputes a step's gates,
        convolutions and poolings in the backward pass, which is what made training memory
        grow with T x batch x frame size (about 12 GB for batch 4 at 512x256). The
        gradients are the same; a step costs one more forward.
        """
        b, t, h, w = frames.shape
        state = self.initial_state(b, h, w, frames.device)
        keep_graph = torch.is_grad_enabled() and self.training
        preds, errors = [], []
        for k in range(t):
            x = frames[:, k:k + 1] / 255.0
            if keep_graph:
                p, e, state = checkpoint(self.step, x, state, use_reentrant=False)
            else:
                p, e, state = self.step(x, state)
            preds.append(p[:, 0])
            errors.append(e)
        return torch.stack(preds, dim=1) * 255.0, torch.stack(errors, dim=1)


# --- presets ------------------------------------------------------------------------------


# Preset name -> (stack sizes, R sizes). ``paper``: Lotter's standard 4 layers on
# greyscale frames, 6,909,818 parameters (Table II); ``small`` trains on a CPU.
PRESETS: dict[str, tuple[tuple[int, ...], tuple[int, ...]]] = {
    "paper": ((1, 48, 96, 192), (1, 48, 96, 192)),
    "small": ((1, 16, 32, 64), (1, 16, 32, 64)),
    "tiny": ((1, 4, 8), (1, 4, 8)),  # for tests only
}


def make_arch(preset: str) -> PredNetArch:
    """The architecture of ``preset`` ("paper", "small" or "tiny")."""
    if preset not in PRESETS:
        raise UsageError(f"unknown --preset {preset!r} for prednet; choose {', '.join(PRESETS)}")
    stacks, r_sizes = PRESETS[preset]
    return PredNetArch(preset, stacks, r_sizes)


def check_size(size: tuple[int, int], arch: PredNetArch) -> None:
    """(W, H) must be multiples of the architecture's stride (8 for 4 layers)."""
    if size[0] % arch.stride or size[1] % arch.stride:
        raise UsageError(f"prednet --preset {arch.preset} needs --size with sides divisible by "
                         f"{arch.stride}, got {size[0]}x{size[1]}")


# --- checkpoints --------------------------------------------------------------------------


def save_checkpoint(path: str | os.PathLike, arch: PredNetArch, preprocess: dict,
                    model: PredNet, extra: dict) -> None:
    """Write weights, architecture, preprocessing (``checkpoint.preprocess_dict``) and ``extra``."""
    save_blob(path, {"format": CHECKPOINT_FORMAT, "arch": arch.to_dict(),
                     "preprocess": preprocess, "model": model.state_dict(), **extra})


def build_model(blob: dict, path: str | os.PathLike = "<checkpoint>") -> PredNet:
    """Rebuild the network from a checkpoint and load its weights strictly."""
    try:
        model = PredNet(PredNetArch.from_dict(blob["arch"]))
        model.load_state_dict(blob["model"], strict=True)
    except (KeyError, RuntimeError, TypeError, ValueError, UsageError) as e:
        raise ModelError(f"{path}: weights do not match the stored architecture ({e})") from e
    return model


# --- the scan-time predictor --------------------------------------------------------------


class PredNetStream:
    """One video's recurrent state; ``push`` its chunks in order.

    The state after frame t depends on every frame before it, so a chunk size
    never changes a prediction, and a resumed video must replay its committed
    frames (with ``wanted`` False) to rebuild the state.
    """

    def __init__(self, predictor: PredNetPredictor, n: int) -> None:
        self.model, self.device, self.n = predictor.model, predictor.device, n
        self.state: State | None = None
        self.seen = 0  # frames pushed so far

    def push(self, grey: np.ndarray, wanted: np.ndarray | None = None):
        """grey (N, H, W) uint8 -> (positions (M,) int64, x_hat (M, H, W) float32 0-255).

        Positions are the chunk's frames that have n predecessors (as for the
        window predictors) and are ``wanted`` ((N,) bool, None = all).
        """
        if self.state is None:
            self.state = self.model.initial_state(1, *grey.shape[1:], self.device)
        preds = np.empty(grey.shape, dtype=np.float32)
        with torch.inference_mode():
            x = torch.from_numpy(np.ascontiguousarray(grey)).to(self.device, torch.float32)
            for k in range(len(grey)):
                p, _, self.state = self.model.step(x[k][None, None] / 255.0, self.state)
                preds[k] = (p[0, 0] * 255.0).cpu().numpy()
        pos = np.arange(max(0, self.n - self.seen), len(grey))
        self.seen += len(grey)
        if wanted is not None:
            pos = pos[wanted[pos]]
        return Prediction(pos, preds[pos])


class PredNetPredictor:
    """``--predictor prednet:PATH``: the trained network, one recurrent state per video.

    ``fingerprint`` is ``prednet-`` plus the first 16 hex chars of the file's sha256.
    """

    name = "prednet"

    def __init__(self, model: PredNet, sha256: str, device: torch.device) -> None:
        self.model = model.to(device).eval()
        self.device = device
        self.sha256 = sha256
        self.fingerprint = f"prednet-{sha256[:16]}"

    def open_stream(self, n: int) -> PredNetStream:
        """A fresh state for the next video; the first n frames get no prediction."""
        return PredNetStream(self, n)


def load_predictor(path: str | os.PathLike, cfg) -> PredNetPredictor:
    """The predictor for a scan with ``cfg`` (a ScanConfig); ModelError on any mismatch."""
    blob = read_checkpoint(path, CHECKPOINT_FORMAT)
    wanted = preprocess_dict(cfg.size, cfg.history, cfg.fps, cfg.image_fps)
    check_preprocess(blob.get("preprocess", {}), wanted, path)
    model = build_model(blob, path)
    log.info("loaded predictor %s (prednet %s, %d parameters)", path, model.arch.preset,
             count_parameters(model))
    return PredNetPredictor(model, file_sha256(path), pick_device(cfg.device))
