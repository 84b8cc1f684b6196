"""Training PredNet with Lotter et al.'s protocol, inside ``train.train``'s streaming loop.

Each sample is the AE's (n previous frames, frame) pair read as one sequence
of n + 1 frames, run from a zero state. The loss is Lotter's: per time step
the layer errors mean(E_l) weighted 1 for layer 0 and ``upper_weight`` above
(0 = "L_0", the default; 0.1 = "L_all"), averaged over the steps t >= 1 (the
prediction at t = 0 is made from nothing and gets weight 0). Adam at 1e-3
(``--lr`` overrides), divided by 10 for the second half of the epochs, as
the original's 1e-3 for 75 then 1e-4 for 75 of 150 epochs. Batch 4.
"""

from __future__ import annotations

import math
from pathlib import Path

import torch
import torch.nn.functional as F

from cornermine.models import checkpoint
from cornermine.predict import prednet
from cornermine.training.config import PREDNET_BATCH, TrainConfig
from cornermine.training.run import validate

LR = 1e-3  # Adam, Lotter et al.


def prednet_lr(cfg: TrainConfig, epoch: float) -> float:
    """Learning rate at a (fractional) epoch: the base rate, /10 from epochs / 2 on."""
    base = cfg.lr or LR
    return base if math.floor(epoch) < cfg.epochs / 2 else base / 10


def sequence_loss(errors: torch.Tensor, upper_weight: float) -> torch.Tensor:
    """errors (B, T, L) layer errors -> the scalar loss (layers weighted, t = 0 dropped)."""
    layer_w = torch.full((errors.shape[2],), float(upper_weight), device=errors.device)
    layer_w[0] = 1.0
    return (errors[:, 1:] * layer_w).sum(dim=2).mean()


class PredNetRecipe:
    """PredNet's part of the training loop (see ``train.AERecipe`` for the contract)."""

    format = prednet.CHECKPOINT_FORMAT
    loss_keys = ("loss", "mse")

    @staticmethod
    def check_config(cfg: TrainConfig) -> None:
        prednet.check_size(cfg.size, prednet.make_arch(cfg.preset))

    @staticmethod
    def default_batch(cfg: TrainConfig) -> int:
        return PREDNET_BATCH

    @staticmethod
    def describe(cfg: TrainConfig) -> str:
        return f"{checkpoint.count_parameters(prednet.PredNet(prednet.make_arch(cfg.preset))):,} parameters"

    def __init__(self, cfg: TrainConfig, device: torch.device) -> None:
        self.cfg, self.device = cfg, device
        self.arch = prednet.make_arch(cfg.preset)
        self.model = prednet.PredNet(self.arch)
        self._optim_state = None

    def load(self, blob: dict, path: Path) -> None:
        self.model = prednet.build_model(blob, path)
        self._optim_state = blob["optim"]

    def start(self) -> None:
        self.model.to(self.device)
        self.opt = torch.optim.Adam(self.model.parameters(), lr=prednet_lr(self.cfg, 0.0))
        if self._optim_state is not None:
            self.opt.load_state_dict(self._optim_state["model"])

    def train_mode(self, on: bool) -> None:
        self.model.train(on)

    def step(self, x: torch.Tensor, y: torch.Tensor, epoch: float) -> dict:
        """x (B, n, H, W), y (B, H, W) on the 0-255 scale; one Adam update."""
        for group in self.opt.param_groups:
            group["lr"] = prednet_lr(self.cfg, epoch)
        preds, errors = self.model(torch.cat([x, y[:, None]], dim=1))
        loss = sequence_loss(errors, self.cfg.upper_weight)
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.opt.step()
        return {"loss": loss.item(), "mse": F.mse_loss(preds[:, -1].detach(), y).item()}

    def rates(self, epoch: int) -> dict:
        return {"lr": prednet_lr(self.cfg, epoch)}

    def next_frame(self, x: torch.Tensor) -> torch.Tensor:
        """x (B, n, H, W) -> the prediction of frame n (B, H, W); the padding frame is unseen."""
        return self.model(torch.cat([x, x[:, -1:]], dim=1))[0][:, -1]

    def validate(self, batches) -> dict:
        return validate(self.next_frame, batches, self.device)

    def save(self, out: Path, prep: dict, extra: dict) -> None:
        prednet.save_checkpoint(out, self.arch, prep, self.model,
                                {**extra, "optim": {"model": self.opt.state_dict()}})

    def parameter_counts(self) -> tuple[int, int]:
        return prednet.count_parameters(self.model), 0
