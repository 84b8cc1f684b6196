"""End-to-end scan throughput: eager torch (before runtimes) vs ``--runtime auto``, keyframes
``--seg-every K`` for K = 1, 2, 3, the fast preset, and each scan against its models alone.

Usage: CORNERMINE_MODELS=../shared/models python bench/scan_throughput.py [VIDEO]
       [--frames 48] [--seg-size 1024x512] [--segmenter espnetv2]

The first ``--frames`` frames of VIDEO (default: solidWhiteRight of the shared clips) are
copied to a temporary clip, so that one run stays short on a loaded machine. Every row is
measured in this one process, on the same frames, one after the other:

* ``scan fps``: ``cornermine.api.scan`` frames/s (model loading included, but any runtime
  export is cached by a warm-up scan of a 12-frame clip first);
* ``models fps``: building the segmenter and predictor, then the same segmentation
  (keyframes, flow carry and relevant-class probabilities included) and prediction on the
  same decoded frames, with no decoding, scoring or storing; ``build s`` is the building
  alone (a scan pays it once per run, so its weight falls with the clip's length);
* ``vs torch``: scan fps over the eager-torch K = 1 scan (today's default before runtimes);
* ``scan/models``: 1.0 means decode, scoring and I/O cost nothing (they overlap the models);
  ``cpu ratio`` is the same in frames per CPU-second of the process (what bounds an archive
  scan that keeps every core busy, and what a shared machine disturbs least).

Scan and models-alone alternate ``--repeats`` times per row and the best of each is kept.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import cv2  # noqa: E402
from machine import machine_line, peak_rss_mib  # noqa: E402

from cornermine import ScanConfig, scan  # noqa: E402
from cornermine.config import parse_size  # noqa: E402
from cornermine.predict.base import HistoryWindows
from cornermine.predict.registry import build_predictor  # noqa: E402
from cornermine.relevance.keyframes import Keyframes  # noqa: E402
from cornermine.segment.build import build_segmenter  # noqa: E402
from cornermine.settings import PRESETS  # noqa: E402
from cornermine.video.decode import iter_chunks, to_analysis_grey  # noqa: E402
from cornermine.video.discover import discover

DEFAULT_VIDEO = Path(__file__).resolve().parents[2] / "shared" / "data" / "videos" / "solidWhiteRight.mp4"


def cut(video: Path, frames: int, dest: Path) -> Path:
    """The first ``frames`` frames of ``video`` as an mp4v clip at ``dest``."""
    cap = cv2.VideoCapture(str(video))
    fps = cap.get(cv2.CAP_PROP_FPS) or 25.0
    writer = None
    for _ in range(frames):
        ok, f = cap.read()
        if not ok:
            break
        if writer is None:
            writer = cv2.VideoWriter(str(dest), cv2.VideoWriter_fourcc(*"mp4v"), fps,
                                     (f.shape[1], f.shape[0]))
        writer.write(f)
    cap.release()
    writer.release()
    return dest


def scan_fps(video: Path, cfg: ScanConfig) -> tuple[float, float]:
    """(frames/s of wall time, frames per CPU-second of this process) of one scan."""
    with tempfile.TemporaryDirectory() as out:
        t0, c0 = time.perf_counter(), time.process_time()
        s = scan([video], out, cfg, progress=False)
        return (s.frames_scanned / (time.perf_counter() - t0),
                s.frames_scanned / (time.process_time() - c0))


def models_fps(video: Path, cfg: ScanConfig) -> tuple[float, float, float]:
    """(frames/s of wall time, frames per CPU-second, seconds of building the models) of the
    models alone on the decoded frames.

    The models are built inside the timed span, as a scan builds them once per run; the
    segmentation is the scan's own (keyframes, flow carry and the relevant-class probability
    maps that the soft-relevance columns read, all from the same segmenter calls)."""
    history, keys, work, n = HistoryWindows(cfg.history), Keyframes(cfg.seg_every), [], 0
    for c in iter_chunks(discover([video])[0], cfg.batch, cfg.fps, cfg.image_fps):
        grey = to_analysis_grey(c.rgb, cfg.size)
        win, pos = history.push(grey)
        work.append((c.rgb, grey, win, pos))
        n += len(c.frame)
    w, h = cfg.size
    t0, c0 = time.perf_counter(), time.process_time()
    seg, pred = build_segmenter(cfg), build_predictor(cfg)
    built = time.perf_counter() - t0
    for rgb, grey, win, pos in work:
        if len(pos):
            pred.predict(win)
            flows = keys.chunk_flows(grey, pos, getattr(pred, "flows", None))
            keys.relevance(seg, rgb, pos, (h, w), flows, cfg.relevant_ids)
    return n / (time.perf_counter() - t0), n / (time.process_time() - c0), built


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("video", nargs="?", type=Path, default=DEFAULT_VIDEO)
    ap.add_argument("--frames", type=int, default=48)
    ap.add_argument("--segmenter", default="espnetv2")
    ap.add_argument("--seg-size", default="1024x512")
    ap.add_argument("--repeats", type=int, default=2,
                    help="alternate scan and models-alone this many times per row; keep the best")
    ap.add_argument("--rows", default="torch,auto,k2,k3,fast",
                    help="comma-separated subset of torch,auto,k2,k3,fast (torch is the baseline)")
    args = ap.parse_args()
    print(machine_line())
    with tempfile.TemporaryDirectory() as tmp:
        clip = cut(args.video, args.frames, Path(tmp) / "clip.mp4")
        warm = cut(args.video, 12, Path(tmp) / "warm.mp4")
        base = ScanConfig(segmenter=args.segmenter, seg_size=parse_size(args.seg_size))
        fast = PRESETS["fast"]
        rows = {"torch": ("eager torch, K=1 (before)", base.replace(runtime="torch")),
                "auto": ("auto, K=1 (default)", base),
                "k2": ("auto, K=2", base.replace(seg_every=2)),
                "k3": ("auto, K=3", base.replace(seg_every=3)),
                "fast": ("--preset fast", base.replace(
                    seg_every=int(fast["seg_every"]), runtime="auto",
                    seg_size=parse_size(fast["seg_size"])))}
        wanted = args.rows.split(",")
        if any(r not in rows for r in wanted):
            ap.error(f"--rows: choose among {','.join(rows)}")
        rows = [rows[r] for r in wanted]
        print(f"clip: first {args.frames} frames of {args.video.name}; analysis "
              f"{base.size[0]}x{base.size[1]}, seg {args.seg_size} (fast: {fast['seg_size']}), "
              f"segmenter {args.segmenter}, predictor {base.predictor}")
        print(f"best of {args.repeats}, scan and models-alone alternating; 'cpu' ratios count "
              "frames per CPU-second of this process (all threads), which a loaded machine "
              "disturbs less than wall time")
        print(f"{'scan':<28} {'fingerprint':<28} {'scan fps':>8} {'models fps':>10} "
              f"{'vs torch':>8} {'scan/models':>11} {'cpu ratio':>9} {'build s':>7}")
        before = None
        for label, cfg in rows:
            scan_fps(warm, cfg)  # warm-up: exports and caches a runtime, warms the caches
            runs = [(scan_fps(clip, cfg), models_fps(clip, cfg)) for _ in range(args.repeats)]
            fps, cpu_fps = (max(r[0][k] for r in runs) for k in (0, 1))
            alone, cpu_alone = (max(r[1][k] for r in runs) for k in (0, 1))
            built = min(r[1][2] for r in runs)
            before = before or fps
            fp = build_segmenter(cfg).fingerprint.split(":", 1)[-1]
            print(f"{label:<28} {fp:<28} {fps:8.2f} {alone:10.2f} {fps / before:8.2f} "
                  f"{fps / alone:11.2f} {cpu_fps / cpu_alone:9.2f} {built:7.2f}", flush=True)
        print(f"peak RSS: {peak_rss_mib():.0f} MiB; " + machine_line().split("; ")[-1])


if __name__ == "__main__":
    main()
