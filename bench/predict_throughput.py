"""Throughput of the predictors: inference frames/s and training steps/s.

Usage: python bench/predict_throughput.py [--size 512x256] [--history 8]
       [--presets paper,small] [--archs ae,prednet] [--seconds 10] [--infer-only]
       [--device auto] [--threads N]

Inference pushes a chunk of random frames through the predictor's per-video
stream (``open_stream(n).push``, as a scan calls it: the AE and flow map
windows of n frames, PredNet advances its recurrent state frame by frame).
A training step is, for the AE, one discriminator and one generator update
(``cornermine.training.run.train_step``) at the fast schedule's batch 4; for PredNet
one Adam update on 4 sequences of n + 1 frames (``PredNetRecipe.step``).
``flow`` (DIS optical flow) is printed as the training-free reference. Each
figure is the median of timed repetitions after one warm-up, and is printed
with the machine it was measured on; all rows come from one run.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine import machine_line  # noqa: E402

from cornermine.config import parse_size
from cornermine.models import checkpoint
from cornermine.predict import predae, prednet
from cornermine.predict.flow import FlowPredictor
from cornermine.training.prednet import PredNetRecipe
from cornermine.training.run import TrainConfig, make_optimizers, train_step


def machine() -> str:
    return machine_line().removeprefix("machine: ")


def timed(fn, seconds: float, min_reps: int = 3) -> float:
    """Median wall seconds of ``fn()`` over repetitions filling about ``seconds``."""
    fn()  # warm-up
    times: list[float] = []
    start = time.perf_counter()
    while len(times) < min_reps or time.perf_counter() - start < seconds:
        t = time.perf_counter()
        fn()
        if torch.cuda.is_available():
            torch.cuda.synchronize()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def _frames(n: int, size: tuple[int, int]) -> np.ndarray:
    """(n, H, W) uint8 random grey frames."""
    return np.random.default_rng(0).integers(0, 256, (n, size[1], size[0]), dtype=np.uint8)


def infer_fps(predictor, size: tuple[int, int], history: int, chunk: int,
              seconds: float) -> float:
    """Frames/s of ``predictor.open_stream(history).push`` on chunks after the first n frames."""
    stream = predictor.open_stream(history)
    stream.push(_frames(history, size))  # fill the history (and the recurrent state)
    grey = _frames(chunk, size)
    return chunk / timed(lambda: stream.push(grey), seconds)


def bench_ae(preset: str, size: tuple[int, int], history: int, seconds: float,
             device: torch.device, chunk: int, train: bool = True) -> dict:
    arch = predae.make_arch(preset, history)
    torch.manual_seed(0)
    gen, disc = predae.Generator(arch), predae.Discriminator(arch)
    fps = infer_fps(predae.AEPredictor(gen, "0" * 64, device, batch=chunk), size, history,
                    chunk, seconds)
    row = {"name": f"ae {preset}", "params": checkpoint.count_parameters(gen), "infer_fps": fps,
           "steps_s": None, "train_batch": 0}
    if not train:
        return row
    cfg = TrainConfig(size=size, history=history, preset=preset, device=str(device))
    gen.train().to(device)
    disc.train().to(device)
    opt_g, opt_d = make_optimizers(cfg, gen, disc)
    x = torch.from_numpy(_frames(cfg.batch_size * history, size)).float().to(device)
    x = x.reshape(cfg.batch_size, history, size[1], size[0])
    y = x[:, -1].clone()
    t_step = timed(lambda: train_step(gen, disc, opt_g, opt_d, x, y, 0.25), seconds)
    return {**row, "steps_s": 1.0 / t_step, "train_batch": cfg.batch_size}


def bench_prednet(preset: str, size: tuple[int, int], history: int, seconds: float,
                  device: torch.device, chunk: int, train: bool = True) -> dict:
    cfg = TrainConfig(size=size, history=history, preset=preset, device=str(device),
                      arch="prednet")
    torch.manual_seed(0)
    recipe = PredNetRecipe(cfg, device)
    fps = infer_fps(prednet.PredNetPredictor(recipe.model, "0" * 64, device), size, history,
                    chunk, seconds)
    row = {"name": f"prednet {preset}", "params": prednet.count_parameters(recipe.model),
           "infer_fps": fps, "steps_s": None, "train_batch": 0}
    if not train:
        return row
    recipe.start()
    recipe.train_mode(True)
    x = torch.from_numpy(_frames(cfg.batch_size * history, size)).float().to(device)
    x = x.reshape(cfg.batch_size, history, size[1], size[0])
    y = x[:, -1].clone()
    t_step = timed(lambda: recipe.step(x, y, 0.0), seconds)
    return {**row, "steps_s": 1.0 / t_step, "train_batch": cfg.batch_size}


def bench_flow(size: tuple[int, int], history: int, seconds: float, chunk: int) -> dict:
    fps = infer_fps(FlowPredictor(), size, history, chunk, seconds)
    return {"name": "flow", "params": 0, "infer_fps": fps, "steps_s": None, "train_batch": 0}


BENCHES = {"ae": bench_ae, "prednet": bench_prednet}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", default="512x256", help="WIDTHxHEIGHT analysis size")
    ap.add_argument("--history", type=int, default=8)
    ap.add_argument("--presets", default="paper,small")
    ap.add_argument("--archs", default="ae,prednet", help="learned predictors to time")
    ap.add_argument("--seconds", type=float, default=10.0, help="timing per figure, s")
    ap.add_argument("--batch", type=int, default=8, help="inference chunk, frames")
    ap.add_argument("--infer-only", action="store_true",
                    help="skip training steps (the paper presets take minutes per step on a CPU)")
    ap.add_argument("--device", default="auto")
    ap.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    size = parse_size(args.size)
    device = predae.pick_device(args.device)
    print(machine())
    print(f"size {size[0]}x{size[1]}, n = {args.history}, device {device}, "
          f"inference chunk {args.batch} frames, training batch 4")
    print(f"{'predictor':<14} {'params':>10} {'infer frames/s':>15} "
          f"{'train steps/s':>14} {'train samples/s':>16}")
    rows = [lambda: bench_flow(size, args.history, args.seconds, args.batch)]
    for arch in args.archs.split(","):
        for preset in args.presets.split(","):
            rows.append(lambda a=arch.strip(), p=preset.strip(): BENCHES[a](
                p, size, args.history, args.seconds, device, args.batch, not args.infer_only))
    for row in rows:
        r = row()
        steps = "-" if r["steps_s"] is None else f"{r['steps_s']:.3f}"
        samples = "-" if r["steps_s"] is None else f"{r['steps_s'] * r['train_batch']:.2f}"
        print(f"{r['name']:<14} {r['params']:>10,} {r['infer_fps']:>15.2f} {steps:>14} "
              f"{samples:>16}", flush=True)


if __name__ == "__main__":
    main()
