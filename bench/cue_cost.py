"""CPU cost per frame of the cues beside the pixel error (cornermine.cues): semantic and
feature-space prediction error, the object tracker, the ego-motion fit, and the whole
per-video cue stage as the scan runs it, on the same segmented frames; and the segmenter's
own cost with and without its feature output (which ``feat_err`` needs).

Usage: python bench/cue_cost.py [VIDEO] [--frames 48] [--repeats 3] [--runtime auto]

The frames are decoded and their DIS flows computed once. The segmenter (the scan's default
model, size and runtime: OpenVINO on a CPU that has it) is built twice, with and without the
feature output, and the two segment the frames in turn ``--repeats`` times (alternating, so a
change of load hits both alike). Then each cue runs over the segmented frames ``--repeats``
times. Printed: the best CPU time (``time.process_time``, all threads) per frame. CPU time is
what a loaded machine disturbs least.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine import best_cpu_ms, machine_line  # noqa: E402

from cornermine.config import ScanConfig  # noqa: E402
from cornermine.cues.ego import fit_camera_motion, motion_shock, motion_size  # noqa: E402
from cornermine.cues.features import frame_feature_error  # noqa: E402
from cornermine.cues.objects import ObjectTracker  # noqa: E402
from cornermine.cues.semantic import semantic_error  # noqa: E402
from cornermine.cues.video import VideoCues  # noqa: E402
from cornermine.relevance.keyframes import Keyframes  # noqa: E402
from cornermine.relevance.maps import warp_to_current  # noqa: E402
from cornermine.relevance.video import ChunkRelevance  # noqa: E402
from cornermine.score import RelevanceMaps  # noqa: E402
from cornermine.segment.base import relevant_mask, segment_with_features  # noqa: E402
from cornermine.segment.build import build_segmenter  # noqa: E402
from cornermine.video.decode import iter_chunks, to_analysis_grey  # noqa: E402
from cornermine.video.discover import discover  # noqa: E402

DEFAULT_VIDEO = Path(__file__).resolve().parents[1] / "examples" / "data" / "solidWhiteRight.mp4"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("video", nargs="?", type=Path, default=DEFAULT_VIDEO)
    ap.add_argument("--frames", type=int, default=48)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--runtime", default="auto", help="the segmenter's --runtime (default: the scan's)")
    args = ap.parse_args(argv)
    cfg = ScanConfig(runtime=args.runtime)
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
    seg = build_segmenter(cfg)  # with the feature output, as a scan runs it
    plain = build_segmenter(cfg, features=False)
    got = {}

    def segment(s, key):
        def run():
            got[key] = segment_with_features(s, rgb, (h, w), cfg.relevant_ids)
        return run

    for s in (seg, plain):
        segment_with_features(s, rgb[:2], (h, w), cfg.relevant_ids)  # warm-up
    seg_ms = {"features": float("inf"), "plain": float("inf")}
    for _ in range(args.repeats):  # alternating: a change of load hits both alike
        for key, s in (("plain", plain), ("features", seg)):
            seg_ms[key] = min(seg_ms[key], best_cpu_ms(segment(s, key), n, 1))
    labels, soft, feats = got["features"]
    mask = relevant_mask(labels, cfg.relevant_ids, labels.shape)
    kf = Keyframes(1)
    flows = [None] + [kf.flow_back(grey[i], grey[i - 1]) for i in range(1, n)]
    rw_args = (cfg.relevant_ids,)

    def semantic():
        for i in range(1, n):
            carried = warp_to_current(labels[i - 1], flows[i], nearest=True)
            carried_soft = warp_to_current(soft[i - 1], flows[i], nearest=False)
            semantic_error(labels[i][None], soft[i][None], carried[None], carried_soft[None], *rw_args)

    def features():
        for i in range(1, n):
            carried = warp_to_current(mask[i - 1], flows[i], nearest=True)
            frame_feature_error(feats[i], feats[i - 1], flows[i], mask[i], carried)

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
                         chunk_flows, feats)

    def stage():
        VideoCues(h, w, cfg.relevant_ids).chunk(rel)

    rows = [("semantic prediction error (sem_js)", semantic),
            ("feature-space prediction error (feat_err)", features),
            ("ego-motion fit (ego_motion, ego_shock)", ego),
            ("object tracker (obj_max, obj_sum, objects)", objects), ("the whole cue stage", stage)]
    print(machine_line())
    print(f"clip: first {n} frames of {args.video.name}; analysis {w}x{h}, segmenter {seg.name} "
          f"{cfg.seg_size[0]}x{cfg.seg_size[1]} ({seg.fingerprint.rsplit(':', 1)[-1]}); "
          f"features {seg.feature_level} {feats.shape[2]}x{feats.shape[1]}x{feats.shape[3]}; "
          f"best of {args.repeats}, CPU ms per frame")
    print(f"{'segmenter, logits only':44s} {seg_ms['plain']:8.1f}")
    print(f"{'segmenter, logits + features (as scanned)':44s} {seg_ms['features']:8.1f}")
    for name, fn in rows:
        print(f"{name:44s} {best_cpu_ms(fn, n, args.repeats):8.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
