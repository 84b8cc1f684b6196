"""Peak memory of a scan does not grow with video length.

Usage: python bench/memory_flat.py [--frames 300 1200 4800] [--default]

Writes synthetic 640x360 videos of increasing length, scans each in a fresh
subprocess (segmenter none, predictor last; with ``--default`` the default scan: ESPNetv2,
the flow predictor and every cue) and prints the child's own peak resident memory (VmHWM).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine import machine_line  # noqa: E402

CHILD = """
import sys
sys.path.insert(0, sys.argv[4])
from machine import peak_rss_mib
from cornermine import ScanConfig, ScanOptions, scan
cfg = ScanConfig() if sys.argv[3] == "default" else ScanConfig(segmenter="none", predictor="last")
s = scan([sys.argv[1]], sys.argv[2], cfg, ScanOptions(progress=False))
print(s.frames_scanned, peak_rss_mib())
"""


def write_video(path: Path, frames: int) -> None:
    rng = np.random.default_rng(0)
    base = cv2.resize(rng.integers(0, 255, (45, 80, 3), dtype=np.uint8), (640, 360))
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 30, (640, 360))
    for t in range(frames):
        vw.write(np.roll(base, t, axis=1))
    vw.release()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, nargs="+", default=[300, 1200, 4800])
    ap.add_argument("--default", action="store_true", help="the default scan instead of the fast one")
    args = ap.parse_args()
    kind = "default" if args.default else "fast"
    here = str(Path(__file__).resolve().parent)
    print(machine_line())
    print(f"{'frames':>7} {'peak RSS MiB':>13}")
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.frames:
            video = Path(tmp) / f"v{n}.mp4"
            write_video(video, n)
            out = subprocess.run([sys.executable, "-c", CHILD, str(video), f"{tmp}/out{n}", kind, here],
                                 capture_output=True, text=True, check=True).stdout.split()
            print(f"{int(out[0]):7d} {float(out[1]):13.0f}")


if __name__ == "__main__":
    main()
