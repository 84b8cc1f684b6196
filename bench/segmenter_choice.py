"""Which ESPNetv2 weights at 512x256: CPU per frame, agreement with the 1024x512 map of the
shipped s = 2.0 weights, and YOLOX-nano's boxes as a reference-free check.

For each ``--segmenter`` name (default: the four ESPNetv2 weights) at ``--seg-size 512x256``,
on frames of the shipped clips and of a folder of real crash frames:

* CPU ms per frame: process CPU time of segmenting (all threads; the runtime is the scan's);
* against the reference (``espnetv2`` at 1024x512, its map brought to the 512x256 analysis
  grid): pixel accuracy of the class maps, IoU of the relevant masks, and the relevant
  fraction of both;
* YOLOX-nano (COCO; ``yolox_nano.onnx`` run by OpenVINO, score > 0.3, class-agnostic NMS 0.45)
  boxes of road users: the share of box area labelled relevant, and the share of relevant
  pixels inside a box (pooled over the frames).

Usage (from the repository root, on an idle machine):
  CORNERMINE_MODELS=../shared/models python bench/segmenter_choice.py \\
      [--real '/work/realdata/Anticipating-Accidents/images/*/*.jpg'] [--real-frames 60]
"""

from __future__ import annotations

import argparse
import glob
import os
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from machine import machine_line  # noqa: E402

from cornermine.config import ScanConfig  # noqa: E402
from cornermine.segment.base import relevant_mask  # noqa: E402
from cornermine.segment.build import build_segmenter  # noqa: E402
from cornermine.video.decode import iter_chunks  # noqa: E402
from cornermine.video.discover import discover  # noqa: E402

NAMES = ("espnetv2", "espnetv2-s2-512", "espnetv2-s1.5-512", "espnetv2-s1-512")
CLIPS = Path(__file__).resolve().parents[1] / "examples" / "data"
YOLOX_ROAD_USERS = (0, 1, 2, 3, 5, 6, 7)  # COCO: person, bicycle, car, motorcycle, bus, train, truck
YOLOX_SIZE = 416


def clip_frames(every: int, limit: int) -> list[np.ndarray]:
    """(H, W, 3) uint8 RGB frames: every ``every``-th of each shipped clip, ``limit`` each."""
    out = []
    for video in sorted(CLIPS.glob("*.mp4")):
        got = []
        for chunk in iter_chunks(discover([video])[0], 16):
            got += [f for f in chunk.rgb]
        out += got[::every][:limit]
    return out


def real_frames(pattern: str, n: int) -> list[np.ndarray]:
    """``n`` JPEG frames spread evenly over the sorted matches of ``pattern``, as RGB."""
    paths = sorted(glob.glob(pattern))
    if not paths:
        return []
    pick = [paths[i] for i in np.linspace(0, len(paths) - 1, min(n, len(paths))).astype(int)]
    return [cv2.cvtColor(cv2.imread(p), cv2.COLOR_BGR2RGB) for p in pick]


class Yolox:
    """YOLOX-nano under OpenVINO: RGB frame -> (K, 4) boxes x0, y0, x1, y1 in source pixels."""

    def __init__(self, path: Path, threads: int = 2) -> None:
        import openvino as ov

        core = ov.Core()
        self.model = core.compile_model(core.read_model(str(path)), "CPU",
                                        {"INFERENCE_NUM_THREADS": threads})
        self.grid = np.concatenate([self._cells(s) for s in (8, 16, 32)])

    @staticmethod
    def _cells(stride: int) -> np.ndarray:
        n = YOLOX_SIZE // stride
        ys, xs = np.mgrid[0:n, 0:n]
        return np.stack([xs.ravel(), ys.ravel(), np.full(n * n, stride)], axis=1).astype(np.float32)

    def boxes(self, rgb: np.ndarray, score_min: float = 0.3, iou: float = 0.45) -> np.ndarray:
        h, w = rgb.shape[:2]
        r = min(YOLOX_SIZE / h, YOLOX_SIZE / w)
        img = np.full((YOLOX_SIZE, YOLOX_SIZE, 3), 114, np.uint8)
        small = cv2.resize(rgb[..., ::-1], (int(w * r), int(h * r)), interpolation=cv2.INTER_LINEAR)
        img[:small.shape[0], :small.shape[1]] = small
        out = self.model(img.transpose(2, 0, 1)[None].astype(np.float32))[0][0]
        cls = out[:, 5:]
        best = cls[:, list(YOLOX_ROAD_USERS)].max(1)
        score = out[:, 4] * best
        keep = score > score_min
        g = self.grid[keep]
        xy = (out[keep, :2] + g[:, :2]) * g[:, 2:]
        wh = np.exp(out[keep, 2:4]) * g[:, 2:]
        xywh = np.concatenate([xy - wh / 2, wh], 1) / r
        idx = cv2.dnn.NMSBoxes(xywh.tolist(), score[keep].tolist(), score_min, iou)
        b = xywh[np.asarray(idx, dtype=int).ravel()] if len(idx) else np.zeros((0, 4), np.float32)
        return np.concatenate([b[:, :2], b[:, :2] + b[:, 2:]], 1)


def box_mask(boxes: np.ndarray, src_hw: tuple[int, int], out_hw: tuple[int, int]) -> np.ndarray:
    """(h, w) bool union of ``boxes`` (source pixels) on the analysis grid."""
    m = np.zeros(out_hw, bool)
    sy, sx = out_hw[0] / src_hw[0], out_hw[1] / src_hw[1]
    for x0, y0, x1, y1 in boxes:
        m[max(0, int(y0 * sy)):int(np.ceil(y1 * sy)), max(0, int(x0 * sx)):int(np.ceil(x1 * sx))] = True
    return m


def segment_all(name: str, frames: list[np.ndarray], seg_size: tuple[int, int],
                out_hw: tuple[int, int]) -> tuple[np.ndarray, float]:
    """((F, h, w) uint8 class maps, CPU ms per frame) of ``frames`` by segmenter ``name``."""
    seg = build_segmenter(ScanConfig(segmenter=name, size=(out_hw[1], out_hw[0]), seg_size=seg_size))
    small = [seg.network_frames(f[None])[0] for f in frames]  # the scan holds them so, too
    seg.segment(small[0][None], out_hw)  # warm
    t = time.process_time()
    maps = np.stack([seg.segment(f[None], out_hw)[0] for f in small])
    return maps, 1000 * (time.process_time() - t) / len(frames)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--segmenters", default=",".join(NAMES))
    ap.add_argument("--real", default="/work/realdata/Anticipating-Accidents/images/*/*.jpg",
                    help="glob of real frames (JPEG)")
    ap.add_argument("--real-frames", type=int, default=60)
    ap.add_argument("--clip-every", type=int, default=8, help="every N-th frame of each shipped clip")
    ap.add_argument("--clip-frames", type=int, default=25, help="frames per shipped clip")
    ap.add_argument("--yolox", default=str(Path(os.environ.get("CORNERMINE_MODELS", ".")) / "yolox_nano.onnx"),
                    help="YOLOX-nano ONNX file (default: in $CORNERMINE_MODELS); absent: no box columns")
    args = ap.parse_args()
    print(machine_line())
    out_hw = (256, 512)
    ids = ScanConfig().relevant_ids
    sets = {"clips": clip_frames(args.clip_every, args.clip_frames),
            "real": real_frames(args.real, args.real_frames)}
    yolox = Yolox(Path(args.yolox)) if Path(args.yolox).is_file() else None
    boxes = {k: [box_mask(yolox.boxes(f), f.shape[:2], out_hw) for f in v] if yolox else None
             for k, v in sets.items()}
    print("| weights | frames | CPU ms/frame | pixel acc. vs 1024x512 | relevant IoU | relevant fraction"
          " (1024x512) | box area relevant | relevant in a box |")
    print("|---|---|---|---|---|---|---|---|")
    for kind, frames in sets.items():
        if not frames:
            continue
        ref, _ = segment_all("espnetv2", frames, (1024, 512), out_hw)
        ref_rel = relevant_mask(ref, ids, ref.shape)
        rows = [("espnetv2 at 1024x512 (reference)", ref, None)]
        for name in args.segmenters.split(","):
            maps, ms = segment_all(name, frames, (512, 256), out_hw)
            rows.append((name, maps, ms))
        for name, maps, ms in rows:
            rel = relevant_mask(maps, ids, maps.shape)
            acc = (maps == ref).mean()
            iou = (rel & ref_rel).sum() / max(1, (rel | ref_rel).sum())
            cells = "- | -"
            if boxes[kind] is not None:
                b = np.stack(boxes[kind])
                cells = f"{(rel & b).sum() / max(1, b.sum()):.3f} | {(rel & b).sum() / max(1, rel.sum()):.3f}"
            cpu = "-" if ms is None else f"{ms:.0f}"
            print(f"| {name} | {kind} ({len(frames)}) | {cpu} | {acc:.3f} | {iou:.3f} | "
                  f"{rel.mean():.3f} ({ref_rel.mean():.3f}) | {cells} |", flush=True)


if __name__ == "__main__":
    main()
