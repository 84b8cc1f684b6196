"""Peak memory of a scan does not grow with video length.

Usage: python bench/memory_flat.py [--frames 300 1200 4800]

Writes synthetic 640x360 videos of increasing length, scans each in a fresh
subprocess (segmenter none, predictor last) and prints the child's peak RSS.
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
import resource, sys
from cornermine import ScanConfig, scan
s = scan([sys.argv[1]], sys.argv[2], ScanConfig(segmenter="none", predictor="last"), progress=False)
print(s.frames_scanned, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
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
    args = ap.parse_args()
    print(machine_line())
    print(f"{'frames':>7} {'peak RSS MiB':>13}")
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.frames:
            video = Path(tmp) / f"v{n}.mp4"
            write_video(video, n)
            out = subprocess.run([sys.executable, "-c", CHILD, str(video), f"{tmp}/out{n}"],
                                 capture_output=True, text=True, check=True).stdout.split()
            print(f"{int(out[0]):7d} {float(out[1]):13.0f}")


if __name__ == "__main__":
    main()
