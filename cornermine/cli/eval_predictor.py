"""``cornermine eval-predictor``: a thin layer over ``evalpred.evaluate_predictors``."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import List, Optional

import typer

from ..config import ScanConfig, parse_size
from .common import handle_errors
from .train import set_threads


@handle_errors
def eval_predictor_cli(
    videos: List[Path] = typer.Argument(..., help="Video files or folders to test on."),
    predictor: List[str] = typer.Option(
        [], "--predictor", "-p",
        help="ae:PATH or prednet:PATH (repeatable); last and flow are always added."),
    leave_one_out: bool = typer.Option(
        False, "--leave-one-out", help="Per video, train each --arch on the others, test on it."),
    arch: str = typer.Option("ae,prednet", help="--leave-one-out: models to train, comma-separated."),
    size: str = typer.Option("512x256", help="Analysis size WIDTHxHEIGHT."),
    history: int = typer.Option(8, help="n, the number of previous frames."),
    fps: Optional[float] = typer.Option(None, help="Resample to this rate (default: source rate)."),
    image_fps: float = typer.Option(10.0, help="Frame rate of image-folder videos."),
    batch: int = typer.Option(16, help="Frames decoded and predicted per batch."),
    preset: str = typer.Option("paper", help="--leave-one-out: model size, paper or small."),
    schedule: str = typer.Option("fast", help="--leave-one-out: training schedule, fast or paper."),
    epochs: int = typer.Option(5, help="--leave-one-out: epochs per fold."),
    residual: bool = typer.Option(True, help="--leave-one-out: residual model (see train)."),
    seed: int = typer.Option(0, help="--leave-one-out: seed."),
    work_dir: Optional[Path] = typer.Option(None, help="--leave-one-out: keep fold models here."),
    as_json: bool = typer.Option(False, "--json", help="Print JSON instead of a table."),
    device: str = typer.Option("auto", help="auto, cpu or cuda."),
    threads: Optional[int] = typer.Option(
        None, help="torch CPU threads; 1 is fastest on a busy machine."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bars."),
) -> None:
    """Report MSE, PSNR and SSIM of predictors on VIDEOS, per video and averaged.

    Example: cornermine eval-predictor videos/ --leave-one-out --preset small --epochs 2
    """
    from ..evalpred import evaluate_predictors, format_table

    set_threads(threads)
    cfg = ScanConfig(size=parse_size(size), history=history, fps=fps, image_fps=image_fps,
                     batch=batch, device=device)
    loo = None
    if leave_one_out:
        from ..train import TrainConfig

        loo = [TrainConfig(size=cfg.size, history=history, fps=fps, image_fps=image_fps,
                           preset=preset, schedule=schedule, epochs=epochs, residual=residual,
                           seed=seed, device=device, arch=a.strip())
               for a in dict.fromkeys(arch.split(",")) if a.strip()]
    report = evaluate_predictors(videos, predictor, cfg, leave_one_out=loo, work_dir=work_dir,
                                 progress=not quiet and sys.stderr.isatty())
    typer.echo(json.dumps(report, indent=2) if as_json else format_table(report))
