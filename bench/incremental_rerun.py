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
   start-up and imports);
6. ``export --top 500 --dry-run`` (the event selection and its plan) and the report's
   streaming pass over the corpus (``corpus_stats``), which must not load it whole;
7. one more synthetic table and ``cornermine.api.normalize`` (not forced): the corpus'
   share of step 4, without the new video's scan.

Each step prints its wall time, the bytes of the files under OUT that it created or
rewrote, and the peak RSS of this process during the step (Linux: VmHWM, reset before
each step; scan workers in other processes are not counted). The last line is the
archive's size on disk. ``--size`` sets the analysis size and with it the patch grid
(128x64: 2 x 4 patches; 512x256, the scan's default: 8 x 16). It runs against whatever
``cornermine`` is importable, so ``PYTHONPATH=OLD_CHECKOUT`` measures an older version.

Usage: python bench/incremental_rerun.py [--videos 10000] [--frames 20] [--dir DIR] [--size WxH]
"""

from __future__ import annotations

import argparse
import dataclasses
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


def flags(cfg: ScanConfig) -> list[str]:
    return ["--segmenter", "none", "--predictor", "last", "--size", f"{cfg.size[0]}x{cfg.size[1]}",
            "--history", "2"]


def files_state(out: Path) -> dict[str, tuple[int, int]]:
    """path -> (size, mtime_ns) of every file under OUT."""
    state = {}
    for dirpath, _, names in os.walk(out):
        for n in names:
            try:
                st = os.stat(os.path.join(dirpath, n))
            except FileNotFoundError:
                continue
            state[os.path.join(dirpath, n)] = (st.st_size, st.st_mtime_ns)
    return state


def written_bytes(before: dict[str, tuple[int, int]], after: dict[str, tuple[int, int]]) -> int:
    """Bytes of the files that are new or rewritten (changed size or mtime)."""
    return sum(size for p, (size, mtime) in after.items() if before.get(p) != (size, mtime))


def reset_peak_rss() -> None:
    try:
        Path("/proc/self/clear_refs").write_text("5")  # resets VmHWM (Linux)
    except OSError:
        pass


def peak_rss_mib() -> float:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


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
        # eps_prime_splat: null, as predictor `last` (no optical flow) writes it, so that the
        # corpus' eps source (falling back to eps_prime_exposure) is the same before and after
        # the new real video; otherwise that video switches the source and rewrites everything
        cols[name] = (pa.nulls(frames, pa.float64()) if name == "eps_prime_splat"
                      else pa.array(eps, pa.float64(), mask=~valid))
    flat = pa.array(rng.random(frames * cells, dtype=np.float32))
    offsets = pa.array(np.arange(frames + 1, dtype=np.int32) * cells)
    cols["patch_eps_prime"] = pa.ListArray.from_arrays(offsets, flat, mask=pa.array(~valid))
    cols["seg_keyframe"] = pa.array([None] * frames, pa.bool_())  # --segmenter none
    cols["objects"] = pa.array([None] * frames, VIDEO_SCHEMA.field("objects").type)
    return pa.Table.from_pydict(cols, schema=VIDEO_SCHEMA)


def build(root: Path, out: Path, n: int, frames: int, base: ScanConfig, seed: int = 0,
          name: str = "drive") -> None:
    cfg = resolve_models(base)[0]  # [0]: the resolved config, whatever else a version returns
    rng = np.random.default_rng(seed)
    for k in range(n):  # 100 folders of 100 files, like days of drives
        p = root / f"day{k // 100:03d}" / f"{name}{k:05d}.mp4"
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(rng.bytes(2048))
    for ref in discover([root]):
        if not ref.path.name.startswith(name):
            continue
        fp = file_fingerprint(ref.path)
        ref = identify(ref, fp)
        meta = video_meta(ref, VideoInfo(25.0, frames, 160, 96), cfg, fp)
        meta["frames"] = frames
        t = synthetic_table(ref.video_id, str(ref.path), frames, tuple(meta["patch_grid"]), rng)
        write_table_atomic(t.replace_schema_metadata(with_meta(t.schema, meta).metadata),
                           video_table_path(out, ref.video_id))


def timed(label: str, fn, out: Path) -> float:
    before = files_state(out)
    reset_peak_rss()
    t0 = time.perf_counter()
    s = fn()
    dt = time.perf_counter() - t0
    rss = peak_rss_mib()
    wrote = written_bytes(before, files_state(out))
    extra = (f"scanned {s.videos_scanned}, skipped {s.videos_skipped}"
             if hasattr(s, "videos_skipped") else "")
    print(f"{label:<52} {dt:8.2f} s  {wrote / 1e6:10.1f} MB written  {rss:7.0f} MiB peak   {extra}",
          flush=True)
    return dt


def du(path: Path) -> int:
    return sum(size for size, _ in files_state(path).values())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--videos", type=int, default=10_000)
    ap.add_argument("--frames", type=int, default=20, help="rows per synthetic table")
    ap.add_argument("--dir", type=Path, default=None, help="work folder (default: a temp dir)")
    ap.add_argument("--size", default="128x64", help="analysis size WxH (sets the patch grid)")
    args = ap.parse_args()
    w, h = (int(x) for x in args.size.lower().split("x"))
    cfg = dataclasses.replace(CFG, size=(w, h))
    work = Path(args.dir or tempfile.mkdtemp(prefix="cm_bench_"))
    root, out = work / "archive", work / "out"
    print(f"machine: {machine()}")
    print(f"archive: {args.videos} videos x {args.frames} rows = {args.videos * args.frames / 1e6:g} M rows, "
          f"size {w}x{h}, in {work}")
    t0 = time.perf_counter()
    build(root, out, args.videos, args.frames, cfg)
    print(f"{'building synthetic archive and tables':<52} {time.perf_counter() - t0:8.2f} s")
    run = lambda: scan([root], out, cfg, ScanOptions(progress=False))  # noqa: E731
    timed("1. first run (no index, no corpus yet)", run, out)
    timed("2. re-run, nothing changed", run, out)
    files = sorted(root.rglob("*.mp4"))
    for p in files[:: 100]:
        st = p.stat()
        os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    timed("3. re-run after touching 1 % of the files", run, out)
    import cv2

    vw = cv2.VideoWriter(str(root / "day000" / "new.mp4"), cv2.VideoWriter_fourcc(*"mp4v"),
                         25, (max(160, w), max(96, h)))
    for i in range(args.frames):
        vw.write(np.full((max(96, h), max(160, w), 3), (i * 37) % 255, np.uint8))
    vw.release()
    timed("4. re-run with one new video (scan + re-normalise)", run, out)
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "cornermine", "scan", str(root), "--out", str(out),
                        "--quiet", *flags(cfg)], capture_output=True, text=True)
    dt = time.perf_counter() - t0
    print(f"{'5. CLI re-run, nothing changed (incl. start-up)':<52} {dt:8.2f} s   "
          f"exit {r.returncode}: {r.stdout.splitlines()[0] if r.stdout else r.stderr[-200:]}")
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "import cornermine.cli.main"], check=True)
    print(f"{'   of which Python start-up + imports':<52} {time.perf_counter() - t0:8.2f} s")
    from cornermine.api import ExportConfig, export
    from cornermine.corpus.events import Selection
    from cornermine.report.build import corpus_stats

    timed("6a. export --top 500 --dry-run (events and plan)",
          lambda: export(out, work / "export", ExportConfig(selection=Selection(top=500)), dry_run=True), out)
    timed("6b. report's streaming pass (corpus_stats)", lambda: corpus_stats(out, "eps"), out)
    from cornermine.api import normalize

    build(root, out, 1, args.frames, cfg, seed=1, name="extra")  # one more synthetic table
    timed("7. one more new table, the corpus alone (normalize)", lambda: normalize(out), out)
    print(f"{'OUT on disk':<52} {du(out) / 1e9:8.2f} GB  (scores/ and the corpus)")
    if args.dir is None:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
