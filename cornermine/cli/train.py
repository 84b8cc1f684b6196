"""``cornermine train``: a thin layer over :func:`cornermine.training.run.train`."""

from __future__ import annotations

from pathlib import Path

import typer

from cornermine.api import TrainConfig, learned_kinds, recipe_class
from cornermine.cli.common import (
    emit_summary,
    handle_errors,
    log,
    set_quiet,
    show_progress,
)
from cornermine.cli.options import deprecated_alias, field_default, prefer, quiet_option
from cornermine.config import parse_size
from cornermine.errors import UsageError
from cornermine.settings import format_value


def set_threads(threads: int | None) -> None:
    """Set torch's intra-op thread count (a process-wide setting, so only the CLI does it)."""
    if threads is not None:
        if threads < 1:
            raise UsageError(f"--threads must be >= 1, got {threads}")
        import torch

        torch.set_num_threads(threads)


def parameter_line(cfg) -> str:
    """"generator N parameters, discriminator M" for the AE, "N parameters" for PredNet."""
    return recipe_class(cfg.arch).describe(cfg)


_O = typer.Option


def _d(name: str):
    return field_default(TrainConfig, name)


@handle_errors
def train_cli(
    videos: list[Path] = typer.Argument(..., help="Video files or folders of normal driving."),
    model: Path | None = _O(None, "--model", "-m", metavar="PATH",
                               help="Checkpoint to write (rewritten every epoch)."),
    old_out: Path | None = deprecated_alias("--out", "-o", instead="--model"),
    arch: str = _O(_d("arch"), metavar="|".join(learned_kinds()),
                   help="ae (the predictive autoencoder), prednet (Lotter et al.) or flowres "
                   "(a residual over the flow prediction)."),
    preset: str = _O(_d("preset"), metavar="auto|paper|small",
                     help="Model size: paper (ae ~7.2 M, prednet 6.9 M parameters) or small "
                     "(ae 87 k, prednet 0.77 M); auto: paper on a GPU, small on a CPU."),
    schedule: str = _O(
        _d("schedule"), metavar="fast|paper",
        help="fast: Adam, minutes on a CPU for small data. paper: SGD batch 3, "
        "cyclic generator LR 1e-7..7e-7 over 20 epochs (peak x0.85 per epoch), D LR 1e-6."),
    epochs: int = _O(_d("epochs"), metavar="N",
                     help="Total epochs (with --resume: including those done)."),
    batch_size: int | None = _O(_d("batch"), "--batch-size", metavar="N",
                                   help="Samples per optimiser step; default: 3 paper, 4 fast."),
    old_batch: int | None = deprecated_alias("--batch", instead="--batch-size"),
    lr: float | None = _O(_d("lr"), metavar="LR",
                             help="fast schedule: Adam learning rate; default: ae 2e-4, prednet and flowres 1e-3."),
    upper_weight: float = _O(_d("upper_weight"), metavar="W",
                             help="prednet: loss weight of the layers above 0 (0: L_0, 0.1: L_all)."),
    size: str = _O(format_value(_d("size")), metavar="WxH",
                   help="Analysis size (multiples of 8); scans must match."),
    history: int = _O(_d("history"), metavar="N",
                      help="n, the number of previous frames fed to the model."),
    fps: float | None = _O(_d("fps"), metavar="FPS",
                              help="Resample to this rate; default: the source rate."),
    image_fps: float = _O(_d("image_fps"), metavar="FPS", help="Frame rate of image-folder videos."),
    residual: bool = _O(_d("residual"), help="Add the last frame to the output (start as copy-last)."),
    val_fraction: float = _O(_d("val_fraction"), metavar="F",
                             help="Last fraction of each video held out for validation."),
    shuffle_buffer: int = _O(_d("shuffle_buffer"), metavar="N",
                             help="Samples held for shuffling (the memory bound)."),
    max_steps: int | None = _O(_d("max_steps"), metavar="N",
                                  help="Cap the optimiser steps per epoch."),
    seed: int = _O(_d("seed"), metavar="N", help="Seed for initialisation and shuffling."),
    resume: bool = _O(False, "--resume", help="Continue the checkpoint already at --model."),
    device: str = _O(_d("device"), metavar="DEVICE", help="auto, cpu or cuda."),
    threads: int | None = _O(None, metavar="N",
                                help="torch CPU threads; 1 is fastest on a busy machine."),
    quiet: bool = quiet_option(),
) -> None:
    """Train a predictor (the predictive autoencoder or PredNet) on VIDEOS, write it to --model.

    Example: cornermine train videos/ --model model.pt --preset small --epochs 2
    """
    model = prefer(model, old_out, "--out", "--model")
    batch = prefer(batch_size, old_batch, "--batch", "--batch-size")
    if model is None:
        raise UsageError("no checkpoint to write: pass --model PATH")
    set_threads(threads)
    cfg = TrainConfig(size=parse_size(size), history=history, fps=fps, image_fps=image_fps,
                      preset=preset, residual=residual, schedule=schedule, epochs=epochs,
                      batch=batch, lr=lr, val_fraction=val_fraction, shuffle_buffer=shuffle_buffer,
                      seed=seed, device=device, max_steps=max_steps, arch=arch,
                      upper_weight=upper_weight)
    set_quiet(quiet)
    log.info("%s preset %s: %s", arch, cfg.preset, parameter_line(cfg))
    from cornermine.api import train  # torch: only once training starts

    result = train(videos, model, cfg, resume=resume, progress=show_progress(quiet))
    last = result.history[-1] if result.history else {}
    nan = float("nan")
    emit_summary("train_summary",
                 f"{result.path}\tepochs {result.epochs}\tval_mse {last.get('val_mse', nan):.2f}"
                 f"\tval_mse_last {last.get('val_mse_last', nan):.2f}",
                 {"model": str(result.path), "epochs": result.epochs, **last}, quiet=quiet)
