"""Training the flow-residual predictor inside ``training.run.train``'s streaming loop.

The samples are the AE's (n previous frames, frame) pairs. Per batch the DIS
flow inputs are computed outside the graph (``flowres.flow_inputs``, the
``flow`` predictor's own code), then the AE's step runs unchanged: J_G = J_MSE +
lambda * J_ADV against the patch discriminator, with the AE's optimisers and
schedules (the fast one at Adam 1e-3, LR). Each window is mirrored left-right
with probability 1/2 (driving scenes are about as likely mirrored, and the data
a user has is small), its flow is computed on the whole frame, and the step
then sees one random crop of half of each side (CROP). The draws are seeded by
(seed, step), so ``--resume`` repeats them exactly. Validation reports the
model's MSE next to copy-last and flow, on whole frames.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import torch

from cornermine.models import checkpoint
from cornermine.predict import flowres, predae
from cornermine.predict.flow import FlowPredictor
from cornermine.training.run import AERecipe, TrainConfig, generator_lr, train_step

# Training steps see one crop of this fraction of each side (the flow is computed on the
# whole frame first): the network is fully convolutional, and a half-size crop makes a
# step about 4x cheaper, which is what a CPU can afford.
CROP = 0.5
# Adam's rate on the fast schedule unless --lr is given: 5x the AE's 2e-4, at which the
# model barely moved from the flow prediction within the steps a CPU affords.
LR = 1e-3


def _packed(x: torch.Tensor, flow: FlowPredictor) -> torch.Tensor:
    """x (B, n, H, W) float 0-255 (whole grey values) -> packed inputs on x's device."""
    windows = x.round().clamp(0, 255).to("cpu", torch.uint8).numpy()
    return torch.from_numpy(flowres.flow_inputs(windows, flow)).to(x.device)


def mirror(x: torch.Tensor, y: torch.Tensor, rng: np.random.Generator
           ) -> tuple[torch.Tensor, torch.Tensor]:
    """Flip each sample of x (B, n, H, W) and y (B, H, W) left-right with probability 1/2."""
    flip = torch.from_numpy(rng.random(len(x)) < 0.5).to(x.device)
    return (torch.where(flip[:, None, None, None], x.flip(-1), x),
            torch.where(flip[:, None, None], y.flip(-1), y))


def crop(packed: torch.Tensor, y: torch.Tensor, rng: np.random.Generator
         ) -> tuple[torch.Tensor, torch.Tensor]:
    """One random CROP x CROP window (sides multiples of 8) of packed (B, C, H, W) and y (B, H, W)."""
    h, w = y.shape[-2:]
    ch, cw = (max(8, int(s * CROP) // 8 * 8) for s in (h, w))
    top, left = (8 * int(rng.integers((s - c) // 8 + 1)) for s, c in ((h, ch), (w, cw)))
    return (packed[..., top:top + ch, left:left + cw],
            y[..., top:top + ch, left:left + cw])


def validate(gen: flowres.FlowResGenerator, batches, flow: FlowPredictor, device) -> dict:
    """Mean per-frame MSE of the model, of copy-last and of flow on the validation split."""
    se = {"val_mse": 0.0, "val_mse_last": 0.0, "val_mse_flow": 0.0}
    count = 0
    n = gen.arch.history
    with torch.inference_mode():
        for x, y in batches:
            x, y = x.to(device), y.to(device)
            packed = _packed(x, flow)
            for key, pred in (("val_mse", gen(packed).clamp(0.0, 255.0)),
                              ("val_mse_last", x[:, -1]), ("val_mse_flow", packed[:, n])):
                se[key] += ((pred - y) ** 2).mean(dim=(1, 2)).sum().item()
            count += len(x)
    if count == 0:
        return {**dict.fromkeys(se, float("nan")), "val_frames": 0}
    return {**{k: v / count for k, v in se.items()}, "val_frames": count}


class FlowResRecipe(AERecipe):
    """The flow residual's part of the training loop: the AE's, but for its networks,
    its inputs (flow outside the graph, mirroring) and its validation."""

    format = flowres.CHECKPOINT_FORMAT

    @staticmethod
    def check_config(cfg: TrainConfig) -> None:
        """UsageError for settings the flow residual cannot train with (size, preset, n >= 2)."""
        flowres.check_size(cfg.size)
        flowres.make_arch(cfg.preset, cfg.history)

    @staticmethod
    def describe(cfg: TrainConfig) -> str:
        """The parameter counts of the networks ``cfg`` builds."""
        arch = flowres.make_arch(cfg.preset, cfg.history)
        return (f"generator {checkpoint.count_parameters(flowres.FlowResGenerator(arch)):,} "
                f"parameters, discriminator {checkpoint.count_parameters(predae.Discriminator(arch)):,}")

    def __init__(self, cfg: TrainConfig, device: torch.device) -> None:
        if cfg.lr is None and cfg.schedule == "fast":
            cfg = dataclasses.replace(cfg, lr=LR)
        self.cfg, self.device = cfg, device
        self.arch = flowres.make_arch(cfg.preset, cfg.history)
        self.gen = flowres.FlowResGenerator(self.arch)
        self.disc = predae.Discriminator(self.arch)
        self.flow = FlowPredictor(splat=False)  # its flows and backward prediction only
        self._optim_state = None

    def load(self, blob: dict, path: Path) -> None:
        self.gen, self.disc = flowres.build_networks(blob, path)
        self._optim_state = blob["optim"]

    def step(self, x: torch.Tensor, y: torch.Tensor, epoch: float) -> dict:
        """x (B, n, H, W), y (B, H, W) on the 0-255 scale; one D and one G update."""
        rng = np.random.default_rng([self.cfg.seed, int(round(epoch * 2**20))])
        x, y = mirror(x, y, rng)
        packed, y = crop(_packed(x, self.flow), y, rng)
        for group in self.opt_g.param_groups:
            group["lr"] = generator_lr(self.cfg, epoch)
        return train_step(self.gen, self.disc, self.opt_g, self.opt_d, packed, y,
                          self.cfg.lambda_adv)

    def validate(self, batches) -> dict:
        return validate(self.gen, batches, self.flow, self.device)

    def save(self, out: Path, prep: dict, extra: dict) -> None:
        optim = {"optim": {"g": self.opt_g.state_dict(), "d": self.opt_d.state_dict()}}
        flowres.save_checkpoint(out, self.arch, prep, self.gen, self.disc, {**extra, **optim})
