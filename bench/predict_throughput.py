"""Throughput of the learned predictor: inference frames/s and training steps/s.

Usage: python bench/predict_throughput.py [--size 512x256] [--history 8]
       [--presets paper,small] [--seconds 10] [--device auto] [--threads N]

Inference runs ``AEPredictor.predict`` (uint8 windows in, float32 frames out,
as a scan calls it) on random windows; a training step is one discriminator
and one generator update (``cornermine.train.train_step``) at the fast
schedule's batch. Each figure is the median of timed repetitions after one
warm-up, and is printed with the machine it was measured on.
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
from cornermine.models import predae
from cornermine.train import DEFAULT_BATCH, make_optimizers, train_step, TrainConfig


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


def bench_preset(preset: str, size: tuple[int, int], history: int, seconds: float,
                 device: torch.device, infer_batch: int) -> dict:
    w, h = size
    arch = predae.make_arch(preset, history)
    torch.manual_seed(0)
    gen, disc = predae.Generator(arch), predae.Discriminator(arch)
    rng = np.random.default_rng(0)
    windows = rng.integers(0, 256, (infer_batch, history, h, w), dtype=np.uint8)
    pred = predae.AEPredictor(gen, "0" * 64, device, batch=infer_batch)
    t_inf = timed(lambda: pred.predict(windows), seconds)
    cfg = TrainConfig(size=size, history=history, preset=preset, device=str(device))
    gen.train().to(device)
    disc.train().to(device)
    opt_g, opt_d = make_optimizers(cfg, gen, disc)
    batch = DEFAULT_BATCH["fast"]
    x = torch.from_numpy(windows[:batch]).float().to(device)
    if len(x) < batch:
        x = x.repeat(batch, 1, 1, 1)[:batch]
    y = x[:, -1].clone()
    t_step = timed(lambda: train_step(gen, disc, opt_g, opt_d, x, y, 0.25), seconds)
    return {"preset": preset, "gen_params": predae.count_parameters(gen),
            "disc_params": predae.count_parameters(disc), "infer_fps": infer_batch / t_inf,
            "steps_s": 1.0 / t_step, "train_batch": batch}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", default="512x256", help="WIDTHxHEIGHT analysis size")
    ap.add_argument("--history", type=int, default=8)
    ap.add_argument("--presets", default="paper,small")
    ap.add_argument("--seconds", type=float, default=10.0, help="timing per figure, s")
    ap.add_argument("--batch", type=int, default=8, help="inference batch, frames")
    ap.add_argument("--device", default="auto")
    ap.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    size = parse_size(args.size)
    device = predae.pick_device(args.device)
    print(machine())
    print(f"size {size[0]}x{size[1]}, n = {args.history}, device {device}, "
          f"inference batch {args.batch}, training batch {DEFAULT_BATCH['fast']} (fast schedule)")
    print(f"{'preset':<8} {'G params':>10} {'D params':>10} {'infer frames/s':>15} "
          f"{'train steps/s':>14} {'train samples/s':>16}")
    for preset in args.presets.split(","):
        r = bench_preset(preset.strip(), size, args.history, args.seconds, device, args.batch)
        print(f"{r['preset']:<8} {r['gen_params']:>10,} {r['disc_params']:>10,} "
              f"{r['infer_fps']:>15.2f} {r['steps_s']:>14.3f} "
              f"{r['steps_s'] * r['train_batch']:>16.2f}", flush=True)


if __name__ == "__main__":
    main()
