"""How long does a cron re-run take over a large, unchanged archive?

Builds an archive of N tiny files (default 10,000) and, for each, the score
table a scan would have written (synthetic eps', real footers with the real
fingerprint and config hash), then times ``cornermine.api.scan``:

1. first run over the tables (no index.parquet, no corpus yet): every video is
   hashed and its footer read, then index and corpus are written;
2. re-run with nothing changed: the steady state of a cron job;
3. re-run after ``touch``-ing 1 % of the files (new mtime, same bytes);
4. re-run with one new real video (scanned, then the corpus is re-normalised);
5. the same unchanged re-run through the CLI in a subprocess (adds Python
   start-up and imports).

Usage: python bench/incremental_rerun.py [--videos 10000] [--frames 20] [--dir DIR]
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import numpy as np
import pyarrow as pa
from machine import machine_line  # noqa: E402

import cornermine
from cornermine.api import resolve_models, scan
from cornermine.config import ScanConfig, ScanOptions
from cornermine.scanning.worker import video_meta
from cornermine.store.layout import video_table_path
from cornermine.store.tables import (
    FLOAT_SCORE_COLUMNS,
    VIDEO_SCHEMA,
    with_meta,
    write_table_atomic,
)
from cornermine.video.decode import VideoInfo
from cornermine.video.discover import discover
from cornermine.video.identity import file_fingerprint, identify

CFG = ScanConfig(segmenter="none", predictor="last", size=(128, 64), history=2)
FLAGS = ["--segmenter", "none", "--predictor", "last", "--size", "128x64", "--history", "2"]


def machine() -> str:
    """bench/machine.py's line plus the versions this benchmark depends on."""
    import pyarrow

    versions = f"; pyarrow {pyarrow.__version__}, cornermine {cornermine.__version__}"
    return machine_line().removeprefix("machine: ") + versions


def synthetic_table(video_id: str, path: str, frames: int, grid: tuple[int, int],
                    rng: np.random.Generator) -> pa.Table:
    cells = grid[0] * grid[1]
    eps = rng.gamma(2.0, 1000.0, frames)
    valid = np.arange(frames) >= CFG.history
    cols = {
        "video_id": pa.array([video_id] * frames), "path": pa.array([path] * frames),
        "frame": pa.array(np.arange(frames), pa.int64()),
        "time_s": pa.array(np.arange(frames) / 25.0),
    }
    for name in FLOAT_SCORE_COLUMNS:
        cols[name] = pa.array(eps, pa.float64(), mask=~valid)
    flat = pa.array(rng.random(frames * cells, dtype=np.float32))
    offsets = pa.array(np.arange(frames + 1, dtype=np.int32) * cells)
    cols["patch_eps_prime"] = pa.ListArray.from_arrays(offsets, flat, mask=pa.array(~valid))
    cols["seg_keyframe"] = pa.array([None] * frames, pa.bool_())  # --segmenter none
    cols["objects"] = pa.array([None] * frames, VIDEO_SCHEMA.field("objects").type)
    return pa.Table.from_pydict(cols, schema=VIDEO_SCHEMA)


def build(root: Path, out: Path, n: int, frames: int) -> None:
    cfg, _, _, _ = resolve_models(CFG)
    rng = np.random.default_rng(0)
    for k in range(n):  # 100 folders of 100 files, like days of drives
        p = root / f"day{k // 100:03d}" / f"drive{k:05d}.mp4"
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(rng.bytes(2048))
    for ref in discover([root]):
        fp = file_fingerprint(ref.path)
        ref = identify(ref, fp)
        meta = video_meta(ref, VideoInfo(25.0, frames, 160, 96), cfg, fp)
        meta["frames"] = frames
        t = synthetic_table(ref.video_id, str(ref.path), frames, tuple(meta["patch_grid"]), rng)
        write_table_atomic(t.replace_schema_metadata(with_meta(t.schema, meta).metadata),
                           video_table_path(out, ref.video_id))


def timed(label: str, fn) -> float:
    t0 = time.perf_counter()
    s = fn()
    dt = time.perf_counter() - t0
    extra = (f"scanned {s.videos_scanned}, skipped {s.videos_skipped}"
             if hasattr(s, "videos_skipped") else "")
    print(f"{label:<52} {dt:8.2f} s   {extra}")
    return dt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--videos", type=int, default=10_000)
    ap.add_argument("--frames", type=int, default=20, help="rows per synthetic table")
    ap.add_argument("--dir", type=Path, default=None, help="work folder (default: a temp dir)")
    args = ap.parse_args()
    work = Path(args.dir or tempfile.mkdtemp(prefix="cm_bench_"))
    root, out = work / "archive", work / "out"
    print(f"machine: {machine()}")
    print(f"archive: {args.videos} videos x {args.frames} rows, in {work}")
    t0 = time.perf_counter()
    build(root, out, args.videos, args.frames)
    print(f"{'building synthetic archive and tables':<52} {time.perf_counter() - t0:8.2f} s")
    run = lambda: scan([root], out, CFG, ScanOptions(progress=False))  # noqa: E731
    timed("1. first run (no index, no corpus yet)", run)
    timed("2. re-run, nothing changed", run)
    files = sorted(root.rglob("*.mp4"))
    for p in files[:: 100]:
        st = p.stat()
        os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    timed("3. re-run after touching 1 % of the files", run)
    import cv2

    vw = cv2.VideoWriter(str(root / "day000" / "new.mp4"), cv2.VideoWriter_fourcc(*"mp4v"),
                         25, (160, 96))
    for i in range(args.frames):
        vw.write(np.full((96, 160, 3), (i * 37) % 255, np.uint8))
    vw.release()
    timed("4. re-run with one new video (scan + re-normalise)", run)
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "cornermine", "scan", str(root), "--out", str(out),
                        "--quiet", *FLAGS], capture_output=True, text=True)
    dt = time.perf_counter() - t0
    print(f"{'5. CLI re-run, nothing changed (incl. start-up)':<52} {dt:8.2f} s   "
          f"exit {r.returncode}: {r.stdout.splitlines()[0] if r.stdout else r.stderr[-200:]}")
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "import cornermine.cli.main"], check=True)
    print(f"{'   of which Python start-up + imports':<52} {time.perf_counter() - t0:8.2f} s")
    if args.dir is None:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
