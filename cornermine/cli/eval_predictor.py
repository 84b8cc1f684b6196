"""``cornermine eval-predictor``: a thin layer over ``evaluation.predictors.evaluate_predictors``."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from cornermine.api import (
    BASELINES,
    PREDICTORS,
    TrainConfig,
    learned_kinds,
)
from cornermine.cli.common import emit_summary, handle_errors, set_quiet, show_progress
from cornermine.cli.options import field_default, quiet_option
from cornermine.cli.train import set_threads
from cornermine.config import ScanConfig, parse_size
from cornermine.settings import format_value


def _scan(name: str):
    return field_default(ScanConfig, name)


def _train(name: str):
    return field_default(TrainConfig, name)


@handle_errors
def eval_predictor_cli(
    videos: list[Path] = typer.Argument(..., help="Video files or folders to test on."),
    predictor: list[str] = typer.Option(
        [], "--predictor", "-p", metavar="SPEC",
        help=f"{' or '.join(PREDICTORS[k].spec(k) for k in learned_kinds())}, or any other "
             f"--predictor of scan, e.g. flow-splat (repeatable); {' and '.join(BASELINES)} are always added."),
    leave_one_out: bool = typer.Option(
        False, "--leave-one-out", help="Per video, train each --arch on the others, test on it."),
    arch: str = typer.Option(",".join(learned_kinds()), metavar="LIST",
                             help="--leave-one-out: models to train, comma-separated."),
    size: str = typer.Option(format_value(_scan("size")), metavar="WxH", help="Analysis size."),
    history: int = typer.Option(_scan("history"), metavar="N", help="n, the number of previous frames."),
    fps: float | None = typer.Option(_scan("fps"), metavar="FPS",
                                       help="Resample to this rate; default: the source rate."),
    image_fps: float = typer.Option(_scan("image_fps"), metavar="FPS", help="Frame rate of image-folder videos."),
    batch: int = typer.Option(_scan("batch"), metavar="N", help="Frames decoded and predicted per batch."),
    preset: str = typer.Option(_train("preset"), metavar="auto|paper|small",
                               help="--leave-one-out: model size, paper or small; auto: paper on a GPU, "
                                    "small on a CPU."),
    schedule: str = typer.Option(_train("schedule"), metavar="fast|paper",
                                 help="--leave-one-out: training schedule, fast or paper."),
    epochs: int = typer.Option(_train("epochs"), metavar="N", help="--leave-one-out: epochs per fold."),
    residual: bool = typer.Option(_train("residual"), help="--leave-one-out: residual model (see train)."),
    seed: int = typer.Option(_train("seed"), metavar="N", help="--leave-one-out: seed."),
    work_dir: Path | None = typer.Option(None, metavar="DIR", help="--leave-one-out: keep fold models here."),
    as_json: bool = typer.Option(False, "--json", help="Print JSON instead of a table."),
    device: str = typer.Option(_scan("device"), metavar="DEVICE", help="auto, cpu or cuda."),
    threads: int | None = typer.Option(
        None, metavar="N", help="torch CPU threads; 1 is fastest on a busy machine."),
    quiet: bool = quiet_option("no progress bars, no table"),
) -> None:
    """Report MSE, PSNR and SSIM of predictors on VIDEOS, per video and averaged.

    Example: cornermine eval-predictor videos/ --leave-one-out --preset small --epochs 2
    """
    set_quiet(quiet)
    set_threads(threads)
    cfg = ScanConfig(size=parse_size(size), history=history, fps=fps, image_fps=image_fps,
                     batch=batch, device=device)
    loo = None
    if leave_one_out:
            loo = [TrainConfig(size=cfg.size, history=history, fps=fps, image_fps=image_fps,
                           preset=preset, schedule=schedule, epochs=epochs, residual=residual,
                           seed=seed, device=device, arch=a.strip())
               for a in dict.fromkeys(arch.split(",")) if a.strip()]
    from cornermine.api import evaluate_predictors, format_table  # the predictors' modules

    report = evaluate_predictors(videos, predictor, cfg, leave_one_out=loo, work_dir=work_dir,
                                 progress=show_progress(quiet))
    if as_json:
        typer.echo(json.dumps(report, indent=2))
    else:
        emit_summary("eval_predictor_summary", format_table(report), report, quiet=quiet)
