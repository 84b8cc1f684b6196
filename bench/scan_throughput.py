"""End-to-end scan throughput vs decoding alone, on the shared real clips.

Usage: python bench/scan_throughput.py [VIDEO_DIR] [--segmenter none|espnetv2]

Prints frames/s for: decoding alone (decode + resize to the analysis size),
and full scans with the `last` and `flow` predictors (and ESPNetv2 when asked),
with peak memory and the machine. Every figure comes from this one process.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from machine import machine_line, peak_rss_mib  # noqa: E402

from cornermine import ScanConfig, scan  # noqa: E402
from cornermine.video import discover, iter_chunks, to_analysis_grey  # noqa: E402

DEFAULT_VIDEOS = Path(__file__).resolve().parents[2] / "shared" / "data" / "videos"


def decode_fps(videos: Path, cfg: ScanConfig) -> tuple[float, int]:
    t0, n = time.perf_counter(), 0
    for ref in discover([videos]):
        for chunk in iter_chunks(ref, cfg.batch, cfg.fps, cfg.image_fps):
            to_analysis_grey(chunk.rgb, cfg.size)
            n += len(chunk.frame)
    return n / (time.perf_counter() - t0), n


def scan_fps(videos: Path, cfg: ScanConfig) -> float:
    with tempfile.TemporaryDirectory() as out:
        s = scan([videos], out, cfg, progress=False)
    return s.fps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("videos", nargs="?", type=Path, default=DEFAULT_VIDEOS)
    ap.add_argument("--segmenter", default="none")
    ap.add_argument("--seg-size", default="1024x512")
    ap.add_argument("--repeat", type=int, default=2, help="runs per figure; the best is shown")
    args = ap.parse_args()
    w, h = map(int, args.seg_size.split("x"))
    print(machine_line())
    base = ScanConfig(segmenter=args.segmenter, seg_size=(w, h))
    dec, n = max(decode_fps(args.videos, base) for _ in range(args.repeat))
    print(f"videos: {args.videos} ({n} frames), analysis size {base.size[0]}x{base.size[1]}, "
          f"segmenter {args.segmenter}")
    print(f"{'stage':<28} {'frames/s':>9} {'vs decode':>10}")
    print(f"{'decode + resize':<28} {dec:9.1f} {1.0:10.2f}")
    for predictor in ("last", "flow"):
        fps = max(scan_fps(args.videos, base.replace(predictor=predictor))
                  for _ in range(args.repeat))
        print(f"{'scan, predictor ' + predictor:<28} {fps:9.1f} {fps / dec:10.2f}")
    print(f"peak RSS: {peak_rss_mib():.0f} MiB")


if __name__ == "__main__":
    main()
