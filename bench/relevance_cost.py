"""What soft relevance, temporal consistency and the ignore masks cost per frame.

Times each ingredient on real frames of the shared clips at the analysis size (default
512x256), in one process, next to what the scan spends anyway (scoring with the paper's mask
only, one DIS flow, one segmenter call at --seg-size on the torch runtime), and prints the
figures with the machine line:

    python bench/relevance_cost.py                   # 512x256, seg 1024x512
    python bench/relevance_cost.py --size 256x128 --seg-size 512x256 --repeat 20

* soft relevance: the softmax mass over the segmenter's logits (its network call is shared
  with the class map); the class map's argmax and the mass, torch's argmax then the mass
  (before) against one fused pass over the outputs (after); and carrying the soft map between
  keyframes (--seg-every > 1);
* temporal consistency: warping the previous hard and soft maps and the minimum; plus one DIS
  flow per frame when the predictor is not ``flow`` (with ``flow``: one per --batch chunk);
* automatic static pixels: one estimator update per decoded frame;
* score_frames, which computes every column either way, with and without real maps.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import torch  # noqa: E402
from machine import machine_line  # noqa: E402

from cornermine.config import ScanConfig, parse_size
from cornermine.relevance.ignore import StaticPixelEstimator
from cornermine.relevance.keyframes import DIS_PRESET
from cornermine.relevance.maps import (
    consistent,
    labels_and_relevant_probability,
    relevant_probability,
    warp_to_current,
)
from cornermine.score import RelevanceMaps, score_frames
from cornermine.video.decode import iter_chunks, to_analysis_grey
from cornermine.video.discover import discover

REPO = Path(__file__).resolve().parent.parent
VIDEOS = REPO.parent / "shared" / "data" / "videos"


def ms_per_call(fn, repeat: int) -> float:
    fn()  # warm caches
    t0 = time.perf_counter()
    for _ in range(repeat):
        fn()
    return 1000 * (time.perf_counter() - t0) / repeat


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--videos", type=Path, default=VIDEOS)
    ap.add_argument("--size", default="512x256")
    ap.add_argument("--seg-size", default="1024x512")
    ap.add_argument("--repeat", type=int, default=30)
    ap.add_argument("--no-segmenter", action="store_true", help="skip the ESPNetv2 reference")
    args = ap.parse_args()
    w, h = parse_size(args.size)
    ref = discover([args.videos / "solidWhiteRight.mp4"])[0]
    chunk = next(iter_chunks(ref, 40))
    grey = to_analysis_grey(chunk.rgb, (w, h))
    dis = cv2.DISOpticalFlow_create(DIS_PRESET)
    flow = dis.calc(grey[11], grey[10], None)
    rng = np.random.default_rng(0)
    logits = rng.normal(0, 3, (1, 20, h, w)).astype(np.float32)
    rel = np.zeros(20, bool)
    rel[11:19] = True
    soft = relevant_probability(logits, rel)[0]
    hard = soft > 0.5
    pred, act = grey[10:11].astype(np.float32), grey[11:12]
    maps = RelevanceMaps(soft=soft[None], consistent=hard[None], consistent_soft=soft[None],
                         ignore_user=np.zeros((h, w), bool), ignore_auto=hard[None])
    r = args.repeat

    def estimator():
        est = StaticPixelEstimator()
        est.push(grey[:20])

    def torch_argmax_then_softmax():  # the segmenter before the fused pass
        torch.from_numpy(logits).argmax(dim=1).numpy()
        relevant_probability(logits, rel)

    rows = [
        ("labels + soft map: torch argmax, then softmax mass (before)",
         ms_per_call(torch_argmax_then_softmax, r)),
        ("labels + soft map: one fused pass (labels_and_relevant_probability)",
         ms_per_call(lambda: labels_and_relevant_probability(logits, rel), r)),
        ("soft: carry the soft map by flow (--seg-every > 1)",
         ms_per_call(lambda: warp_to_current(soft, flow, nearest=False), r)),
        ("consistency: warp hard + soft maps, minimum",
         ms_per_call(lambda: (consistent(hard, warp_to_current(hard, flow, nearest=True)),
                              consistent(soft, warp_to_current(soft, flow, nearest=False))), r)),
        ("consistency: one DIS flow (per frame unless --predictor flow)",
         ms_per_call(lambda: dis.calc(grey[11], grey[10], None), max(3, r // 3))),
        ("auto mask: estimator update per frame", ms_per_call(estimator, max(3, r // 3)) / 20),
        ("score_frames, every column, the paper's mask in every role",
         ms_per_call(lambda: score_frames(pred, act, hard[None], 10, 32), r)),
        ("score_frames, every column, soft/consistent/ignore maps",
         ms_per_call(lambda: score_frames(pred, act, hard[None], 10, 32, maps), r)),
    ]
    if not args.no_segmenter:
        from cornermine.segment.build import build_segmenter

        seg = build_segmenter(ScanConfig(size=(w, h), seg_size=parse_size(args.seg_size),
                                         runtime="torch", device="cpu"))
        frame = chunk.rgb[11:12]
        rows.append((f"reference: ESPNetv2 labels, torch fp32, seg {args.seg_size}",
                     ms_per_call(lambda: seg.segment(frame, (h, w)), 3)))
        rows.append(("ESPNetv2 labels + soft map, same call",
                     ms_per_call(lambda: seg.segment_soft(frame, (h, w), tuple(range(11, 19))), 3)))
    print(machine_line())
    print(f"analysis size {w}x{h}; ms per frame (mean of {r} calls unless noted)")
    for name, ms in rows:
        print(f"  {ms:8.2f} ms  {name}")


if __name__ == "__main__":
    main()
