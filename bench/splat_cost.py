"""What the occlusion-aware prediction (``eps_prime_splat``, ``--predictor flow-splat``)
adds to the flow predictor: milliseconds per frame of DIS flow, of the backward warp
(``flow``) and of the forward splat and its warp (``predict.splat_flow``), measured in one
run on real frames at the analysis size, each the median over the frames.

    python bench/splat_cost.py [--video ../shared/data/videos/solidWhiteRight.mp4] [--size 512x256]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine import machine_line  # noqa: E402

from cornermine.config import parse_size
from cornermine.predict.flow import FlowPredictor, splat_flow
from cornermine.video.decode import iter_chunks, to_analysis_grey
from cornermine.video.discover import discover

DEFAULT_VIDEO = Path(__file__).resolve().parent.parent.parent / "shared" / "data" / "videos" / "solidWhiteRight.mp4"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--video", type=Path, default=DEFAULT_VIDEO)
    ap.add_argument("--size", default="512x256", help="analysis size WxH")
    ap.add_argument("--frames", type=int, default=60, help="frames to time")
    args = ap.parse_args(argv)
    size = parse_size(args.size)
    grey = []
    for chunk in iter_chunks(discover([args.video])[0], 16):
        grey.extend(to_analysis_grey(chunk.rgb, size))
        if len(grey) > args.frames + 1:
            break
    flow = FlowPredictor()
    times: dict[str, list[float]] = {"DIS flow": [], "backward warp (flow)": [], "splat + warp (flow-splat)": []}
    for t in range(2, min(len(grey), args.frames + 2)):
        prev2, prev1 = np.ascontiguousarray(grey[t - 2]), np.ascontiguousarray(grey[t - 1])
        t0 = time.perf_counter()
        back = flow._dis.calc(prev1, prev2, None)
        t1 = time.perf_counter()
        flow.warp(prev1, back)
        t2 = time.perf_counter()
        flow.warp(prev1, splat_flow(back))
        t3 = time.perf_counter()
        for k, v in zip(times, (t1 - t0, t2 - t1, t3 - t2)):
            times[k].append(v * 1e3)
    med = {k: statistics.median(v) for k, v in times.items()}
    base = med["DIS flow"] + med["backward warp (flow)"]
    print(f"{args.video.name} at {size[0]}x{size[1]}, {len(times['DIS flow'])} frames, median ms per frame:")
    for k, v in med.items():
        print(f"  {k:28s} {v:7.2f}")
    print(f"  splat adds {med['splat + warp (flow-splat)']:.2f} ms to the flow predictor's {base:.2f} ms "
          f"({100 * med['splat + warp (flow-splat)'] / base:.0f} %)")
    print(machine_line())
    return 0


if __name__ == "__main__":
    sys.exit(main())
