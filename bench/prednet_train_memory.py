"""Peak memory and time of PredNet training on the CPU: one epoch of ``cornermine train
--arch prednet`` on a shipped clip, in this process, with the machine it ran on.

Usage: python bench/prednet_train_memory.py [VIDEO] [--preset small] [--size 512x256]
       [--batch 4] [--history 8] [--max-steps N] [--threads 2]

Prints one line per run: preset, size, batch, sequence length (history + 1), optimiser
steps, seconds per step and for the epoch, and the peak resident set size of the process
(``resource.getrusage``: it includes Python, torch and the decoder, not just the graph).
Run one configuration per process: ru_maxrss never goes down.
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import torch  # noqa: E402

from cornermine.config import parse_size  # noqa: E402
from cornermine.training.run import TrainConfig, train  # noqa: E402

DEFAULT_VIDEO = REPO / "examples" / "data" / "vd_test_video.mp4"


def machine() -> str:
    cpu = next((ln.split(":", 1)[1].strip() for ln in open("/proc/cpuinfo") if ln.startswith("model name")),
               platform.processor()) if os.path.exists("/proc/cpuinfo") else platform.processor()
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    return (f"{os.cpu_count()}-core {cpu}, load {load}; Python {platform.python_version()}, "
            f"torch {torch.__version__}, {torch.get_num_threads()} thread(s)")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("video", nargs="?", type=Path, default=DEFAULT_VIDEO)
    ap.add_argument("--preset", default="small")
    ap.add_argument("--size", default="512x256")
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--history", type=int, default=8)
    ap.add_argument("--max-steps", type=int, default=None)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    cfg = TrainConfig(size=parse_size(args.size), history=args.history, preset=args.preset,
                      arch="prednet", batch=args.batch, epochs=1, device="cpu",
                      max_steps=args.max_steps)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        res = train([args.video], Path(tmp) / "p.pt", cfg)
        seconds = time.perf_counter() - t0
    steps = res.history[0]["steps"]
    peak_gib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20  # KiB on Linux
    print(f"{args.video.name}: prednet {cfg.preset}, {args.size}, batch {args.batch}, "
          f"sequences of {args.history + 1} frames: {steps} steps, {seconds / steps:.1f} s/step, "
          f"epoch {seconds:.0f} s (validation included), peak RSS {peak_gib:.2f} GiB")
    print(f"machine: {machine()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
