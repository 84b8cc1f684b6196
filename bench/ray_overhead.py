"""What does the Ray executor cost (or gain) against the local one on this machine?

Generates V videos of F frames (OpenCV, mp4v), then scans them into fresh
output folders with ``--executor local`` and ``--executor ray`` (1 worker,
and one per CPU), all in this process, and prints wall seconds, frames/s and
the ratio to local. Ray's start-up (``ray.init`` of a private local instance)
is timed separately and excluded from the scans, as on a standing cluster;
the actors' start-up (imports, model loading) is included. Finally checks
that every Ray output equals the local one.

Usage: python bench/ray_overhead.py [--videos 8] [--frames 120] [--size 640x360]
       [--segmenter none] [--predictor flow]
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import cv2
import numpy as np
import pyarrow.parquet as pq
from machine import machine_line  # noqa: E402

import cornermine
from cornermine.api import scan
from cornermine.config import ScanConfig, ScanOptions, parse_size
from cornermine.corpus.read import read_corpus


def machine() -> str:
    """bench/machine.py's line plus the versions this benchmark depends on."""
    import ray

    return machine_line().removeprefix("machine: ") + f"; ray {ray.__version__}, cornermine {cornermine.__version__}"


def make_videos(root: Path, n: int, frames: int, size: tuple[int, int]) -> None:
    w, h = size
    rng = np.random.default_rng(0)
    for k in range(n):
        tex = cv2.GaussianBlur(rng.integers(0, 255, (h, w + 2 * frames, 3), dtype=np.uint8),
                               (7, 7), 0)
        vw = cv2.VideoWriter(str(root / f"drive{k:03d}.mp4"), cv2.VideoWriter_fourcc(*"mp4v"),
                             25, (w, h))
        for i in range(frames):
            vw.write(np.ascontiguousarray(tex[:, 2 * i:2 * i + w]))
        vw.release()


def same(a: Path, b: Path) -> bool:
    ta = sorted((a / "scores").glob("*.parquet"))
    tb = sorted((b / "scores").glob("*.parquet"))
    if [p.name for p in ta] != [p.name for p in tb]:
        return False
    return all(pq.read_table(x).equals(pq.read_table(y)) for x, y in zip(ta, tb)) and \
        read_corpus(a).equals(read_corpus(b))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--videos", type=int, default=8)
    ap.add_argument("--frames", type=int, default=120)
    ap.add_argument("--size", default="640x360", help="source video size WxH")
    ap.add_argument("--segmenter", default="none")
    ap.add_argument("--predictor", default="flow")
    args = ap.parse_args()
    import ray

    work = Path(tempfile.mkdtemp(prefix="cm_raybench_"))
    vids = work / "vids"
    vids.mkdir()
    make_videos(vids, args.videos, args.frames, parse_size(args.size))
    cfg = ScanConfig(segmenter=args.segmenter, predictor=args.predictor, seg_size=(512, 256))
    print(f"machine: {machine()}")
    print(f"{args.videos} videos x {args.frames} frames at {args.size}, segmenter "
          f"{args.segmenter}, predictor {args.predictor}, analysis {cfg.size[0]}x{cfg.size[1]}")
    t0 = time.perf_counter()
    ray.init(num_cpus=os.cpu_count(), include_dashboard=False, log_to_driver=False)
    print(f"{'ray.init (local instance, not in the scans below)':<44} {time.perf_counter() - t0:7.2f} s")
    cpus = int(ray.cluster_resources().get("CPU", 1))
    runs = [("local", "local", 0), ("ray, 1 worker", "ray", 1), (f"ray, {cpus} workers", "ray", cpus)]
    base = None
    outs = {}
    for label, executor, workers in runs:
        out = work / label.replace(" ", "_").replace(",", "")
        t0 = time.perf_counter()
        s = scan([vids], out, cfg, ScanOptions(progress=False, executor=executor, workers=workers))
        dt = time.perf_counter() - t0
        base = base or dt
        outs[label] = out
        print(f"{label:<44} {dt:7.2f} s  {s.frames_scanned / dt:7.1f} frames/s  "
              f"x{dt / base:.2f} of local")
    ray.shutdown()
    ok = all(same(outs["local"], o) for o in outs.values())
    print(f"Ray tables identical to local: {ok}")
    shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
