"""Segmenter throughput and agreement for every installed runtime and precision.

Prints, with the machine it ran on, for seg sizes 1024x512 and 512x256: frames/s through
``Segmenter.segment`` (resize + normalise + network + logit resize to the 512x256 analysis
grid + argmax, batch 1) and the fraction of pixels whose class equals eager torch float32's,
on the same real frames: ``--frames`` frames spread over each shared clip. A combination
that cannot run here (e.g. fp16 on CPU) is printed with the reason. ``--runtime auto``
(cornermine.models.runtimes.AUTO_ORDER) takes the fastest entry with agreement >= 99.5 %.

Usage: CORNERMINE_MODELS=../shared/models python bench/segment_throughput.py
       [--videos ../shared/data/videos] [--frames 4] [--device cpu]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import numpy as np  # noqa: E402
from machine import machine_line  # noqa: E402

from cornermine.config import ScanConfig  # noqa: E402
from cornermine.errors import CornermineError  # noqa: E402
from cornermine.models import runtimes  # noqa: E402
from cornermine.segment.build import build_segmenter  # noqa: E402
from cornermine.video.decode import iter_chunks  # noqa: E402
from cornermine.video.discover import discover

DEFAULT_VIDEOS = Path(__file__).resolve().parents[2] / "shared" / "data" / "videos"
OUT_HW = (256, 512)


def real_frames(videos: Path, per_video: int) -> list[np.ndarray]:
    """``per_video`` frames spread evenly over each clip, (H, W, 3) uint8 RGB."""
    out = []
    for ref in discover([videos]):
        frames = [f for c in iter_chunks(ref, 16) for f in c.rgb]
        out += [frames[i] for i in np.linspace(0, len(frames) - 1, per_video).astype(int)]
    return out


def measure(seg, frames: list[np.ndarray], min_s: float = 3.0) -> tuple[float, np.ndarray]:
    """(frames/s, class maps) over ``frames``, after one warm-up frame."""
    seg.segment(frames[0][None], OUT_HW)
    maps, t0 = [], time.perf_counter()
    for f in frames:
        maps.append(seg.segment(f[None], OUT_HW)[0])
    n = len(frames)
    while time.perf_counter() - t0 < min_s:
        seg.segment(frames[n % len(frames)][None], OUT_HW)
        n += 1
    return n / (time.perf_counter() - t0), np.stack(maps)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--videos", type=Path, default=DEFAULT_VIDEOS)
    ap.add_argument("--frames", type=int, default=4, help="frames per clip")
    ap.add_argument("--device", default="cpu")
    args = ap.parse_args()
    print(machine_line())
    frames = real_frames(args.videos, args.frames)
    have = [rt for rt in runtimes.RUNTIMES if rt != "auto" and runtimes.installed(rt)]
    print(f"{len(frames)} real frames of {args.videos}; installed runtimes: {', '.join(have)} "
          f"({', '.join(f'{rt} {runtimes.runtime_version(rt)}' for rt in have)})")
    print(f"{'seg size':<9} {'runtime':<12} {'precision':<9} {'frames/s':>8} {'vs torch':>8} "
          f"{'agreement':>9}  fingerprint tail")
    for size in ((1024, 512), (512, 256)):
        ref_maps = ref_fps = None
        for rt in have:
            for prec in runtimes.PRECISIONS:
                cfg = ScanConfig(seg_size=size, device=args.device, runtime=rt, precision=prec)
                label = f"{size[0]}x{size[1]:<4} {rt:<12} {prec:<9}"
                try:
                    seg = build_segmenter(cfg)
                except CornermineError as e:
                    print(f"{label} {'-':>8} {'-':>8} {'-':>9}  not here: {e}")
                    continue
                fps, maps = measure(seg, frames)
                if ref_maps is None:  # torch fp32 comes first
                    ref_maps, ref_fps = maps, fps
                agree = float((maps == ref_maps).mean())
                print(f"{label} {fps:8.2f} {fps / ref_fps:8.2f} {100 * agree:8.2f}%  "
                      f"{seg.fingerprint.rsplit(':', 1)[-1]}", flush=True)
    print(machine_line().split("; ")[-1])


if __name__ == "__main__":
    main()
