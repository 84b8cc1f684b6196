"""Training the predictive autoencoder (paper sections IV.B and V.C).

``train(videos, out, cfg)`` streams (n previous frames, frame) samples from the
same decoder and preprocessing as the scan (``video.iter_chunks`` ->
``video.to_analysis_grey`` -> ``predict.HistoryWindows``), mixes them through a
bounded shuffle buffer, and optimises J_G = J_MSE + lambda * J_ADV against the
patch discriminator. No video is ever held in memory whole. The last
``val_fraction`` of each video's frames is held out for validation. A
checkpoint is written atomically after every epoch; ``resume`` continues from
it, and per-epoch seeds make a resumed run shuffle exactly like an unbroken one.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from .errors import InputError, UsageError
from .models import predae
from .predict import HistoryWindows
from .video import VideoRef, discover, iter_chunks, keep_frame, probe, to_analysis_grey

log = logging.getLogger(__name__)

SCHEDULES = ("paper", "fast")
DEFAULT_BATCH = {"paper": 3, "fast": 4}
FAST_LR = 2e-4  # Adam, generator and discriminator (betas 0.5, 0.999)
MAX_OPEN_VIDEOS = 4  # decoders open at once while interleaving videos


@dataclass(frozen=True)
class TrainConfig:
    """How to train. ``size`` is (W, H) pixels; ``fps`` None keeps the source rate.

    batch None takes the schedule's default (paper 3, fast 4); lr None the fast
    schedule's Adam rate FAST_LR (the paper schedule fixes its own). ``max_steps``
    caps the optimiser steps per epoch (None = a full pass), for tests and
    benchmarks. ``shuffle_buffer`` is in samples; each holds n + 1 frames.
    """

    size: tuple[int, int] = (512, 256)
    history: int = 8
    fps: float | None = None
    image_fps: float = 10.0
    preset: str = "paper"
    residual: bool = True
    schedule: str = "fast"
    epochs: int = 5
    batch: int | None = None
    lr: float | None = None
    lambda_adv: float = 0.25
    val_fraction: float = 0.1
    shuffle_buffer: int = 64
    chunk: int = 8
    seed: int = 0
    device: str = "auto"
    max_steps: int | None = None

    def __post_init__(self) -> None:
        predae.check_size(self.size)
        predae.make_arch(self.preset, self.history, self.residual)  # validates both
        if self.schedule not in SCHEDULES:
            raise UsageError(f"unknown --schedule {self.schedule!r}; choose {', '.join(SCHEDULES)}")
        if self.epochs < 1:
            raise UsageError(f"--epochs must be >= 1, got {self.epochs}")
        if self.batch is not None and self.batch < 1:
            raise UsageError(f"--batch must be >= 1, got {self.batch}")
        if self.lr is not None and (self.schedule == "paper" or not (0 < self.lr < 1)):
            raise UsageError("--lr applies to --schedule fast only and must lie in (0, 1)")
        if not (0.0 <= self.val_fraction < 1.0):
            raise UsageError(f"--val-fraction must lie in [0, 1), got {self.val_fraction}")
        if self.shuffle_buffer < 1 or self.chunk < 1:
            raise UsageError("--shuffle-buffer and the decode chunk must be >= 1")

    @property
    def batch_size(self) -> int:
        return self.batch or DEFAULT_BATCH[self.schedule]

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["size"] = list(self.size)
        return d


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


# --- the sample stream --------------------------------------------------------------------


def _kept_count(ref: VideoRef, cfg: TrainConfig) -> int:
    info = probe(ref, cfg.image_fps)
    return sum(keep_frame(i, info.fps, cfg.fps) for i in range(info.frame_count))


def _video_samples(ref: VideoRef, cfg: TrainConfig, split: str,
                   n_kept: int) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """(window (n, H, W) uint8, target (H, W) uint8) for one split of one video."""
    boundary = n_kept - int(round(n_kept * cfg.val_fraction))
    hist = HistoryWindows(cfg.history)
    seen = 0
    for chunk in iter_chunks(ref, batch=cfg.chunk, fps=cfg.fps, image_fps=cfg.image_fps):
        grey = to_analysis_grey(chunk.rgb, cfg.size)
        windows, pos = hist.push(grey)
        for w, p in zip(windows, pos):
            in_val = seen + p >= boundary
            if in_val == (split == "val"):
                yield w, grey[p]
        seen += len(grey)
        if split == "train" and seen >= boundary:
            return


def _interleave(streams: list, rng: np.random.Generator) -> Iterator:
    """Draw from up to MAX_OPEN_VIDEOS streams at random, opening the next when one ends."""
    pending, active = list(streams), []
    while pending or active:
        while pending and len(active) < MAX_OPEN_VIDEOS:
            active.append(iter(pending.pop(0)))
        k = int(rng.integers(len(active)))
        try:
            yield next(active[k])
        except StopIteration:
            active.pop(k)


def shuffle_buffer(items: Iterator, size: int, rng: np.random.Generator) -> Iterator:
    """Yield ``items`` in a random order using at most ``size`` of them in memory."""
    buf: list = []
    for item in items:
        if len(buf) < size:
            buf.append(item)
            continue
        k = int(rng.integers(size))
        yield buf[k]
        buf[k] = item
    rng.shuffle(buf)
    yield from buf


def _batches(samples: Iterator, batch: int) -> Iterator[tuple[torch.Tensor, torch.Tensor]]:
    """(windows (B, n, H, W), targets (B, H, W)) float32 tensors on the 0-255 scale."""
    xs, ys = [], []
    for w, t in samples:
        xs.append(w)
        ys.append(t)
        if len(xs) == batch:
            yield torch.from_numpy(np.stack(xs)).float(), torch.from_numpy(np.stack(ys)).float()
            xs, ys = [], []
    if xs:
        yield torch.from_numpy(np.stack(xs)).float(), torch.from_numpy(np.stack(ys)).float()


def sample_stream(refs: Sequence[VideoRef], counts: Sequence[int], cfg: TrainConfig,
                  split: str, rng: np.random.Generator | None):
    """Batches of one split; shuffled across videos when ``rng`` is given."""
    streams = [_video_samples(r, cfg, split, c) for r, c in zip(refs, counts)]
    if rng is None:
        samples: Iterator = (s for st in streams for s in st)
    else:
        order = rng.permutation(len(streams))
        samples = shuffle_buffer(_interleave([streams[i] for i in order], rng),
                                 cfg.shuffle_buffer, rng)
    return _batches(samples, cfg.batch_size)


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


def _readable(refs: Sequence[VideoRef], cfg: TrainConfig) -> tuple[list[VideoRef], list[int]]:
    """The videos that decode, with their kept-frame counts; unreadable ones are skipped."""
    if not refs:
        raise UsageError("no videos found in the given paths")
    ok, counts = [], []
    for ref in refs:
        try:
            counts.append(_kept_count(ref, cfg))
            ok.append(ref)
        except InputError as e:
            log.warning("skipping %s: %s", ref.rel_path, e)
    if not ok:
        raise InputError("none of the training videos can be read")
    return ok, counts


def _resume_state(out: Path, cfg: TrainConfig, arch, prep: dict):
    """Networks, optimiser states, epochs done and history from an earlier run on ``out``."""
    blob = predae.read_checkpoint(out)
    if blob["arch"] != arch.to_dict() or blob["preprocess"] != prep:
        raise UsageError(f"--resume: {out} was trained with other settings ({blob['arch']}, "
                         f"{blob['preprocess']}); use the same flags or a new --out")
    if blob["train"]["config"]["schedule"] != cfg.schedule:
        raise UsageError(f"--resume: {out} used --schedule {blob['train']['config']['schedule']}")
    gen, disc = predae.build_networks(blob, out)
    return gen, disc, blob["optim"], int(blob["train"]["epoch"]), list(blob["train"]["history"])


def train(videos: Sequence[str | Path], out: str | Path, cfg: TrainConfig, *,
          resume: bool = False, progress: bool = False) -> TrainResult:
    """Train a predictor on ``videos`` (files or folders) and write it to ``out``.

    Runs epochs ``[done, cfg.epochs)``, checkpointing after each. With
    ``resume`` the run continues from the checkpoint already at ``out``.
    ``progress`` shows one tqdm bar per epoch on stderr.
    """
    out = Path(out)
    refs, counts = _readable(discover(videos), cfg)
    device = predae.pick_device(cfg.device)
    arch = predae.make_arch(cfg.preset, cfg.history, cfg.residual)
    prep = predae.preprocess_dict(cfg.size, cfg.history, cfg.fps, cfg.image_fps)
    torch.manual_seed(cfg.seed)
    gen, disc = predae.Generator(arch), predae.Discriminator(arch)
    start, history, optim_state = 0, [], None
    if resume and out.exists():
        gen, disc, optim_state, start, history = _resume_state(out, cfg, arch, prep)
        log.info("resuming %s after epoch %d", out, start)
    elif resume:
        log.warning("--resume: %s does not exist yet; starting from scratch", out)
    gen.to(device)
    disc.to(device)
    opt_g, opt_d = make_optimizers(cfg, gen, disc)
    if optim_state is not None:
        opt_g.load_state_dict(optim_state["g"])
        opt_d.load_state_dict(optim_state["d"])
    n_train = sum(max(0, c - int(round(c * cfg.val_fraction)) - cfg.history) for c in counts)
    steps = max(1, math.ceil(max(n_train, 1) / cfg.batch_size))
    if cfg.max_steps is not None:
        steps = min(steps, cfg.max_steps)
    for epoch in range(start, cfg.epochs):
        t0 = time.perf_counter()
        rng = np.random.default_rng([cfg.seed, epoch])
        gen.train()
        disc.train()
        sums, k = {"mse": 0.0, "adv": 0.0, "d": 0.0}, 0
        bar = tqdm(total=steps, desc=f"epoch {epoch + 1}/{cfg.epochs}", unit="step",
                   disable=not progress, leave=True)
        for x, y in sample_stream(refs, counts, cfg, "train", rng):
            lr = generator_lr(cfg, epoch + k / steps)
            for group in opt_g.param_groups:
                group["lr"] = lr
            losses = train_step(gen, disc, opt_g, opt_d, x.to(device), y.to(device),
                                cfg.lambda_adv)
            for key in sums:
                sums[key] += losses[key]
            k += 1
            bar.update(1)
            bar.set_postfix({"mse": f"{losses['mse']:.1f}", "adv": f"{losses['adv']:.3f}",
                             "d": f"{losses['d']:.3f}"})
            if k >= steps:
                break
        bar.close()
        gen.eval()
        record = {"epoch": epoch + 1, "steps": k, "lr_g": generator_lr(cfg, epoch),
                  **{f"train_{key}": v / max(k, 1) for key, v in sums.items()},
                  **validate(gen, sample_stream(refs, counts, cfg, "val", None), device)}
        record["seconds"] = time.perf_counter() - t0
        history.append(record)
        log.info("epoch %d/%d: train mse %.2f, val mse %.2f (copy-last %.2f), %.1f s",
                 epoch + 1, cfg.epochs, record["train_mse"], record["val_mse"],
                 record["val_mse_last"], record["seconds"])
        extra = {"train": {"epoch": epoch + 1, "config": cfg.to_dict(), "history": history,
                           "videos": [r.rel_path for r in refs]},
                 "optim": {"g": opt_g.state_dict(), "d": opt_d.state_dict()}}
        predae.save_checkpoint(out, arch, prep, gen, disc, extra)
    return TrainResult(out, len(history), history, predae.count_parameters(gen),
                       predae.count_parameters(disc))
