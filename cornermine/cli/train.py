"""``cornermine train``: a thin layer over :func:`cornermine.train.train`."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import List, Optional

import typer

from ..config import parse_size
from .common import handle_errors


@handle_errors
def train_cli(
    videos: List[Path] = typer.Argument(..., help="Video files or folders of normal driving."),
    out: Path = typer.Option(..., "--out", "-o", help="Checkpoint to write (rewritten every epoch)."),
    preset: str = typer.Option("paper", help="Model size: paper (~7.2 M parameters) or small (CPU)."),
    schedule: str = typer.Option(
        "fast", help="fast: Adam, minutes on a CPU for small data. paper: SGD batch 3, "
        "cyclic generator LR 1e-7..7e-7 over 20 epochs (peak x0.85 per epoch), D LR 1e-6."),
    epochs: int = typer.Option(5, help="Total number of epochs (with --resume: including done ones)."),
    batch: Optional[int] = typer.Option(None, help="Samples per step [default: 3 paper, 4 fast]."),
    lr: Optional[float] = typer.Option(None, help="fast schedule: Adam learning rate [default: 2e-4]."),
    size: str = typer.Option("512x256", help="Analysis size WIDTHxHEIGHT (multiples of 8); scans must match."),
    history: int = typer.Option(8, help="n, the number of previous frames fed to the model."),
    fps: Optional[float] = typer.Option(None, help="Resample videos to this rate [default: source rate]."),
    image_fps: float = typer.Option(10.0, help="Frame rate of image-folder videos."),
    residual: bool = typer.Option(True, help="Add the last frame to the output (start as copy-last)."),
    val_fraction: float = typer.Option(0.1, help="Last fraction of each video held out for validation."),
    shuffle_buffer: int = typer.Option(64, help="Samples held for shuffling (memory bound)."),
    max_steps: Optional[int] = typer.Option(None, help="Cap optimiser steps per epoch."),
    seed: int = typer.Option(0, help="Seed for initialisation and shuffling."),
    resume: bool = typer.Option(False, "--resume", help="Continue the checkpoint already at --out."),
    device: str = typer.Option("auto", help="auto, cpu or cuda."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bars."),
) -> None:
    """Train the predictive autoencoder on VIDEOS and write the checkpoint to --out.

    Example: cornermine train videos/ --out model.pt --preset small --epochs 2
    """
    from ..models import predae
    from ..train import TrainConfig, train

    cfg = TrainConfig(size=parse_size(size), history=history, fps=fps, image_fps=image_fps,
                      preset=preset, residual=residual, schedule=schedule, epochs=epochs,
                      batch=batch, lr=lr, val_fraction=val_fraction, shuffle_buffer=shuffle_buffer,
                      seed=seed, device=device, max_steps=max_steps)
    arch = predae.make_arch(preset, history, residual)
    n_g = predae.count_parameters(predae.Generator(arch))
    n_d = predae.count_parameters(predae.Discriminator(arch))
    typer.echo(f"preset {preset}: generator {n_g:,} parameters, discriminator {n_d:,}", err=True)
    result = train(videos, out, cfg, resume=resume, progress=not quiet and sys.stderr.isatty())
    last = result.history[-1] if result.history else {}
    typer.echo(f"{result.path}\tepochs {result.epochs}\tval_mse {last.get('val_mse', float('nan')):.2f}"
               f"\tval_mse_last {last.get('val_mse_last', float('nan')):.2f}")
