"""End-to-end scan throughput in one run: eager torch (before runtimes), the previous default
(segmentation at 1024x512 under ``--runtime auto``), the current default, keyframes, and the
fast preset; each scan against its models alone, with its peak memory.

Usage: python bench/scan_throughput.py [VIDEO] [--frames 48] [--rows torch,before,default,fast]
       [--auc before=0.93,default=0.92,fast=0.85] [--before-tree DIR]

The first ``--frames`` frames of VIDEO (default: solidWhiteRight of the shipped clips) are
copied to a temporary clip, so that one run stays short on a loaded machine. Every row is
measured on the same frames, one after the other:

* ``scan fps``: ``cornermine.api.scan`` frames/s (model loading included, but any runtime
  export is cached by a warm-up scan of a 12-frame clip first), each scan in a fresh child
  process so that ``peak MiB`` is that scan's own peak resident memory;
* ``models fps``: building the segmenter and predictor, then the same segmentation
  (keyframes, flow carry and relevant-class probabilities included) and prediction on the
  same decoded frames, with no decoding, scoring or storing; ``build s`` is the building
  alone (a scan pays it once per run);
* ``vs torch``, ``vs before``: scan fps over the eager-torch row and over the previous
  default; ``cpu`` columns are the same in frames per CPU-second of the scan's process (all
  threads), which a shared machine disturbs less than wall time;
* ``AUC``: the mean AUC of the default score on the harder benchmark for that row's
  settings, as given by ``--auc`` (bench/synthetic_corner_cases.py measures it).

Scan and models-alone alternate ``--repeats`` times per row and the best of each is kept.

``--before-tree DIR`` (a checkout of an older version, e.g. ``git worktree add ../before
COMMIT``) adds a second table: the whole command ``python -m
cornermine scan CLIP --out TMP`` (interpreter start and imports included), with each tree's own
defaults, from that checkout and from this one, alternating ``--repeats`` times, best kept;
CPU time and peak memory are the command's own (``wait4``, its VmHWM).
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import cv2  # noqa: E402
from machine import machine_line, peak_rss_mib  # noqa: E402

from cornermine import ScanConfig, ScanOptions, scan  # noqa: E402
from cornermine.config import parse_size  # noqa: E402
from cornermine.predict.base import HistoryWindows
from cornermine.predict.registry import build_predictor  # noqa: E402
from cornermine.relevance.keyframes import Keyframes  # noqa: E402
from cornermine.segment.build import build_segmenter  # noqa: E402
from cornermine.settings import PRESETS  # noqa: E402
from cornermine.video.decode import iter_chunks, to_analysis_grey  # noqa: E402
from cornermine.video.discover import discover

DEFAULT_VIDEO = Path(__file__).resolve().parents[1] / "examples" / "data" / "solidWhiteRight.mp4"
PREVIOUS_SEG_SIZE = (1024, 512)  # the default segmentation size before 512x256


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


def _scan_child(video: Path, cfg: ScanConfig, conn) -> None:
    with tempfile.TemporaryDirectory() as out:
        t0, c0 = time.perf_counter(), time.process_time()
        s = scan([video], out, cfg, ScanOptions(progress=False))
        conn.send((s.frames_scanned / (time.perf_counter() - t0),
                   s.frames_scanned / (time.process_time() - c0), peak_rss_mib()))


def scan_fps(video: Path, cfg: ScanConfig) -> tuple[float, float, float]:
    """(frames/s of wall time, frames per CPU-second, peak resident MiB) of one scan, run in
    a fresh child process (imports and model building included, as a cron scan pays them)."""
    ctx = multiprocessing.get_context("spawn")
    here, there = ctx.Pipe()
    child = ctx.Process(target=_scan_child, args=(video, cfg, there))
    child.start()
    result = here.recv()
    child.join()
    return result


# Runs cornermine's CLI as ``python -m cornermine`` and writes the process's /proc status
# (VmHWM: its own peak; ru_maxrss would carry the parent's across fork and exec) at exit.
_CLI = ("import atexit, runpy, sys; out = sys.argv.pop(1); "
        "atexit.register(lambda: open(out, 'w').write(open('/proc/self/status').read())); "
        "sys.argv[0] = 'cornermine'; runpy.run_module('cornermine', run_name='__main__')")


def cli_fps(tree: Path, video: Path, frames: int) -> tuple[float, float, float]:
    """(frames/s of wall time, frames per CPU-second, peak resident MiB) of the whole command
    ``python -m cornermine scan VIDEO --out TMP --quiet`` run from the checkout ``tree``."""
    with tempfile.TemporaryDirectory() as tmp:
        status = Path(tmp) / "status"
        env = {**os.environ, "PYTHONPATH": str(tree)}
        t0 = time.perf_counter()
        proc = subprocess.Popen([sys.executable, "-c", _CLI, str(status), "scan", str(video),
                                 "--out", str(Path(tmp) / "out"), "--quiet"], cwd=tree, env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        err = proc.stderr.read()
        _, status_code, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        if os.waitstatus_to_exitcode(status_code):
            raise SystemExit(f"scan from {tree} failed: {err.decode()[-2000:]}")
        peak = next(int(line.split()[1]) / 1024 for line in status.read_text().splitlines()
                    if line.startswith("VmHWM:"))
    return frames / wall, frames / (usage.ru_utime + usage.ru_stime), peak


def compare_trees(before: Path, clip: Path, warm: Path, repeats: int) -> None:
    """The second table: the whole scan command from ``before`` and from this checkout."""
    frames = int(cv2.VideoCapture(str(clip)).get(cv2.CAP_PROP_FRAME_COUNT))
    here = Path(__file__).resolve().parents[1]
    trees = {"before (--before-tree)": before.resolve(), "this checkout": here}
    for tree in trees.values():
        cli_fps(tree, warm, 12)  # exports and caches each tree's runtime
    runs: dict[str, list[tuple[float, float, float]]] = {label: [] for label in trees}
    for _ in range(repeats):
        for label, tree in trees.items():
            runs[label].append(cli_fps(tree, clip, frames))
    best = {label: (max(r[0] for r in got), max(r[1] for r in got), min(r[2] for r in got))
            for label, got in runs.items()}
    print(f"\nwhole command, each tree's defaults ({frames} frames; best of {repeats}, alternating)")
    print(f"{'tree':<24} {'path':<40} {'fps':>6} {'cpu fps':>7} {'vs before':>9} "
          f"{'cpu vs before':>13} {'peak MiB':>8}")
    ref = best["before (--before-tree)"]
    for label, tree in trees.items():
        fps, cpu, peak = best[label]
        print(f"{label:<24} {str(tree):<40} {fps:6.2f} {cpu:7.2f} {fps / ref[0]:9.2f} "
              f"{cpu / ref[1]:13.2f} {peak:8.0f}", flush=True)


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
            _, predictor_flows, _ = pred.forecast(win)
            flows = keys.chunk_flows(grey, pos, predictor_flows)
            keys.relevance(seg, rgb, pos, (h, w), flows, cfg.relevant_ids)
    return n / (time.perf_counter() - t0), n / (time.process_time() - c0), built


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("video", nargs="?", type=Path, default=DEFAULT_VIDEO)
    ap.add_argument("--frames", type=int, default=48)
    ap.add_argument("--segmenter", default="espnetv2")
    ap.add_argument("--repeats", type=int, default=2,
                    help="alternate scan and models-alone this many times per row; keep the best")
    ap.add_argument("--rows", default="torch,before,default,fast",
                    help="comma-separated subset of torch,before,default,k2,fast")
    ap.add_argument("--auc", default="", help="ROW=AUC,... from the harder benchmark, printed per row")
    ap.add_argument("--before-tree", type=Path, default=None,
                    help="a checkout of an older commit: also time the whole scan command from "
                         "it and from this checkout, each with its own defaults")
    args = ap.parse_args()
    auc = dict(kv.split("=") for kv in args.auc.split(",") if kv)
    print(machine_line())
    with tempfile.TemporaryDirectory() as tmp:
        clip = cut(args.video, args.frames, Path(tmp) / "clip.mp4")
        warm = cut(args.video, 12, Path(tmp) / "warm.mp4")
        default = ScanConfig(segmenter=args.segmenter)
        before = default.replace(seg_size=PREVIOUS_SEG_SIZE)
        fast = PRESETS["fast"]
        rows = {"torch": ("eager torch, 1024x512", before.replace(runtime="torch")),
                "before": ("previous default, 1024x512", before),
                "default": (f"default, {default.seg_size[0]}x{default.seg_size[1]}", default),
                "k2": ("default, K=2", default.replace(seg_every=2)),
                "fast": ("--preset fast", default.replace(
                    seg_every=int(fast["seg_every"]), runtime=fast["runtime"],
                    seg_size=parse_size(fast["seg_size"])))}
        wanted = [r for r in args.rows.split(",") if r]
        if any(r not in rows for r in wanted):
            ap.error(f"--rows: choose among {','.join(rows)}")
        print(f"clip: first {args.frames} frames of {args.video.name}; analysis "
              f"{default.size[0]}x{default.size[1]}, segmenter {args.segmenter}, predictor "
              f"{default.predictor}")
        print(f"best of {args.repeats}, scan and models-alone alternating; 'cpu' columns count "
              "frames per CPU-second of the scan's process (all threads)")
        print(f"{'row':<28} {'fingerprint':<34} {'scan fps':>8} {'cpu fps':>7} {'models fps':>10} "
              f"{'vs torch':>8} {'vs before':>9} {'cpu vs before':>13} {'peak MiB':>8} "
              f"{'build s':>7} {'AUC':>6}")
        ref: dict[str, tuple[float, float]] = {}
        for key in wanted:
            label, cfg = rows[key]
            scan_fps(warm, cfg)  # warm-up: exports and caches a runtime, warms the caches
            runs = [(scan_fps(clip, cfg), models_fps(clip, cfg)) for _ in range(args.repeats)]
            fps, cpu_fps = (max(r[0][k] for r in runs) for k in (0, 1))
            peak = min(r[0][2] for r in runs)
            alone = max(r[1][0] for r in runs)
            built = min(r[1][2] for r in runs)
            ref.setdefault("torch", (fps, cpu_fps))
            if key == "before":
                ref["before"] = (fps, cpu_fps)
            b = ref.get("before", (float("nan"), float("nan")))
            fp = build_segmenter(cfg).fingerprint.split(":", 1)[-1]
            print(f"{label:<28} {fp:<34} {fps:8.2f} {cpu_fps:7.2f} {alone:10.2f} "
                  f"{fps / ref['torch'][0]:8.2f} {fps / b[0]:9.2f} {cpu_fps / b[1]:13.2f} "
                  f"{peak:8.0f} {built:7.2f} {auc.get(key, '-'):>6}", flush=True)
        if args.before_tree is not None:
            compare_trees(args.before_tree, clip, warm, args.repeats)
        print(machine_line().split("; ")[-1])


if __name__ == "__main__":
    main()
