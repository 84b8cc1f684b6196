"""A whole scan: lock OUT, discover, plan, run the executor, book outcomes, build the corpus.

A scan holds the lock on OUT (:mod:`cornermine.store.lock`) for its whole run,
skips videos whose table matches their content and configuration, records
failed videos in ``OUT/errors.parquet`` and goes on, and appends its start
and end to ``OUT/runs.jsonl`` (read by :mod:`cornermine.scanning.status`).
"""

from __future__ import annotations

import json
import logging
import os
import sys
import time
import uuid
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cornermine.config import DEFAULT_DETECTOR, ScanConfig, ScanOptions
from cornermine.corpus.build import build_corpus
from cornermine.corpus.groups import check_group_by
from cornermine.corpus.inventory import config_diff, inventory
from cornermine.corpus.meta import CorpusMeta
from cornermine.corpus.read import corpus_settings, top_frames
from cornermine.corpus.table_meta import TableMeta
from cornermine.errors import DiskFullError, StoreError, UsageError
from cornermine.scanning.allocator import limit_malloc_arenas
from cornermine.scanning.jobs import TOO_SHORT_STAGE, Job, Outcome, Task
from cornermine.scanning.plan import Planner, TableFate, below_roots, error_row, plan
from cornermine.store.index import (
    clear_rechecks,
    index_entry,
    read_rechecks,
    write_index,
)
from cornermine.store.layout import (
    mark_tool_folder,
    sweep_temporaries,
    video_table_path,
    writable_folder,
)
from cornermine.store.lock import OutLock, refuse_if_locked
from cornermine.store.names import one_line
from cornermine.store.runs import append_run
from cornermine.store.tables import drop_parts, read_meta, rewrite_table, video_tables, write_errors
from cornermine.video.discover import Discovery, discover_archive

log = logging.getLogger(__name__)


@dataclass
class ScanSummary:
    """What a scan did. ``fps`` is scored-and-decoded frames per wall second.

    ``videos_failed`` counts every discovered video in the failed state, also
    those that failed before and were not retried because they are unchanged.
    ``too_short`` lists the videos with no more frames than ``--history`` (nothing to
    score): an outcome of their own, not failures; they are retried only when they change.
    """

    out: Path
    videos_found: int = 0
    videos_scanned: int = 0
    videos_skipped: int = 0
    videos_failed: int = 0
    videos_pruned: int = 0
    videos_pending: int = 0
    videos_duplicate: int = 0
    videos_moved: int = 0
    videos_too_short: int = 0
    frames_scanned: int = 0
    seconds: float = 0.0
    failures: list[dict] = field(default_factory=list)
    too_short: list[dict] = field(default_factory=list)
    corpus: CorpusMeta = field(default_factory=CorpusMeta)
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
    """(``cfg`` with the models' fingerprints, predictor, segmenter, detector or None): built
    once, as every executor's worker builds them (:func:`cornermine.scanning.worker.build_models`)."""
    from cornermine.scanning.worker import build_models  # torch, OpenCV: once models are needed

    return build_models(cfg)


def recorded_detector(out: Path) -> str | None:
    """The ``--detector`` that OUT's video tables record (their first, by name): ``none`` for
    tables made before the detector; None when OUT holds no readable table."""
    tables = video_tables(out) if out.is_dir() else []
    if not tables:
        return None
    try:
        config = read_meta(tables[0]).get("config") or {}
    except StoreError:
        return None  # the inventory names it, under the lock
    return config.get("detector") or "none"


def resolve_detector(out: Path, cfg: ScanConfig) -> ScanConfig:
    """``cfg`` with an unset ``detector`` (None) made the one OUT's tables record, so that an
    OUT keeps its configuration until the user asks for another; DEFAULT_DETECTOR for a new
    OUT. Says so in one line where that is not the default."""
    if cfg.detector is not None:
        return cfg
    recorded = recorded_detector(out)
    if recorded is None or recorded == DEFAULT_DETECTOR:
        return cfg.replace(detector=DEFAULT_DETECTOR)
    log.warning("%s was scanned with --detector %s (tables made before the detector); "
                "keeping it: pass --detector %s to rescan it with the object detector", out,
                recorded, DEFAULT_DETECTOR, extra={"event": "detector_kept", "detector": recorded})
    return cfg.replace(detector=recorded)


def check_out(out: str | Path) -> Path:
    """OUT as an absolute path, created if needed; UsageError if it cannot be a folder."""
    return writable_folder(Path(out).expanduser().absolute(), "--out")


def scan(roots: Sequence[str | Path], out: str | Path, cfg: ScanConfig | None = None,
         options: ScanOptions | None = None, **keywords: Any) -> ScanSummary:
    """Scan every video below ``roots`` into ``out`` and rebuild the corpus.

    ``cfg`` says what is computed (None: the defaults), ``options`` how the run goes
    (:class:`ScanOptions`; None: the defaults). The options as keywords
    (``scan(roots, out, cfg, executor="ray")``) still work, with a DeprecationWarning.

    A video is identified by its content, so a moved archive, a copy or a
    second root reaching the same file is recognised without model work.
    Videos whose table already matches their content and the configuration
    are skipped; a failed, unchanged video is not retried unless
    ``retry_failed``; videos modified less than ``min_age`` seconds ago are
    left for the next run. A video that fails is recorded in
    ``out/errors.parquet`` and the scan goes on. ``prune`` deletes the tables
    of videos whose file is gone, only below roots that could be listed and
    are not empty. ``wait``: seconds to wait for the lock on ``out`` (LockError,
    exit 4, when it stays busy). ``executor`` is ``local`` or ``ray``
    (``address``, ``workers``: see :mod:`cornermine.scanning.executors.ray`). Raises
    DiskFullError when OUT fills up; StoreError (before any model runs) when
    OUT holds foreign tables or tables of another configuration that this
    run would not rescan. ``group_by`` (``video``, ``folder``, ``depth:N``,
    ``regex:PATTERN``; None keeps the corpus') groups the videos for the corpus'
    per-video normalisation; a grouping the corpus' mode cannot use, or a regex that
    misses a found video, is a UsageError before any video is scanned. ``verify``:
    ``quick`` (a file whose size, mtime, ctime and inode are unchanged is not read;
    others are identified by their size and first and last MiB) or ``full`` (every
    file is hashed in full on every run, so that an in-place edit anywhere is seen).
    """
    if keywords:
        if options is not None:
            raise TypeError("scan() takes options or the options as keywords, not both")
        warnings.warn("scan()'s option keywords are deprecated: pass "
                      f"scan(roots, out, cfg, ScanOptions({', '.join(f'{k}=...' for k in keywords)}))",
                      DeprecationWarning, stacklevel=2)
        options = ScanOptions(**keywords)  # an unknown keyword is a TypeError, as it was
    opts = options or ScanOptions()
    limit_malloc_arenas()  # before the models' and the scan's threads exist
    cfg = cfg or ScanConfig()
    for r in roots:  # a missing root leaves no OUT behind
        if not Path(r).exists():
            raise UsageError(f"no such file or folder: {r}")
    if opts.wait == 0:  # a run that another one holds off is told so at once, not after loading models
        refuse_if_locked(Path(out).expanduser().absolute())
    # Models first: a missing or corrupt model fails before OUT is created or touched.
    cfg = resolve_detector(Path(out).expanduser().absolute(), cfg)
    cfg, predictor, segmenter, detector = resolve_models(cfg)
    out = check_out(out)
    with OutLock(out, opts.wait, command="cornermine scan"):
        mark_tool_folder(out, "out")
        t0 = time.perf_counter()
        found = discover_archive(roots, exclude=[out])
        summary = ScanSummary(out=out, videos_found=len(found.refs) + len(found.rejects),
                              run_id=uuid.uuid4().hex[:12])
        append_run(out, {"event": "start", "run_id": summary.run_id,
                         "config_hash": cfg.config_hash,
                         "roots": [str(Path(r).absolute()) for r in roots],
                         "executor": opts.executor, "verify": opts.verify,
                         "videos_found": summary.videos_found})
        status = "error"
        try:
            _scan_locked(summary, out, found, cfg, (predictor, segmenter, detector),
                         opts.replace(progress=_show_progress(opts.progress)))
            status = "partial" if summary.failures else "ok"
        except DiskFullError:
            status = "disk_full"
            raise
        finally:
            summary.seconds = time.perf_counter() - t0
            _log_end(out, summary, status)
    return summary


def _scan_locked(summary: ScanSummary, out: Path, found: Discovery, cfg: ScanConfig, models,
                 opts: ScanOptions) -> None:
    from cornermine.scanning.executors import EXECUTORS

    prune = opts.prune
    sweep_temporaries(out)
    checked: dict[str, dict] = {}
    tables = inventory(out, checked)  # foreign, malformed or legacy tables stop us here
    for root, why in found.skipped_roots:
        log.warning("root %s %s: nothing below it is pruned or considered gone", root, why,
                    extra={"event": "root_skipped"})
    rechecks = read_rechecks(out)
    planner = plan(out, found.refs, found.rejects, cfg.config_hash, tables,
                   retry_failed=opts.retry_failed, min_age=opts.min_age, verify=opts.verify,
                   rechecks=rechecks)
    fate = planner.table_fate(found)
    refuse_other_configs(out, cfg, tables, planner, fate, prune)
    check_scan_grouping(out, opts.group_by, found)
    _warn_about(planner, fate, prune)
    moved = 0
    for vid, ref in fate.relocate.items():
        old = tables[vid]
        table = video_table_path(out, vid)
        rewrite_table(table, table, path=str(ref.path), rel_path=ref.rel_path)
        if old.path != str(ref.path):
            moved += 1
            log.info("video moved: %s -> %s (table updated, no model work)", old.path, ref.path,
                     extra={"event": "video_moved", "video_id": vid})
        else:
            log.info("%s: rel_path %s -> %s, as this run's roots give it (table updated)",
                     ref.path, old.rel_path, ref.rel_path,
                     extra={"event": "video_renamed", "video_id": vid})
    summary.videos_skipped, summary.videos_pending = planner.skipped, planner.pending
    summary.videos_duplicate, summary.videos_moved = len(planner.duplicates), moved
    by_id = {t.ref.video_id: t for t in planner.tasks}
    log.info("scan plan: %d to scan, %d unchanged, %d known failures, %d pending, %d copies",
             len(planner.tasks), planner.skipped, len(planner.errors), planner.pending,
             len(planner.duplicates))

    def on_result(o: Outcome) -> None:
        _record(out, summary, planner, by_id[o.video_id], o)

    job = Job(str(out), cfg, opts.checkpoint_frames)
    try:
        EXECUTORS[opts.executor](job, planner.tasks, on_result, opts, models=models)
    finally:
        _save_state(out, planner, fate, found, prune, summary)
    # Flags of paths hashed again above (or gone) have done their work; others wait.
    clear_rechecks([f for p, f in rechecks.items() if p in planner.identified or not os.path.lexists(p)])
    summary.videos_failed = len(summary.failures)
    # smooth is not part of the config hash: a scan's --smooth (0 off, None keep) acts here.
    summary.corpus = build_corpus(out, smooth=cfg.smooth, known=checked,
                                  group_by=opts.group_by)
    summary.top = top_frames(out, 5) if summary.corpus.n_videos else []


def _warn_about(planner: Planner, fate: TableFate, prune: bool) -> None:
    """One warning per odd thing this run met that changes nothing by itself."""
    for path in planner.future:
        log.warning("%s has a modification time in the future; its age for --min-age is taken "
                    "from its change time instead (check the clock of whatever wrote it)", path,
                    extra={"event": "future_mtime"})
    if prune and fate.kept_gone:
        folders = sorted({str(p) for p in fate.kept_gone.values()})
        log.warning("kept %d table(s) of videos that are gone below a folder that is empty or "
                    "cannot be listed (not mounted?): %s", len(fate.kept_gone),
                    ", ".join(folders[:3]) + (" ..." if len(folders) > 3 else ""),
                    extra={"event": "prune_protected"})


def check_scan_grouping(out: Path, group_by: str | None, found: Discovery) -> None:
    """UsageError, before any video is scanned, when ``group_by`` cannot be applied to the
    corpus this scan will build: a grouping with a mode that scales the whole corpus, or a
    regex that misses a video just found (tables of earlier runs are checked at the build)."""
    if group_by is None:
        return
    spec = check_group_by(group_by, corpus_settings(out).mode)
    if not spec.per_video:
        for ref in found.refs:
            spec.key(ref.rel_path, "")


def refuse_other_configs(out: Path, cfg: ScanConfig, tables: dict[str, TableMeta],
                         planner: Planner, fate: TableFate, prune: bool) -> None:
    """StoreError, before any model runs, when OUT would end with tables of two
    configurations: tables of another configuration that this run neither
    rescans nor removes."""
    going = {t.ref.video_id for t in planner.tasks} | set(fate.superseded)
    if prune:
        going |= set(fate.prunable)
    odd = [vid for vid, m in tables.items() if m.config_hash != cfg.config_hash and vid not in going]
    if not odd:
        return
    example = tables[odd[0]]
    stored = read_meta(video_table_path(out, odd[0])).get("config") or {}
    current = json.loads(json.dumps(cfg.to_dict(), default=str))  # as stored: lists, not tuples
    diff = config_diff(stored, current)
    raise StoreError(
        f"{out} holds {len(odd)} video table(s) made with another configuration "
        f"(differs in {', '.join(diff) or 'config'}) that this run would not rescan, e.g. "
        f"{example.path}; scan their folders in the same run, or use another --out")


def _record(out: Path, summary: ScanSummary, planner: Planner, task: Task, o: Outcome) -> None:
    """Book one outcome: on failure an error row (and no stale table)."""
    ref, vid = task.ref, task.ref.video_id
    if o.disk_full:
        raise DiskFullError(o.reason)
    if o.ok:
        planner.errors.pop(str(ref.path), None)
        planner.succeeded.add(vid)
        summary.videos_scanned += 1
        summary.frames_scanned += o.frames
        log.info("video finished: %s (%d frames in %.1f s, %.1f frames/s)", ref.path, o.frames,
                 o.seconds, o.frames / o.seconds if o.seconds else 0.0,
                 extra={"event": "video_finished", "video_id": vid, "frames": o.frames})
        return
    planner.errors[str(ref.path)] = error_row(ref, o.stage, o.reason, task.fingerprint, planner.config_hash)
    # Whatever table the video had describes a config that is gone.
    video_table_path(out, vid).unlink(missing_ok=True)
    if o.stage == TOO_SHORT_STAGE:
        log.warning("video not scored: %s is %s", ref.path, o.reason,
                    extra={"event": "video_too_short", "video_id": vid, "stage": o.stage})
        return
    log.error("video failed: %s at %s: %s", ref.path, o.stage, o.reason,
              extra={"event": "video_failed", "video_id": vid, "stage": o.stage})


def _save_state(out: Path, planner: Planner, fate: TableFate, found: Discovery, prune: bool,
                summary: ScanSummary) -> None:
    """Remove superseded (and with ``prune`` vanished) tables; write errors.parquet
    and index.parquet."""
    gone = list(fate.superseded) + list(fate.mined) + (list(fate.prunable) if prune else [])
    for vid in gone:
        video_table_path(out, vid).unlink(missing_ok=True)
        drop_parts(out, vid)
    if fate.superseded:
        log.info("replaced %d table(s) whose file now holds other content", len(fate.superseded))
    if fate.mined:
        log.warning("removed %d table(s) of files inside folders cornermine wrote (an OUT, an export, "
                    "a report or a segment DEST), which are never videos", len(fate.mined),
                    extra={"event": "tables_removed"})
    if prune:
        summary.videos_pruned = len(fate.prunable)
        if fate.prunable:
            log.info("pruned %d table(s) of videos whose file is gone", len(fate.prunable))
    seen = planner.seen_paths
    # An old failure below a root this run walked, that the walk did not meet again, is
    # gone or no longer fails (a folder that can be listed now): its row goes too.
    errors = {p: e for p, e in planner.old_errors.items() if p not in seen
              and not (below_roots(p, found.healthy_roots) and not below_roots(p, found.protected))}
    errors.update(planner.errors)
    listed = sorted((e for p, e in errors.items() if p in seen), key=lambda e: e["path"])
    # for people: the name on one line (errors.parquet keeps its exact bytes)
    shown = [{**e, "path": one_line(e["path"])} for e in listed]
    summary.failures = [e for e in shown if e["stage"] != TOO_SHORT_STAGE]
    summary.too_short = [e for e in shown if e["stage"] == TOO_SHORT_STAGE]
    summary.videos_too_short = len(summary.too_short)
    done = (set(planner.first) - {t.ref.video_id for t in planner.tasks}) | planner.succeeded
    index = {p: e for p, e in planner.old_index.items()
             if p not in seen and e["video_id"] not in gone
             and video_table_path(out, e["video_id"]).exists()}
    for ref, fp in planner.identified.values():
        if ref.video_id in done:
            entry = index_entry(ref, fp, planner.config_hash, video_table_path(out, ref.video_id))
            if entry:
                index[str(ref.path)] = entry
    if errors != planner.old_errors:
        write_errors(out, list(errors.values()))
    if index != planner.old_index:
        write_index(out, index)


def _log_end(out: Path, s: ScanSummary, status: str) -> None:
    record = {"event": "end", "run_id": s.run_id, "status": status, "seconds": round(s.seconds, 3),
              "videos_found": s.videos_found, "videos_scanned": s.videos_scanned,
              "videos_skipped": s.videos_skipped, "videos_failed": s.videos_failed,
              "videos_pending": s.videos_pending, "videos_pruned": s.videos_pruned,
              "videos_duplicate": s.videos_duplicate, "videos_moved": s.videos_moved,
              "videos_too_short": s.videos_too_short,
              "frames_scanned": s.frames_scanned, "fps": round(s.fps, 3)}
    # A run that stopped on an error says so in that error's one line; this is for the log.
    level = logging.DEBUG if status == "error" else logging.INFO
    log.log(level, "scan %s: %d scanned, %d unchanged, %d failed, %d frames in %.1f s", status,
            s.videos_scanned, s.videos_skipped, s.videos_failed, s.frames_scanned, s.seconds,
            extra={"event": "scan_finished", **record})
    try:
        append_run(out, record)
    except DiskFullError:
        if status != "disk_full":
            raise
