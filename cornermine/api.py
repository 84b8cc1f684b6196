"""The Python API: compose the stages from a config. The CLI is a thin layer over it.

>>> from cornermine import ScanConfig, scan, read_corpus
>>> summary = scan(["/data/drives"], "/data/cm_out", ScanConfig(segmenter="none"))
>>> df = read_corpus("/data/cm_out")          # one row per frame, with eps

A scan holds the lock on OUT (:mod:`cornermine.lock`) for its whole run,
skips videos whose table matches their content and configuration, records
failed videos in ``OUT/errors.parquet`` and goes on, and appends its start
and end to ``OUT/runs.jsonl`` (read by :func:`status`).
"""

from __future__ import annotations

import logging
import math
import os
import sys
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd
import pyarrow.parquet as pq

from .config import ScanConfig, config_hash
from .incremental import Planner, error_row, plan
from .errors import DiskFullError, StoreError, UsageError
from .lock import OutLock, holder_alive, read_holder
from .normalize import build_corpus
from .pipeline import FLUSH_FRAMES, Job, Outcome, Task
from .predict import build_predictor
from .segment import build_segmenter
from .store import (
    CORPUS_FILE, append_run, drop_parts, index_entry, read_errors, read_index, read_meta,
    read_runs, stat_key, sweep_temporaries, video_table_path, video_tables, videos_in_progress,
    write_errors, write_index,
)
from .video import VideoRef, discover

log = logging.getLogger(__name__)


@dataclass
class ScanSummary:
    """What a scan did. ``fps`` is scored-and-decoded frames per wall second.

    ``videos_failed`` counts every discovered video in the failed state, also
    those that failed before and were not retried because they are unchanged.
    """

    out: Path
    videos_found: int = 0
    videos_scanned: int = 0
    videos_skipped: int = 0
    videos_failed: int = 0
    videos_pruned: int = 0
    videos_pending: int = 0
    frames_scanned: int = 0
    seconds: float = 0.0
    failures: list[dict] = field(default_factory=list)
    corpus: dict = field(default_factory=dict)
    top: list[dict] = field(default_factory=list)
    run_id: str = ""

    @property
    def fps(self) -> float:
        return self.frames_scanned / self.seconds if self.seconds > 0 else 0.0


def _show_progress(progress: bool | None) -> bool:
    if progress is None:
        return sys.stdout.isatty() and sys.stderr.isatty()
    return progress


def resolve_models(cfg: ScanConfig):
    """Build the predictor and segmenter (fails before any decoding) and return
    the config with their fingerprints filled in."""
    segmenter = build_segmenter(cfg)
    predictor = build_predictor(cfg)
    fps = (("predictor", predictor.fingerprint), ("segmenter", segmenter.fingerprint))
    return cfg.replace(model_fingerprints=fps), predictor, segmenter


def check_out(out: str | Path) -> Path:
    """OUT as an absolute path, created if needed; UsageError if it cannot be a folder."""
    out = Path(out).expanduser().absolute()
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out} exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"cannot create --out {out}: {exc.strerror}") from None
    if not os.access(out, os.W_OK | os.X_OK):
        raise UsageError(f"--out {out} is not writable")
    return out


def scan(roots: Sequence[str | Path], out: str | Path, cfg: ScanConfig | None = None, *,
         progress: bool | None = None, prune: bool = False, wait: float = 0.0,
         executor: str = "local", address: str | None = None, workers: int = 0,
         checkpoint_frames: int = FLUSH_FRAMES, retry_failed: bool = False,
         min_age: float = 0.0) -> ScanSummary:
    """Scan every video below ``roots`` into ``out`` and rebuild the corpus.

    Videos whose table already matches their content and the configuration
    are skipped; a failed, unchanged video is not retried unless
    ``retry_failed``; videos modified less than ``min_age`` seconds ago are
    left for the next run. A video that fails is recorded in
    ``out/errors.parquet`` and the scan goes on. ``wait``: seconds to wait for
    the lock on ``out`` (LockError, exit 4, when it stays busy). ``executor``
    is ``local`` or ``ray`` (``address``, ``workers``: see
    :mod:`cornermine.executors.ray`). Raises DiskFullError when OUT fills up.
    """
    from .executors import EXECUTORS

    if executor not in EXECUTORS:
        raise UsageError(f"--executor must be one of {', '.join(EXECUTORS)}, got {executor!r}")
    cfg = cfg or ScanConfig()
    # Models first: a missing or corrupt model fails before OUT is created or touched.
    cfg, predictor, segmenter = resolve_models(cfg)
    out = check_out(out)
    with OutLock(out, wait, command="cornermine scan"):
        t0 = time.perf_counter()
        rejects: list = []
        refs = discover(roots, rejects=rejects)
        chash = config_hash(cfg)
        summary = ScanSummary(out=out, videos_found=len(refs) + len(rejects),
                              run_id=uuid.uuid4().hex[:12])
        append_run(out, {"event": "start", "run_id": summary.run_id, "config_hash": chash,
                         "roots": [str(Path(r).absolute()) for r in roots],
                         "executor": executor, "videos_found": summary.videos_found})
        status = "error"
        try:
            _scan_locked(summary, out, refs, rejects, cfg, chash, (predictor, segmenter), prune,
                         dict(executor=executor, address=address, workers=workers,
                              checkpoint_frames=checkpoint_frames, retry_failed=retry_failed,
                              min_age=min_age, progress=_show_progress(progress)))
            status = "partial" if summary.failures else "ok"
        except DiskFullError:
            status = "disk_full"
            raise
        finally:
            summary.seconds = time.perf_counter() - t0
            _log_end(out, summary, status)
    return summary


def _scan_locked(summary: ScanSummary, out: Path, refs, rejects, cfg, chash, models, prune,
                 opts: dict) -> None:
    from .executors import EXECUTORS

    sweep_temporaries(out)
    planner = plan(out, refs, rejects, chash, retry_failed=opts["retry_failed"],
                   min_age=opts["min_age"])
    summary.videos_skipped, summary.videos_pending = planner.skipped, planner.pending
    by_id = {t.ref.video_id: t for t in planner.tasks}
    log.info("scan plan: %d to scan, %d unchanged, %d known failures, %d pending",
             len(planner.tasks), planner.skipped, len(planner.errors), planner.pending)

    def on_result(o: Outcome) -> None:
        _record(out, summary, planner, by_id[o.video_id], o, chash)

    job = Job(str(out), cfg, chash, opts["checkpoint_frames"])
    try:
        EXECUTORS[opts["executor"]](job, planner.tasks, on_result, models=models,
                                    progress=opts["progress"], address=opts["address"],
                                    workers=opts["workers"])
    finally:
        _save_state(out, planner, {r.video_id for r in refs} | {r.ref.video_id for r in rejects},
                    prune, summary)
    summary.videos_failed = len(summary.failures)
    # smooth is not part of the config hash; a scan's --smooth > 0 sets it here.
    summary.corpus = build_corpus(out, smooth=cfg.smooth if cfg.smooth > 0 else None)
    summary.top = top_frames(out, 5) if summary.corpus.get("n_videos") else []


def _record(out: Path, summary: ScanSummary, planner: Planner, task: Task, o: Outcome,
            chash: str) -> None:
    """Book one outcome: index entry on success, error row (and no stale table) on failure."""
    ref, vid = task.ref, task.ref.video_id
    if o.disk_full:
        raise DiskFullError(o.reason)
    if o.ok:
        planner.errors.pop(vid, None)
        entry = index_entry(vid, ref.rel_path, str(ref.path), task.fingerprint, chash,
                            video_table_path(out, vid))
        if entry:
            planner.index[vid] = entry
        summary.videos_scanned += 1
        summary.frames_scanned += o.frames
        log.info("video finished: %s (%d frames in %.1f s, %.1f frames/s)", ref.path, o.frames,
                 o.seconds, o.frames / o.seconds if o.seconds else 0.0,
                 extra={"event": "video_finished", "video_id": vid, "frames": o.frames})
        return
    planner.errors[vid] = error_row(ref, o.stage, o.reason, task.fingerprint, chash)
    # Whatever table the video had describes bytes or a config that are gone.
    video_table_path(out, vid).unlink(missing_ok=True)
    log.warning("video failed: %s at %s: %s", ref.path, o.stage, o.reason,
                extra={"event": "video_failed", "video_id": vid, "stage": o.stage})


def _save_state(out: Path, planner: Planner, discovered: set[str], prune: bool,
                summary: ScanSummary) -> None:
    """Write errors.parquet and index.parquet; drop vanished videos with ``prune``."""
    if prune:
        summary.videos_pruned = prune_missing(out, discovered)
    tables = {p.stem for p in video_tables(out)}
    errors = {k: v for k, v in planner.old_errors.items()
              if k not in discovered and (not prune)}
    errors.update(planner.errors)
    summary.failures = sorted((e for k, e in errors.items() if k in discovered),
                              key=lambda e: e["path"])
    index = {k: v for k, v in planner.old_index.items() if k not in discovered and k in tables}
    index.update({k: v for k, v in planner.index.items() if k in tables})
    if errors != planner.old_errors or set(errors) != set(planner.old_errors):
        write_errors(out, list(errors.values()))
    if index != planner.old_index:
        write_index(out, index)


def _log_end(out: Path, s: ScanSummary, status: str) -> None:
    record = {"event": "end", "run_id": s.run_id, "status": status, "seconds": round(s.seconds, 3),
              "videos_found": s.videos_found, "videos_scanned": s.videos_scanned,
              "videos_skipped": s.videos_skipped, "videos_failed": s.videos_failed,
              "videos_pending": s.videos_pending, "videos_pruned": s.videos_pruned,
              "frames_scanned": s.frames_scanned, "fps": round(s.fps, 3)}
    log.info("scan %s: %d scanned, %d unchanged, %d failed, %d frames in %.1f s", status,
             s.videos_scanned, s.videos_skipped, s.videos_failed, s.frames_scanned, s.seconds,
             extra={"event": "scan_finished", **record})
    try:
        append_run(out, record)
    except DiskFullError:
        if status != "disk_full":
            raise


def prune_missing(out: Path, keep: set[str] | list[VideoRef]) -> int:
    """Delete tables (and progress) of videos not in ``keep``; returns how many tables."""
    keep_ids = {k.video_id if isinstance(k, VideoRef) else k for k in keep}
    gone = [p for p in video_tables(out) if p.stem not in keep_ids]
    for p in gone:
        p.unlink()
    for vid in videos_in_progress(out) - keep_ids:
        drop_parts(out, vid)
    if gone:
        log.info("pruned %d table(s) of videos that no longer exist", len(gone))
    return len(gone)


def normalize(out: str | Path, *, wait: float = 0.0, force: bool = False,
              smooth: float | None = None, mode: str | None = None) -> dict:
    """Rebuild ``out/corpus.parquet`` from stored eps' without running any model.

    Holds the lock on ``out`` (``wait`` seconds at most); ``force`` rebuilds even
    when no table changed. ``smooth`` (seconds) and ``mode`` (``"corpus"`` or
    ``"video"``) override the corpus' settings; None keeps them.
    """
    out = Path(out)
    if not out.is_dir():
        raise UsageError(f"{out} is not an output folder of a scan")
    if mode not in (None, "corpus", "video"):
        raise UsageError(f"--normalize must be corpus or video, got {mode!r}")
    with OutLock(out, wait, command="cornermine normalize"):
        return build_corpus(out, force=force, smooth=smooth, normalize=mode)


def read_corpus(out: str | Path, columns: list[str] | None = None) -> pd.DataFrame:
    """The corpus table as a DataFrame (one row per frame)."""
    path = Path(out) / CORPUS_FILE
    if not path.exists():
        raise StoreError(f"{path} does not exist; run `cornermine scan` first")
    return pq.read_table(path, columns=columns).to_pandas()


def top_frames(out: str | Path, k: int = 5) -> list[dict]:
    """The k frames with the highest eps in the corpus (ties: first in corpus order).

    Reads only the row groups (one per video) whose eps maximum, from the
    Parquet statistics, can still beat the k-th best so far, so that an
    archive of 10,000 videos costs a few row groups, not the whole corpus.
    """
    path = Path(out) / CORPUS_FILE
    if not path.exists():
        raise StoreError(f"{path} does not exist; run `cornermine scan` first")
    cols = ["path", "frame", "time_s", "eps", "eps_prime"]
    pf = pq.ParquetFile(path)
    md = pf.metadata
    names = [md.schema.column(j).path for j in range(md.num_columns)]
    j = names.index("eps")
    groups, start = [], 0
    for i in range(md.num_row_groups):
        rg = md.row_group(i)
        st = rg.column(j).statistics
        if st is not None and st.null_count == rg.num_rows:
            pass  # no scored frame in this group
        elif st is not None and st.has_min_max:
            groups.append((float(st.max), i, start))
        else:
            groups.append((math.inf, i, start))
        start += rg.num_rows
    best: pd.DataFrame | None = None
    for hi, i, first in sorted(groups, key=lambda g: (-g[0], g[1])):
        if best is not None and len(best) >= k and hi < best["eps"].iloc[-1]:
            break
        df = pf.read_row_group(i, columns=cols).to_pandas()
        df["_pos"] = np.arange(first, first + len(df))
        rows = df.dropna(subset=["eps"])
        best = rows if best is None else pd.concat([best, rows])
        best = best.sort_values(["eps", "_pos"], ascending=[False, True]).head(k)
    return [] if best is None else best.drop(columns="_pos").to_dict("records")


def wait_seconds(wait: bool, timeout: float) -> float:
    """The CLI's ``--wait``/``--wait-timeout`` as seconds for :class:`OutLock`."""
    return (timeout if math.isfinite(timeout) else math.inf) if wait else 0.0


def status(out: str | Path, *, list_limit: int = 20) -> dict:
    """What OUT holds and what the last run did, without taking the lock.

    Keys: ``scanned`` (videos with a table), ``failed``, ``pending`` (found
    below the last run's roots but neither done for its configuration nor
    failed; None if no run is recorded), ``frames``/``scored_frames`` of the
    corpus, ``last_run`` (start/end times, seconds, fps, counts, status:
    ok, partial, disk_full, error, running or interrupted), ``last_busy_run``
    (time, seconds and fps of the last run that scanned frames), ``running`` (the
    lock holder while a run is in progress), ``roots``, and up to
    ``list_limit`` ``failed_videos`` and ``pending_videos``.
    """
    out = Path(out)
    if not out.is_dir():
        raise UsageError(f"{out} is not an output folder of a scan")
    errors = read_errors(out).to_pylist()
    runs = read_runs(out)
    start = next((r for r in reversed(runs) if r.get("event") == "start"), None)
    end = next((r for r in reversed(runs) if r.get("event") == "end"
                and start and r.get("run_id") == start.get("run_id")), None)
    holder = read_holder(out)
    running = holder if holder and holder_alive(holder) is not False else None
    pending = _pending(out, start, {e["video_id"] for e in errors}) if start else None
    try:
        corpus = read_meta(out / CORPUS_FILE) if (out / CORPUS_FILE).exists() else {}
    except StoreError:
        corpus = {}
    last = None
    if start:
        state = end["status"] if end else ("running" if running else "interrupted")
        last = {"run_id": start.get("run_id"), "started": _iso(start.get("time")),
                "finished": _iso(end.get("time")) if end else None, "status": state}
        for k in ("seconds", "fps", "frames_scanned", "videos_scanned", "videos_skipped",
                  "videos_failed"):
            last[k] = end.get(k) if end else None
    busy = next((r for r in reversed(runs) if r.get("event") == "end"
                 and r.get("frames_scanned")), None)
    return {
        "out": str(out), "scanned": len(video_tables(out)), "failed": len(errors),
        "pending": None if pending is None else len(pending),
        "frames": corpus.get("n_frames", 0), "scored_frames": corpus.get("n_scored_frames", 0),
        "roots": start.get("roots") if start else None, "last_run": last, "running": running,
        "last_busy_run": None if busy is None else {
            "finished": _iso(busy.get("time")), "seconds": busy.get("seconds"),
            "fps": busy.get("fps"), "frames_scanned": busy.get("frames_scanned")},
        "failed_videos": [{k: e[k] for k in ("path", "stage", "reason")} for e in errors][:list_limit],
        "pending_videos": (pending or [])[:list_limit],
    }


def _pending(out: Path, start: dict, failed: set[str]) -> list[str]:
    """Paths below the recorded roots that the next run would scan (by stats, no hashing)."""
    roots = [r for r in start.get("roots", []) if Path(r).exists()]
    index = read_index(out)
    chash = start.get("config_hash")
    todo = []
    for ref in discover(roots) if roots else []:
        if ref.video_id in failed:
            continue
        entry, key = index.get(ref.video_id), stat_key(ref.path)
        table = video_table_path(out, ref.video_id)
        if entry and entry["config_hash"] == chash and key == (entry["size"], entry["mtime_ns"]) \
                and stat_key(table) == (entry["table_size"], entry["table_mtime_ns"]):
            continue
        if table.exists() and ref.kind == "file":
            try:
                meta = read_meta(table)
            except StoreError:
                meta = {}
            fp = meta.get("fingerprint") or {}
            if meta.get("config_hash") == chash and key == (fp.get("size"), fp.get("mtime_ns")):
                continue
        todo.append(str(ref.path))
    return todo


def _iso(t: float | None) -> str | None:
    if t is None:
        return None
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(t))
