"""The flow-residual predictor: a learned correction on top of the ``flow`` predictor.

x_hat_t = warp(x_{t-1}, f) + r, where f is the DIS flow from x_{t-1} back to
x_{t-2} and warp is the constant-velocity extrapolation of
:class:`cornermine.predict.flow.FlowPredictor` (the very same code, outside the
torch graph), and r comes from a convolutional encoder-decoder. The paper's
autoencoder (``predict.predae``) learns a residual over the last frame and so
starts from copy-last; this one starts from the flow prediction, which is
several dB better on real video. Its last convolution starts at zero, so an
untrained model *is* the flow predictor, exactly.

Network inputs (all at the analysis size, outside the graph, computed by
:func:`flow_inputs`): the n previous frames, the warped frame, the flow (2
channels) and the flow's error on the last step, |x_{t-1} - warp(x_{t-2}, f)|,
which says where the flow is not to be trusted. The encoder and the
discriminator are the AE's (``predae.Encoder``, ``predae.Discriminator``); the
decoder is the AE's upsampling body followed by a full-resolution refinement
(conv 3 x 3 - ReLU - conv k1) that sees the warped frame, its differences to the
n frames, the flow and its error.

Written for cornermine; no third-party code. Order: architecture, inputs,
generator, checkpoint I/O, the scan-time predictor.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from cornermine.errors import ModelError, UsageError
from cornermine.models import checkpoint
from cornermine.models.loading import pick_device
from cornermine.predict import predae
from cornermine.predict.base import WindowPredictor
from cornermine.predict.flow import FlowPredictor

log = logging.getLogger(__name__)

CHECKPOINT_FORMAT = "cornermine.flowres/1"
FLOW_SCALE = 8.0  # pixels; the flow enters the network as f / FLOW_SCALE
EXTRA_CHANNELS = 4  # warped frame, flow x, flow y, flow error


# --- architecture -------------------------------------------------------------------------


@dataclass(frozen=True)
class FlowResArch(predae.PredAEArch):
    """The AE's hyper-parameters (widths, k1, k2, history n), with n >= 2 (``residual``
    is unused: the output is always a residual over the flow prediction)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.history < 2:
            raise UsageError(f"the flowres predictor needs --history >= 2 (the flow uses the "
                             f"last two frames), got {self.history}")


def make_arch(preset: str, history: int) -> FlowResArch:
    """The AE's preset sizes (``predae.PRESETS``: paper, small, tiny) for the flow residual."""
    if preset not in predae.PRESETS:
        raise UsageError(f"unknown --preset {preset!r}; choose {', '.join(predae.PRESETS)}")
    widths, k1, k2 = predae.PRESETS[preset]
    return FlowResArch(preset, history, widths, k1, k2)


# --- inputs (outside the graph) -----------------------------------------------------------


def flow_inputs(windows: np.ndarray, flow: FlowPredictor) -> np.ndarray:
    """windows (B, n, H, W) uint8, oldest first -> packed inputs (B, n + 4, H, W) float32.

    Channels: the n frames (0-255), the flow prediction warp(x_{t-1}, f) (0-255,
    exactly ``flow.predict``), the flow f from x_{t-1} back to x_{t-2} (x, y,
    pixels) and |x_{t-1} - warp(x_{t-2}, f)| (0-255). ``flow.flows`` holds f.
    """
    b, n, h, w = windows.shape
    packed = np.empty((b, n + EXTRA_CHANNELS, h, w), dtype=np.float32)
    packed[:, :n] = windows
    packed[:, n] = flow.predict(windows)
    packed[:, n + 1:n + 3] = np.moveaxis(flow.flows, -1, 1)
    for k in range(b):
        prev2 = np.ascontiguousarray(windows[k, -2])
        back = flow.warp(prev2, flow.flows[k])
        packed[k, n + 3] = np.abs(windows[k, -1].astype(np.float32) - back)
    return packed


# --- the generator ------------------------------------------------------------------------


class FlowResGenerator(nn.Module):
    """Packed inputs (B, n + 4, H, W) (see :func:`flow_inputs`) -> x_hat (B, H, W), 0-255.

    x_hat = warped + 255 r; r is not clamped during training. H, W multiples of 8.
    """

    def __init__(self, arch: FlowResArch) -> None:
        super().__init__()
        self.arch = arch
        n, c1 = arch.history, arch.widths[0]
        self.encoder = predae.Encoder(n + EXTRA_CHANNELS, arch)
        self.body = predae.decoder_body(arch)
        skip = n + EXTRA_CHANNELS  # warped, n differences, flow (2), flow error
        self.refine = nn.Sequential(nn.Conv2d(c1 + skip, c1, 3, padding=1), nn.ReLU(inplace=True))
        self.head = nn.Conv2d(c1, 1, arch.k1, padding=arch.k1 // 2)
        nn.init.zeros_(self.head.weight)  # r = 0: the untrained model is the flow predictor
        nn.init.zeros_(self.head.bias)

    def residual(self, packed: torch.Tensor) -> torch.Tensor:
        """r (B, 1, H, W) on the 0-1 scale."""
        n = self.arch.history
        frames = packed[:, :n] / 255.0
        warped = packed[:, n:n + 1] / 255.0
        flow = packed[:, n + 1:n + 3] / FLOW_SCALE
        error = packed[:, n + 3:n + 4] / 255.0
        z = self.encoder(torch.cat([frames - 0.5, warped - 0.5, flow, error], dim=1))
        skip = torch.cat([warped - 0.5, frames - warped, flow, error], dim=1)
        return self.head(self.refine(torch.cat([self.body(z), skip], dim=1)))

    def forward(self, packed: torch.Tensor) -> torch.Tensor:
        warped = packed[:, self.arch.history]
        return warped + 255.0 * self.residual(packed)[:, 0]


def check_size(size: tuple[int, int]) -> None:
    """The same rule as the AE: sides multiples of 8."""
    predae.check_size(size)


# --- checkpoints --------------------------------------------------------------------------


def save_checkpoint(path: str | os.PathLike, arch: FlowResArch, preprocess: dict,
                    generator: FlowResGenerator, discriminator: predae.Discriminator,
                    extra: dict) -> None:
    """Write weights, architecture, preprocessing, the flow's fingerprint and ``extra``."""
    checkpoint.save_blob(path, {"format": CHECKPOINT_FORMAT, "arch": arch.to_dict(),
                            "preprocess": preprocess, "flow": FlowPredictor.fingerprint,
                            "generator": generator.state_dict(),
                            "discriminator": discriminator.state_dict(), **extra})


def build_networks(blob: dict, path: str | os.PathLike = "<checkpoint>"
                   ) -> tuple[FlowResGenerator, predae.Discriminator]:
    """Rebuild both networks from a checkpoint and load their weights strictly."""
    if blob.get("flow") != FlowPredictor.fingerprint:
        raise ModelError(f"{path} was trained on flow {blob.get('flow')!r}, but this cornermine "
                         f"computes {FlowPredictor.fingerprint!r}; train a new model")
    try:
        arch = FlowResArch.from_dict(blob["arch"])
        gen, disc = FlowResGenerator(arch), predae.Discriminator(arch)
        gen.load_state_dict(blob["generator"], strict=True)
        disc.load_state_dict(blob["discriminator"], strict=True)
    except (KeyError, RuntimeError, TypeError, ValueError, UsageError) as e:
        raise ModelError(f"{path}: weights do not match the stored architecture ({e})") from e
    return gen, disc


# --- the scan-time predictor --------------------------------------------------------------


class FlowResPredictor(WindowPredictor):
    """``--predictor flowres:PATH``: DIS flow warp, then the trained residual, batched.

    ``fingerprint`` is ``flowres-`` plus 16 hex chars of the file's sha256.
    ``flows`` are the flows of the last ``predict`` call, as ``FlowPredictor.flows``
    (``--seg-every`` reuses them).
    """

    name = "flowres"

    def __init__(self, generator: FlowResGenerator, sha256: str, device: torch.device,
                 batch: int = 16) -> None:
        self.generator = generator.to(device).eval()
        self.device, self.batch, self.sha256 = device, max(1, batch), sha256
        self.fingerprint = f"flowres-{sha256[:16]}"
        self.flow = FlowPredictor(splat=False)  # its flows and backward prediction only

    @property
    def flows(self) -> np.ndarray | None:
        return self.flow.flows

    def forecast(self, windows: np.ndarray) -> tuple[np.ndarray, np.ndarray, None]:
        """(x_hat, the flows of its flow inputs, no splat prediction)."""
        x_hat = self.predict(windows)
        return x_hat, self.flow.flows, None

    def predict(self, windows: np.ndarray) -> np.ndarray:
        """windows: (B, n, H, W) uint8 grey, oldest first -> (B, H, W) float32, 0-255."""
        n = self.generator.arch.history
        if windows.ndim != 4 or windows.shape[1] != n:
            raise UsageError(f"the model expects windows of {n} frames, got shape {windows.shape}")
        packed = flow_inputs(windows, self.flow)
        out = np.empty((windows.shape[0],) + windows.shape[2:], dtype=np.float32)
        with torch.inference_mode():
            for s in range(0, len(packed), self.batch):
                x = torch.from_numpy(packed[s:s + self.batch]).to(self.device)
                out[s:s + len(x)] = self.generator(x).clamp_(0.0, 255.0).cpu().numpy()
        return out


def load_predictor(path: str | os.PathLike, cfg) -> FlowResPredictor:
    """The predictor for a scan with ``cfg`` (a ScanConfig); ModelError on any mismatch."""
    blob = checkpoint.read_checkpoint(path, CHECKPOINT_FORMAT)
    wanted = checkpoint.preprocess_dict(cfg.size, cfg.history, cfg.fps, cfg.image_fps)
    checkpoint.check_preprocess(blob.get("preprocess", {}), wanted, path)
    gen, _ = build_networks(blob, path)
    pred = FlowResPredictor(gen, predae.file_sha256(path), pick_device(cfg.device), cfg.batch)
    log.info("loaded predictor %s (flowres %s, %d parameters)", path, gen.arch.preset,
             checkpoint.count_parameters(gen))
    return pred
