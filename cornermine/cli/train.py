"""``cornermine train``: a thin layer over :func:`cornermine.train.train`."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import List, Optional

import typer

from ..config import parse_size
from ..errors import UsageError
from .common import handle_errors


def set_threads(threads: int | None) -> None:
    """Set torch's intra-op thread count (a process-wide setting, so only the CLI does it)."""
    if threads is not None:
        if threads < 1:
            raise UsageError(f"--threads must be >= 1, got {threads}")
        import torch

        torch.set_num_threads(threads)


def parameter_line(cfg) -> str:
    """"generator N parameters, discriminator M" for the AE, "N parameters" for PredNet."""
    from ..models import predae, prednet

    if cfg.arch == "prednet":
        return f"{predae.count_parameters(prednet.PredNet(prednet.make_arch(cfg.preset))):,} parameters"
    arch = predae.make_arch(cfg.preset, cfg.history, cfg.residual)
    return (f"generator {predae.count_parameters(predae.Generator(arch)):,} parameters, "
            f"discriminator {predae.count_parameters(predae.Discriminator(arch)):,}")


_O = typer.Option


@handle_errors
def train_cli(
    videos: List[Path] = typer.Argument(..., help="Video files or folders of normal driving."),
    out: Path = _O(..., "--out", "-o", help="Checkpoint to write (rewritten every epoch)."),
    arch: str = _O("ae", help="ae (the predictive autoencoder) or prednet (Lotter et al.)."),
    preset: str = _O("paper", help="Model size: paper (ae ~7.2 M, prednet 6.9 M parameters) "
                     "or small (CPU)."),
    schedule: str = _O(
        "fast", help="fast: Adam, minutes on a CPU for small data. paper: SGD batch 3, "
        "cyclic generator LR 1e-7..7e-7 over 20 epochs (peak x0.85 per epoch), D LR 1e-6."),
    epochs: int = _O(5, help="Total epochs (with --resume: including those done)."),
    batch: Optional[int] = _O(None, help="Samples per step (default: 3 paper, 4 fast)."),
    lr: Optional[float] = _O(
        None, help="fast schedule: Adam learning rate (default: ae 2e-4, prednet 1e-3)."),
    upper_weight: float = _O(
        0.0, help="prednet: loss weight of the layers above 0 (0: L_0, 0.1: L_all)."),
    size: str = _O("512x256", help="Analysis size WxH (multiples of 8); scans must match."),
    history: int = _O(8, help="n, the number of previous frames fed to the model."),
    fps: Optional[float] = _O(None, help="Resample to this rate (default: the source rate)."),
    image_fps: float = _O(10.0, help="Frame rate of image-folder videos."),
    residual: bool = _O(True, help="Add the last frame to the output (start as copy-last)."),
    val_fraction: float = _O(0.1, help="Last fraction of each video held out for validation."),
    shuffle_buffer: int = _O(64, help="Samples held for shuffling (the memory bound)."),
    max_steps: Optional[int] = _O(None, help="Cap the optimiser steps per epoch."),
    seed: int = _O(0, help="Seed for initialisation and shuffling."),
    resume: bool = _O(False, "--resume", help="Continue the checkpoint already at --out."),
    device: str = _O("auto", help="auto, cpu or cuda."),
    threads: Optional[int] = _O(None, help="torch CPU threads; 1 is fastest on a busy machine."),
    quiet: bool = _O(False, "--quiet", "-q", help="No progress bars."),
) -> None:
    """Train a predictor (the predictive autoencoder or PredNet) on VIDEOS, write it to --out.

    Example: cornermine train videos/ --out model.pt --preset small --epochs 2
    """
    from ..train import TrainConfig, train

    set_threads(threads)
    cfg = TrainConfig(size=parse_size(size), history=history, fps=fps, image_fps=image_fps,
                      preset=preset, residual=residual, schedule=schedule, epochs=epochs,
                      batch=batch, lr=lr, val_fraction=val_fraction, shuffle_buffer=shuffle_buffer,
                      seed=seed, device=device, max_steps=max_steps, arch=arch,
                      upper_weight=upper_weight)
    typer.echo(f"{arch} preset {preset}: {parameter_line(cfg)}", err=True)
    result = train(videos, out, cfg, resume=resume, progress=not quiet and sys.stderr.isatty())
    last = result.history[-1] if result.history else {}
    nan = float("nan")
    typer.echo(f"{result.path}\tepochs {result.epochs}\tval_mse {last.get('val_mse', nan):.2f}"
               f"\tval_mse_last {last.get('val_mse_last', nan):.2f}")
