"""The paper's predictive autoencoder and its patch discriminator.

Paper: Bolte, Bär, Lipinski, Fingscheidt, "Towards Corner Case Detection for
Autonomous Driving", IEEE IV 2019, sections II.B, IV.B and V.C: a feed-forward
convolutional encoder-decoder in the spirit of Hasan et al., "Learning Temporal
Regularity in Video Sequences", CVPR 2016, that maps the n previous greyscale
frames to a prediction x_hat_t, trained with J_G = J_MSE + lambda * J_ADV
against a discriminator made of the same encoder and a patch-wise real /
predicted classifier (one decision per 8 x 8 pixel square).

The paper's figures give no layer table, so the layer sizes here are ours:
the encoder is conv(k1, stride 2) - maxpool(2, 2) - conv(k2) - maxpool(2, 2) -
conv(3), an overall stride of 8; the decoder mirrors it with bilinear
upsampling. ``residual`` (our addition, on by default) adds the last input
frame to the decoder output, lets the last convolution see the input frames at
full resolution, and starts that layer at zero, so an untrained model predicts
exactly ``last``; ``--no-residual`` gives the plain autoencoder.

Written for cornermine; no third-party code. Order: blocks, generator,
discriminator, presets, checkpoint I/O, the scan-time predictor.
"""

from __future__ import annotations

import dataclasses
import logging
import os
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from cornermine.errors import ModelError, UsageError
from cornermine.models.checkpoint import (
    AE_FORMAT,
    check_preprocess,
    count_parameters,
    preprocess_dict,
    read_checkpoint,
    save_blob,
)
from cornermine.models.loading import pick_device
from cornermine.models.registry import sha256_file as file_sha256
from cornermine.predict.base import WindowPredictor

log = logging.getLogger(__name__)

CHECKPOINT_FORMAT = AE_FORMAT
STRIDE = 8  # encoder output stride = discriminator patch side, pixels


# --- architecture description ------------------------------------------------------------


@dataclass(frozen=True)
class PredAEArch:
    """Hyper-parameters of one generator/discriminator pair.

    widths: channels (c1, c2, c3) of the three encoder convolutions.
    k1, k2: kernel sides of the first and second encoder convolution (odd).
    history: n, the number of input frames.
    """

    preset: str
    history: int
    widths: tuple[int, int, int]
    k1: int
    k2: int
    residual: bool = True

    def __post_init__(self) -> None:
        if self.history < 1:
            raise UsageError(f"the predictor needs --history >= 1, got {self.history}")
        if any(w < 1 for w in self.widths) or self.k1 % 2 == 0 or self.k2 % 2 == 0:
            raise UsageError(f"invalid architecture {self}")

    def to_dict(self) -> dict:
        """Plain types only, so a checkpoint loads with weights_only=True."""
        d = dataclasses.asdict(self)
        d["widths"] = list(self.widths)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> PredAEArch:
        return cls(preset=str(d["preset"]), history=int(d["history"]),
                   widths=tuple(int(w) for w in d["widths"]), k1=int(d["k1"]),
                   k2=int(d["k2"]), residual=bool(d["residual"]))


# Preset name -> (widths, k1, k2). ``paper`` has ~7.2 M generator parameters at
# n = 8, the size the paper reports; ``small`` trains in minutes on a CPU.
PRESETS: dict[str, tuple[tuple[int, int, int], int, int]] = {
    "paper": ((128, 256, 432), 11, 5),  # 7,219,169 generator parameters at n = 8
    "small": ((16, 32, 64), 5, 3),
    "tiny": ((4, 8, 8), 3, 3),  # for tests only
}


def make_arch(preset: str, history: int, residual: bool = True) -> PredAEArch:
    """The architecture of ``preset`` ("paper", "small" or "tiny") for n = ``history``."""
    if preset not in PRESETS:
        raise UsageError(f"unknown --preset {preset!r}; choose {', '.join(PRESETS)}")
    widths, k1, k2 = PRESETS[preset]
    return PredAEArch(preset, history, widths, k1, k2, residual)


# --- blocks -------------------------------------------------------------------------------


def _conv(c_in: int, c_out: int, k: int, stride: int = 1) -> nn.Conv2d:
    return nn.Conv2d(c_in, c_out, k, stride=stride, padding=k // 2)


class Encoder(nn.Sequential):
    """(B, c_in, H, W) -> (B, c3, H/8, W/8): conv(k1,2) pool(2,2) conv(k2,1) pool(2,2) conv(3,1)."""

    def __init__(self, c_in: int, arch: PredAEArch) -> None:
        c1, c2, c3 = arch.widths
        super().__init__(
            _conv(c_in, c1, arch.k1, 2), nn.ReLU(inplace=True), nn.MaxPool2d(2, 2),
            _conv(c1, c2, arch.k2), nn.ReLU(inplace=True), nn.MaxPool2d(2, 2),
            _conv(c2, c3, 3), nn.ReLU(inplace=True),
        )


def decoder_body(arch) -> nn.Sequential:
    """(B, c3, H/8, W/8) -> (B, c1, H, W): the encoder mirrored, bilinear x2 upsampling.

    ``arch`` needs ``widths`` and ``k2`` (also used by ``predict.flowres``).
    """
    c1, c2, c3 = arch.widths
    up = lambda: nn.Upsample(scale_factor=2, mode="bilinear", align_corners=False)  # noqa: E731
    return nn.Sequential(
        _conv(c3, c3, 3), nn.ReLU(inplace=True), up(),
        _conv(c3, c2, arch.k2), nn.ReLU(inplace=True), up(),
        _conv(c2, c1, arch.k2), nn.ReLU(inplace=True), up(),
    )


class Decoder(nn.Module):
    """(B, c3, H/8, W/8) -> (B, 1, H, W): the encoder mirrored, bilinear x2 upsampling.

    With ``arch.residual`` the last convolution also sees the inputs at full
    resolution (``skip``, (B, n, H, W): the last frame and its differences to
    the n - 1 older ones), so it can refine fine detail.
    """

    def __init__(self, arch: PredAEArch) -> None:
        super().__init__()
        c1 = arch.widths[0]
        self.body = decoder_body(arch)
        self.head = _conv(c1 + (arch.history if arch.residual else 0), 1, arch.k1)

    def forward(self, z: torch.Tensor, skip: torch.Tensor | None = None) -> torch.Tensor:
        y = self.body(z)
        if skip is not None:
            y = torch.cat([y, skip], dim=1)
        return self.head(y)


# --- the two networks ---------------------------------------------------------------------


class Generator(nn.Module):
    """Predictive autoencoder: n previous frames -> x_hat_t.

    forward: (B, n, H, W) float in 0..255, oldest first -> (B, H, W) float in
    0..255 (not clamped during training). H and W must be multiples of 8.
    """

    def __init__(self, arch: PredAEArch) -> None:
        super().__init__()
        self.arch = arch
        self.encoder = Encoder(arch.history, arch)
        self.decoder = Decoder(arch)
        last = self.decoder.head
        if arch.residual:  # start as the copy-last predictor
            nn.init.zeros_(last.weight)
            nn.init.zeros_(last.bias)
        else:
            nn.init.constant_(last.bias, 0.5)  # mid-grey

    def forward(self, windows: torch.Tensor) -> torch.Tensor:
        x = windows / 255.0
        z = self.encoder(x - 0.5)
        if self.arch.residual:
            last = x[:, -1:]
            skip = torch.cat([last - 0.5, x[:, :-1] - last], dim=1)  # centred frame, differences
            return (self.decoder(z, skip)[:, 0] + last[:, 0]) * 255.0
        return self.decoder(z)[:, 0] * 255.0


class Discriminator(nn.Module):
    """The generator's encoder on one frame, then a 1 x 1 real/predicted classifier.

    forward: (B, H, W) float in 0..255 -> (B, H/8, W/8) logits; > 0 means "real".
    One logit per 8 x 8 patch is the two-class decision {s_real, s_predicted}.
    """

    def __init__(self, arch: PredAEArch) -> None:
        super().__init__()
        self.encoder = Encoder(1, arch)
        self.classifier = nn.Conv2d(arch.widths[2], 1, 1)

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        return self.classifier(self.encoder(frames[:, None] / 255.0 - 0.5))[:, 0]


def check_size(size: tuple[int, int]) -> None:
    """The networks need (W, H) that are multiples of 8 (the patch side)."""
    w, h = size
    if w % STRIDE or h % STRIDE:
        raise UsageError(f"the learned predictor needs --size with sides divisible by {STRIDE}, "
                         f"got {w}x{h}")


def save_checkpoint(path: str | os.PathLike, arch: PredAEArch, preprocess: dict,
                    generator: Generator, discriminator: Discriminator, extra: dict) -> None:
    """Write weights, architecture, preprocessing and ``extra`` (training state) atomically.

    Everything is a tensor or a plain dict/list/str/int/float/bool/None, so
    :func:`read_checkpoint` can use ``torch.load(weights_only=True)``.
    """
    save_blob(path, {"format": CHECKPOINT_FORMAT, "arch": arch.to_dict(),
                     "preprocess": preprocess, "generator": generator.state_dict(),
                     "discriminator": discriminator.state_dict(), **extra})


def build_networks(blob: dict,
                   path: str | os.PathLike = "<checkpoint>") -> tuple[Generator, Discriminator]:
    """Rebuild both networks from a checkpoint and load their weights strictly."""
    try:
        arch = PredAEArch.from_dict(blob["arch"])
        gen, disc = Generator(arch), Discriminator(arch)
        gen.load_state_dict(blob["generator"], strict=True)
        disc.load_state_dict(blob["discriminator"], strict=True)
    except (KeyError, RuntimeError, TypeError, ValueError, UsageError) as e:
        raise ModelError(f"{path}: weights do not match the stored architecture ({e})") from e
    return gen, disc


# --- the scan-time predictor --------------------------------------------------------------



class AEPredictor(WindowPredictor):
    """``--predictor ae:PATH``: the trained generator, run batched in inference mode.

    ``fingerprint`` is ``ae-`` plus the first 16 hex chars of the file's sha256;
    ``sha256`` holds the full digest.
    """

    name = "ae"

    def __init__(self, generator: Generator, sha256: str, device: torch.device,
                 batch: int = 16) -> None:
        self.generator = generator.to(device).eval()
        self.device = device
        self.batch = max(1, batch)
        self.sha256 = sha256
        self.fingerprint = f"ae-{sha256[:16]}"

    def predict(self, windows: np.ndarray) -> np.ndarray:
        """windows: (B, n, H, W) uint8 grey, oldest first -> (B, H, W) float32, 0-255."""
        n = self.generator.arch.history
        if windows.ndim != 4 or windows.shape[1] != n:
            raise UsageError(f"the model expects windows of {n} frames, got shape {windows.shape}")
        out = np.empty((windows.shape[0],) + windows.shape[2:], dtype=np.float32)
        with torch.inference_mode():
            for s in range(0, len(windows), self.batch):
                x = torch.from_numpy(np.ascontiguousarray(windows[s:s + self.batch]))
                y = self.generator(x.to(self.device, torch.float32)).clamp_(0.0, 255.0)
                out[s:s + len(x)] = y.cpu().numpy()
        return out


def load_predictor(path: str | os.PathLike, cfg) -> AEPredictor:
    """The predictor for a scan with ``cfg`` (a ScanConfig); ModelError on any mismatch.

    Size, history, fps and image_fps must equal what the model was trained with.
    """
    blob = read_checkpoint(path)
    wanted = preprocess_dict(cfg.size, cfg.history, cfg.fps, cfg.image_fps)
    check_preprocess(blob.get("preprocess", {}), wanted, path)
    gen, _ = build_networks(blob, path)
    pred = AEPredictor(gen, file_sha256(path), pick_device(cfg.device), cfg.batch)
    log.info("loaded predictor %s (%s, %d parameters)", path, gen.arch.preset,
             count_parameters(gen))
    return pred
