"""CPU cost per frame of the cues beside the pixel error (cornermine.cues): semantic prediction
error, the object tracker, the ego-motion fit, and the whole per-video cue stage as the scan
runs it, on the same segmented frames.

Usage: python bench/cue_cost.py [VIDEO] [--frames 48] [--repeats 3]

The frames are decoded, segmented (the scan's default segmenter and size) and their DIS flows
computed once; then each cue runs over them ``--repeats`` times and the best CPU time
(``time.process_time``, all threads) per frame is printed, beside the segmenter's own cost on
the same frames for scale. CPU time is what a loaded machine disturbs least.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine import machine_line  # noqa: E402

from cornermine.config import ScanConfig  # noqa: E402
from cornermine.cues.ego import fit_camera_motion, motion_shock, motion_size  # noqa: E402
from cornermine.cues.objects import ObjectTracker  # noqa: E402
from cornermine.cues.semantic import semantic_error  # noqa: E402
from cornermine.cues.video import VideoCues  # noqa: E402
from cornermine.relevance.keyframes import Keyframes  # noqa: E402
from cornermine.relevance.maps import warp_to_current  # noqa: E402
from cornermine.relevance.video import ChunkRelevance  # noqa: E402
from cornermine.score import RelevanceMaps  # noqa: E402
from cornermine.segment.base import relevant_mask, segment_with_probability  # noqa: E402
from cornermine.segment.build import build_segmenter  # noqa: E402
from cornermine.video.decode import iter_chunks, to_analysis_grey  # noqa: E402
from cornermine.video.discover import discover  # noqa: E402

DEFAULT_VIDEO = Path(__file__).resolve().parents[1] / "examples" / "data" / "solidWhiteRight.mp4"


def best_cpu_ms(fn, n_frames: int, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        c = time.process_time()
        fn()
        best = min(best, time.process_time() - c)
    return 1000.0 * best / n_frames


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("video", nargs="?", type=Path, default=DEFAULT_VIDEO)
    ap.add_argument("--frames", type=int, default=48)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    cfg = ScanConfig()
    w, h = cfg.size
    ref = discover([args.video])[0]
    rgb, grey = [], []
    for c in iter_chunks(ref, 16, cfg.fps, cfg.image_fps):
        rgb.extend(c.rgb)
        grey.extend(to_analysis_grey(c.rgb, cfg.size))
        if len(rgb) >= args.frames:
            break
    rgb, grey = np.stack(rgb[:args.frames]), np.stack(grey[:args.frames])
    n = len(rgb)
    seg = build_segmenter(cfg)
    segment_with_probability(seg, rgb[:2], (h, w), cfg.relevant_ids)  # warm-up
    c0 = time.process_time()
    labels, soft = segment_with_probability(seg, rgb, (h, w), cfg.relevant_ids)
    seg_ms = 1000.0 * (time.process_time() - c0) / n
    mask = relevant_mask(labels, cfg.relevant_ids, labels.shape)
    kf = Keyframes(1)
    flows = [None] + [kf.flow_back(grey[i], grey[i - 1]) for i in range(1, n)]
    rw_args = (cfg.relevant_ids,)

    def semantic():
        for i in range(1, n):
            carried = warp_to_current(labels[i - 1], flows[i], nearest=True)
            carried_soft = warp_to_current(soft[i - 1], flows[i], nearest=False)
            semantic_error(labels[i][None], soft[i][None], carried[None], carried_soft[None], *rw_args)

    def ego():
        prev = None
        for i in range(1, n):
            a = fit_camera_motion(flows[i], ~mask[i])
            motion_size(a, h, w)
            if prev is not None:
                motion_shock(a, prev, h, w)
            prev = a

    def objects():
        tracker = ObjectTracker(h, w)
        for i in range(n):
            tracker.step(mask[i], flows[i])

    chunk_flows = kf.chunk_flows(grey, np.arange(n), None, None)
    for i in range(1, n):
        chunk_flows._cache[i] = flows[i]  # the scan computes these for relevance already
    maps = RelevanceMaps(soft=soft, consistent=mask, consistent_soft=soft)
    rel = ChunkRelevance(mask, np.ones(n, bool), maps, 0, labels, np.arange(n, dtype=np.int64),
                         chunk_flows)

    def stage():
        VideoCues(h, w, cfg.relevant_ids).chunk(rel)

    rows = [("semantic prediction error (sem_js)", semantic), ("ego-motion fit (ego_motion, ego_shock)", ego),
            ("object tracker (obj_max, obj_sum, objects)", objects), ("the whole cue stage", stage)]
    print(machine_line())
    print(f"clip: first {n} frames of {args.video.name}; analysis {w}x{h}, segmenter {seg.name} "
          f"{cfg.seg_size[0]}x{cfg.seg_size[1]}; best of {args.repeats}, CPU ms per frame")
    print(f"{'segmenter (for scale)':44s} {seg_ms:8.1f}")
    for name, fn in rows:
        print(f"{name:44s} {best_cpu_ms(fn, n, args.repeats):8.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
