"""What the object detector costs, and what its input size changes.

1. Detector CPU time per frame (this process's user + system time, so that the load of other
   processes counts less than in wall time) at --detect-size 320 and 416, one frame per
   inference against the chunk's --batch frames per inference.
2. The boxes found at 320 and at 416 on real crash footage (the DAD jpgs of
   Anticipating-Accidents/images/*/, a frame every --stride): boxes per frame above a score,
   and how many of the 416 boxes the 320 run finds too (same class, IoU >= 0.5).
3. --scan: a default scan's CPU time per frame with --detector yolox-nano against none (each in
   a process of its own: python -m cornermine scan, CPU from os.wait4).

Usage (from the repository root, on an idle machine):

    python bench/detector_cost.py --data ../realdata [--frames 64] [--stride 10] [--scan VIDEO]
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from machine import machine_line  # noqa: E402

from cornermine.config import ScanConfig  # noqa: E402
from cornermine.detect.boxes import iou_matrix  # noqa: E402
from cornermine.detect.runner import build_detector  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
CLIP = REPO / "examples" / "data" / "vd_test_video.mp4"


def cpu_seconds() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def clip_frames(n: int) -> np.ndarray:
    cap = cv2.VideoCapture(str(CLIP))
    frames = []
    while len(frames) < n:
        ok, bgr = cap.read()
        if not ok:
            cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
            continue
        frames.append(bgr[..., ::-1])
    return np.stack(frames)


def dad_frames(data: Path, stride: int) -> list[np.ndarray]:
    folders = sorted((data / "Anticipating-Accidents" / "images").glob("*/"))
    return [cv2.imread(str(p))[..., ::-1].copy() for f in folders for p in sorted(f.glob("*.jpg"))[::stride]]


def cost(size: int, batch: int, frames: np.ndarray, threads: int) -> float:
    """CPU ms per frame of detect() (letterbox excluded: the decode thread does it)."""
    det = build_detector(ScanConfig(detector="yolox-nano", detect_size=size, batch=batch), threads=threads)
    boxed = det.prepare(frames)
    det.detect(boxed[:batch], *frames.shape[1:3])  # warm up
    t0 = cpu_seconds()
    for i in range(0, len(boxed), batch):
        det.detect(boxed[i:i + batch], *frames.shape[1:3])
    return (cpu_seconds() - t0) / len(boxed) * 1000


def agreement(frames: list[np.ndarray], threads: int, min_score: float) -> dict:
    found = {}
    for size in (320, 416):
        det = build_detector(ScanConfig(detector="yolox-nano", detect_size=size, batch=1), threads=threads)
        found[size] = [det.detect(det.prepare(f[None]), *f.shape[:2])[0] for f in frames]
    boxes = {s: [int((d.scores >= min_score).sum()) for d in found[s]] for s in found}
    matched = total = 0
    for small, big in zip(found[320], found[416]):
        keep_b = big.scores >= min_score
        keep_s = small.scores >= min_score
        total += int(keep_b.sum())
        if not keep_b.any() or not keep_s.any():
            continue
        iou = iou_matrix(big.boxes[keep_b], small.boxes[keep_s])
        lb = np.array(big.labels)[keep_b][:, None]
        ls = np.array(small.labels)[keep_s][None, :]
        matched += int(((iou >= 0.5) & (lb == ls)).any(axis=1).sum())
    return {"frames": len(frames), "boxes_320": sum(boxes[320]), "boxes_416": sum(boxes[416]),
            "416_found_at_320": matched, "416_boxes": total}


def scan_cpu(video: Path, detector: str) -> tuple[float, int]:
    """(CPU seconds, frames) of one default scan of ``video`` in a process of its own."""
    import json

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    with tempfile.TemporaryDirectory() as tmp:
        out = subprocess.run([sys.executable, "-m", "cornermine", "scan", str(video), "--out",
                              str(Path(tmp) / "out"), "--detector", detector, "--quiet", "--json"],
                             cwd=REPO, capture_output=True, text=True, check=True).stdout
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return cpu, int(json.loads(out)["frames_scanned"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=REPO.parents[1] / "realdata",
                    help="folder holding Anticipating-Accidents/ (default: ../../realdata)")
    ap.add_argument("--frames", type=int, default=64, help="clip frames timed per setting")
    ap.add_argument("--batch", type=int, default=16, help="the chunk's batch (--batch of a default scan)")
    ap.add_argument("--stride", type=int, default=10, help="every Nth DAD frame for the 320/416 comparison")
    ap.add_argument("--threads", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--min-score", type=float, default=0.3, help="boxes counted from this score")
    ap.add_argument("--scan", type=Path, default=None, help="also time a default scan of this video")
    args = ap.parse_args()
    print(machine_line())
    print(f"detector CPU ms per frame ({args.frames} frames of {CLIP.name}, {args.threads} threads):")
    frames = clip_frames(args.frames)
    for size in (320, 416):
        for batch in (1, args.batch):
            print(f"  --detect-size {size}, batch {batch:>2}: {cost(size, batch, frames, args.threads):6.1f} ms")
    if (args.data / "Anticipating-Accidents").is_dir():
        t0 = time.perf_counter()
        a = agreement(dad_frames(args.data, args.stride), args.threads, args.min_score)
        print(f"DAD frames (every {args.stride}th, score >= {args.min_score}): {a['frames']} frames, "
              f"{a['boxes_320']} boxes at 320, {a['boxes_416']} at 416; {a['416_found_at_320']} of "
              f"the {a['416_boxes']} boxes at 416 found at 320 (same class, IoU >= 0.5) "
              f"[{time.perf_counter() - t0:.0f} s]")
    else:
        print(f"no {args.data / 'Anticipating-Accidents'}: git clone https://github.com/smallcorgi/"
              "Anticipating-Accidents (commit abb23432b4af5d8b88ea877f621c3d3cb5699389)")

    if args.scan:
        for detector in ("none", "yolox-nano"):
            cpu, n = scan_cpu(args.scan, detector)
            print(f"scan --detector {detector}: {cpu / max(n, 1) * 1000:.0f} ms CPU per frame ({n} frames)")


if __name__ == "__main__":
    main()
