"""Training the learned predictors: the predictive AE (paper IV.B, V.C) and PredNet.

``train(videos, out, cfg)`` streams (n previous frames, frame) samples
(``samples.sample_stream``: the scan's decoder and preprocessing, a bounded
shuffle buffer, no video ever held whole; the last ``val_fraction`` of each
video held out for validation) and, for the AE, optimises J_G = J_MSE +
lambda * J_ADV against the patch discriminator. A
checkpoint is written atomically after every epoch; ``resume`` continues from
it, and per-epoch seeds make a resumed run shuffle exactly like an unbroken one.
What differs per architecture (networks, loss, optimiser, checkpoint) is a
*recipe*: :class:`AERecipe` here, ``train_prednet.PredNetRecipe`` for PredNet.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from cornermine.errors import UsageError
from cornermine.models import checkpoint
from cornermine.predict import predae
from cornermine.progress import Progress
from cornermine.training.config import DEFAULT_BATCH, FAST_LR, TrainConfig, recipe_class
from cornermine.training.samples import readable_videos, sample_stream
from cornermine.video.discover import discover

log = logging.getLogger(__name__)

@dataclass(frozen=True)
class TrainResult:
    """``history``: one dict per epoch (losses on the 0-255 scale, lr, seconds)."""

    path: Path
    epochs: int
    history: list[dict]
    generator_parameters: int
    discriminator_parameters: int


# --- schedules ----------------------------------------------------------------------------


def paper_generator_lr(epoch: float, base: float = 1e-7, peak: float = 7e-7,
                       period: float = 20.0, gamma: float = 0.85) -> float:
    """The paper's cyclic generator learning rate at a (fractional) epoch.

    A triangle from ``base`` up to ``peak`` and back over ``period`` epochs,
    whose amplitude peak - base decays by ``gamma`` after each whole epoch.
    """
    phase = (epoch % period) / period
    tri = 1.0 - abs(2.0 * phase - 1.0)
    return base + (peak - base) * tri * gamma ** math.floor(epoch)


def make_optimizers(cfg: TrainConfig, gen: torch.nn.Module, disc: torch.nn.Module):
    """(generator optimiser, discriminator optimiser) for ``cfg.schedule``."""
    if cfg.schedule == "paper":
        return (torch.optim.SGD(gen.parameters(), lr=paper_generator_lr(0.0)),
                torch.optim.SGD(disc.parameters(), lr=1e-6))
    lr = cfg.lr or FAST_LR
    return (torch.optim.Adam(gen.parameters(), lr=lr, betas=(0.5, 0.999)),
            torch.optim.Adam(disc.parameters(), lr=lr, betas=(0.5, 0.999)))


def generator_lr(cfg: TrainConfig, epoch: float) -> float:
    """Generator learning rate at a fractional epoch. fast: Adam lr, x0.8 per epoch."""
    if cfg.schedule == "paper":
        return paper_generator_lr(epoch)
    return (cfg.lr or FAST_LR) * 0.8 ** math.floor(epoch)


# --- one epoch ----------------------------------------------------------------------------


def _bce(logits: torch.Tensor, real: bool) -> torch.Tensor:
    target = torch.ones_like(logits) if real else torch.zeros_like(logits)
    return F.binary_cross_entropy_with_logits(logits, target)


def train_step(gen, disc, opt_g, opt_d, x: torch.Tensor, y: torch.Tensor,
               lambda_adv: float) -> dict:
    """One discriminator and one generator update; losses on the 0-255 scale.

    x: (B, n, H, W), y: (B, H, W) float. Returns mse (J_MSE), adv (J_ADV), d.
    """
    pred = gen(x)
    for p in disc.parameters():
        p.requires_grad_(True)
    loss_d = _bce(disc(y), True) + _bce(disc(pred.detach()), False)
    opt_d.zero_grad(set_to_none=True)
    loss_d.backward()
    opt_d.step()
    for p in disc.parameters():  # J_ADV trains the generator only
        p.requires_grad_(False)
    j_mse = F.mse_loss(pred, y)
    j_adv = _bce(disc(pred), True)
    opt_g.zero_grad(set_to_none=True)
    (j_mse + lambda_adv * j_adv).backward()
    opt_g.step()
    return {"mse": j_mse.item(), "adv": j_adv.item(), "d": loss_d.item()}


def validate(gen, batches, device) -> dict:
    """Mean per-frame MSE of the generator and of copy-last on the validation split."""
    se, se_last, n = 0.0, 0.0, 0
    with torch.inference_mode():
        for x, y in batches:
            x, y = x.to(device), y.to(device)
            pred = gen(x).clamp(0.0, 255.0)
            se += ((pred - y) ** 2).mean(dim=(1, 2)).sum().item()
            se_last += ((x[:, -1] - y) ** 2).mean(dim=(1, 2)).sum().item()
            n += len(x)
    if n == 0:
        return {"val_mse": float("nan"), "val_mse_last": float("nan"), "val_frames": 0}
    return {"val_mse": se / n, "val_mse_last": se_last / n, "val_frames": n}


# --- the training run ---------------------------------------------------------------------


class AERecipe:
    """What is particular to training the predictive AE: two networks, J_G, their optimisers.

    The generic loop in :func:`train` calls ``step`` per batch, ``validate`` and
    ``save`` per epoch; ``load`` restores a checkpoint for ``--resume``.
    """

    format = predae.CHECKPOINT_FORMAT
    loss_keys = ("mse", "adv", "d")

    @staticmethod
    def check_config(cfg: TrainConfig) -> None:
        """UsageError for settings this architecture cannot train with."""
        predae.check_size(cfg.size)
        predae.make_arch(cfg.preset, cfg.history, cfg.residual)  # validates both

    @staticmethod
    def default_batch(cfg: TrainConfig) -> int:
        return DEFAULT_BATCH[cfg.schedule]

    @staticmethod
    def describe(cfg: TrainConfig) -> str:
        """The parameter counts of the networks ``cfg`` builds."""
        arch = predae.make_arch(cfg.preset, cfg.history, cfg.residual)
        return (f"generator {checkpoint.count_parameters(predae.Generator(arch)):,} parameters, "
                f"discriminator {checkpoint.count_parameters(predae.Discriminator(arch)):,}")

    def __init__(self, cfg: TrainConfig, device: torch.device) -> None:
        self.cfg, self.device = cfg, device
        self.arch = predae.make_arch(cfg.preset, cfg.history, cfg.residual)
        self.gen, self.disc = predae.Generator(self.arch), predae.Discriminator(self.arch)
        self._optim_state = None

    def load(self, blob: dict, path: Path) -> None:
        self.gen, self.disc = predae.build_networks(blob, path)
        self._optim_state = blob["optim"]

    def start(self) -> None:
        """Move to the device and build the optimisers (restoring a resumed state)."""
        self.gen.to(self.device)
        self.disc.to(self.device)
        self.opt_g, self.opt_d = make_optimizers(self.cfg, self.gen, self.disc)
        if self._optim_state is not None:
            self.opt_g.load_state_dict(self._optim_state["g"])
            self.opt_d.load_state_dict(self._optim_state["d"])

    def train_mode(self, on: bool) -> None:
        self.gen.train(on)
        self.disc.train(on)

    def step(self, x: torch.Tensor, y: torch.Tensor, epoch: float) -> dict:
        for group in self.opt_g.param_groups:
            group["lr"] = generator_lr(self.cfg, epoch)
        return train_step(self.gen, self.disc, self.opt_g, self.opt_d, x, y, self.cfg.lambda_adv)

    def rates(self, epoch: int) -> dict:
        return {"lr_g": generator_lr(self.cfg, epoch)}

    def validate(self, batches) -> dict:
        return validate(self.gen, batches, self.device)

    def save(self, out: Path, prep: dict, extra: dict) -> None:
        optim = {"optim": {"g": self.opt_g.state_dict(), "d": self.opt_d.state_dict()}}
        predae.save_checkpoint(out, self.arch, prep, self.gen, self.disc, {**extra, **optim})

    def parameter_counts(self) -> tuple[int, int]:
        return checkpoint.count_parameters(self.gen), checkpoint.count_parameters(self.disc)


def _recipe(cfg: TrainConfig, device: torch.device):
    return recipe_class(cfg.arch)(cfg, device)


def _resume(recipe, out: Path, cfg: TrainConfig, prep: dict) -> tuple[int, list[dict]]:
    """Load an earlier run on ``out`` into ``recipe``; (epochs done, history)."""
    blob = checkpoint.read_checkpoint(out, recipe.format)
    if blob["arch"] != recipe.arch.to_dict() or blob["preprocess"] != prep:
        raise UsageError(f"--resume: {out} was trained with other settings ({blob['arch']}, "
                         f"{blob['preprocess']}); use the same flags or a new --out")
    if blob["train"]["config"]["schedule"] != cfg.schedule:
        raise UsageError(f"--resume: {out} used --schedule {blob['train']['config']['schedule']}")
    recipe.load(blob, out)
    return int(blob["train"]["epoch"]), list(blob["train"]["history"])


def train(videos: Sequence[str | Path], out: str | Path, cfg: TrainConfig, *,
          resume: bool = False, progress: bool = False) -> TrainResult:
    """Train a predictor (``cfg.arch``) on ``videos`` (files or folders) and write it to ``out``.

    Runs epochs ``[done, cfg.epochs)``, checkpointing after each. With
    ``resume`` the run continues from the checkpoint already at ``out``.
    ``progress`` shows one bar per epoch on stderr; without it every optimiser step is
    logged (INFO) with its losses, so a run without a terminal still shows it advancing.
    """
    out = Path(out)
    refs, counts = readable_videos(discover(videos), cfg)
    device = predae.pick_device(cfg.device)
    prep = checkpoint.preprocess_dict(cfg.size, cfg.history, cfg.fps, cfg.image_fps)
    torch.manual_seed(cfg.seed)
    recipe = _recipe(cfg, device)
    start, history = 0, []
    if resume and out.exists():
        start, history = _resume(recipe, out, cfg, prep)
        log.info("resuming %s after epoch %d", out, start)
    elif resume:
        log.warning("--resume: %s does not exist yet; starting from scratch", out)
    recipe.start()
    n_train = sum(max(0, c - int(round(c * cfg.val_fraction)) - cfg.history) for c in counts)
    steps = max(1, math.ceil(max(n_train, 1) / cfg.batch_size))
    if cfg.max_steps is not None:
        steps = min(steps, cfg.max_steps)
    for epoch in range(start, cfg.epochs):
        t0 = time.perf_counter()
        rng = np.random.default_rng([cfg.seed, epoch])
        recipe.train_mode(True)
        sums, k = dict.fromkeys(recipe.loss_keys, 0.0), 0
        with Progress(steps, f"epoch {epoch + 1}/{cfg.epochs}", "step", bar=progress,
                      event="train_step") as bar:
            for x, y in sample_stream(refs, counts, cfg, "train", rng):
                losses = recipe.step(x.to(device), y.to(device), epoch + k / steps)
                for key in sums:
                    sums[key] += losses[key]
                k += 1
                bar.done(", ".join(f"{key} {v:.3g}" for key, v in losses.items()))
                if k >= steps:
                    break
        recipe.train_mode(False)
        record = {"epoch": epoch + 1, "steps": k, **recipe.rates(epoch),
                  **{f"train_{key}": v / max(k, 1) for key, v in sums.items()},
                  **recipe.validate(sample_stream(refs, counts, cfg, "val", None))}
        record["seconds"] = time.perf_counter() - t0
        history.append(record)
        log.info("epoch %d/%d: train mse %.2f, val mse %.2f (copy-last %.2f), %.1f s",
                 epoch + 1, cfg.epochs, record["train_mse"], record["val_mse"],
                 record["val_mse_last"], record["seconds"])
        recipe.save(out, prep, {"train": {"epoch": epoch + 1, "config": cfg.to_dict(),
                                          "history": history,
                                          "videos": [r.rel_path for r in refs]}})
    return TrainResult(out, len(history), history, *recipe.parameter_counts())
