"""Segmentation throughput, and how much of a full scan is segmentation + prediction.

Prints, with the machine it ran on:

1. ESPNetv2 frames/s through ``Segmenter.segment`` (resize + normalise + network + logit
   resize to the 512x256 analysis grid + argmax) at seg sizes 512x256 and 1024x512, for
   batch sizes 1 and 8, on real 1280x720 frames;
2. end-to-end ``cornermine.api.scan`` frames/s of one clip with ESPNetv2, and, measured in
   the same process on the same decoded frames, segmentation alone and prediction alone.
   ratio = scan fps / (1 / (1/seg fps + 1/pred fps)); 1.0 means decode, scoring and I/O
   cost nothing, 0.9 means they add about 10 %.

Usage: CORNERMINE_MODELS=../shared/models python bench/segment_throughput.py
       [--video ../shared/data/videos/vd_test_video.mp4] [--device cpu] [--threads N]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine import machine_line  # noqa: E402

import numpy as np
import torch

from cornermine.api import scan
from cornermine.config import ScanConfig
from cornermine.models.registry import default_locations
from cornermine.predict import HistoryWindows, build_predictor
from cornermine.segment import build_segmenter
from cornermine.video import discover, iter_chunks, to_analysis_grey

DEFAULT_VIDEO = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "videos" / "vd_test_video.mp4"


def machine() -> str:
    return machine_line().removeprefix("machine: ")


def decode(video: Path, batch: int = 16, fps: float | None = None) -> list:
    return list(iter_chunks(discover([video])[0], batch=batch, fps=fps))


def timed(fn, min_s: float = 3.0, min_reps: int = 2) -> tuple[float, int]:
    """(seconds per call, calls) after one warm-up call."""
    fn()
    reps, t0 = 0, time.perf_counter()
    while reps < min_reps or time.perf_counter() - t0 < min_s:
        fn()
        reps += 1
    return (time.perf_counter() - t0) / reps, reps


def seg_throughput(frames: np.ndarray, device: str, out_hw=(256, 512)) -> None:
    print("segment() frames/s, ESPNetv2 s=2.0, float32 on CPU / float16 on CUDA, "
          f"source {frames.shape[2]}x{frames.shape[1]}, output {out_hw[1]}x{out_hw[0]}")
    for seg_size in ((512, 256), (1024, 512)):
        for batch in (1, 8):
            cfg = ScanConfig(seg_size=seg_size, device=device)
            seg = build_segmenter(cfg, locations=default_locations(), max_batch=batch)
            chunk = np.ascontiguousarray(frames[np.arange(batch) % len(frames)])
            per_call, reps = timed(lambda: seg.segment(chunk, out_hw))
            print(f"  seg {seg_size[0]}x{seg_size[1]}  batch {batch}: {batch / per_call:7.2f} frames/s"
                  f"  ({per_call * 1000 / batch:.0f} ms/frame, {reps} reps)")


def end_to_end(video: Path, cfg: ScanConfig) -> None:
    print(f"end to end: {video.name}, seg {cfg.seg_size[0]}x{cfg.seg_size[1]}, analysis "
          f"{cfg.size[0]}x{cfg.size[1]}, predictor {cfg.predictor}, batch {cfg.batch}")
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        summary = scan([video], Path(tmp) / "out", cfg, progress=False)
        scan_s = time.perf_counter() - t0
    n = summary.frames_scanned
    chunks = decode(video, cfg.batch, cfg.fps)
    # The scan segments and predicts only frames that have n predecessors; so do we.
    history, work = HistoryWindows(cfg.history), []
    for c in chunks:
        win, pos = history.push(to_analysis_grey(c.rgb, cfg.size))
        if len(pos):
            work.append((c.rgb[pos], win))
    seg = build_segmenter(cfg, locations=default_locations())
    w, h = cfg.size
    t0 = time.perf_counter()
    for rgb, _ in work:
        seg.segment(rgb, (h, w))
    seg_s = time.perf_counter() - t0
    predictor = build_predictor(cfg)
    t0 = time.perf_counter()
    for _, win in work:
        predictor.predict(win)
    pred_s = time.perf_counter() - t0
    # all rates per frame of the video, so that the three are comparable
    scan_fps, seg_fps, pred_fps = n / scan_s, n / seg_s, n / pred_s
    both = 1 / (1 / seg_fps + 1 / pred_fps)
    print(f"  scan {scan_fps:6.2f} frames/s ({n} frames in {scan_s:.1f} s, model loading included)")
    print(f"  segmentation alone {seg_fps:6.2f} frames/s; prediction alone {pred_fps:6.2f} frames/s; "
          f"both {both:6.2f} frames/s")
    print(f"  ratio scan / (seg + pred) = {scan_fps / both:.3f}  "
          f"(overhead of decode, scoring and I/O: {100 * (1 - scan_fps / both):.1f} %)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--video", type=Path, default=DEFAULT_VIDEO)
    ap.add_argument("--device", default="auto")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--skip-scan", action="store_true")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    print(machine())
    chunks = decode(args.video, batch=8)
    seg_throughput(chunks[0].rgb, args.device)
    if not args.skip_scan:
        for seg_size in ((512, 256), (1024, 512)):
            end_to_end(args.video, ScanConfig(seg_size=seg_size, device=args.device))


if __name__ == "__main__":
    main()
