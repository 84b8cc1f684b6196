"""``cornermine status``: what OUT holds and what its last run did, without the lock.

Reads ``runs.jsonl``, ``errors.parquet``, ``index.parquet`` and the corpus metadata;
writes nothing.
"""

from __future__ import annotations

import dataclasses
import os
import time
from pathlib import Path

from cornermine.corpus.inventory import inventory
from cornermine.corpus.meta import CorpusMeta
from cornermine.corpus.read import recorded_corpus_settings, settings_phrase, stored_meta
from cornermine.errors import LegacyLayoutError, StoreError
from cornermine.scanning.jobs import TOO_SHORT_STAGE
from cornermine.scanning.plan import Planner
from cornermine.store.index import read_rechecks
from cornermine.store.layout import CORPUS_FILE, check_out_folder
from cornermine.store.lock import holder_alive, read_holder
from cornermine.store.names import display_name
from cornermine.store.runs import read_runs
from cornermine.store.tables import read_error_rows, video_tables
from cornermine.video.discover import discover_archive
from cornermine.video.identity import source_stat


def status(out: str | Path, *, list_limit: int = 20) -> dict:
    """What OUT holds and what the last run did, without taking the lock.

    Keys: ``scanned`` (videos with a table), ``failed`` (failed files that
    still exist), ``pending`` (found below the last run's roots but neither
    known by stats to be done for its configuration nor failed; None if no run
    is recorded), ``frames``/``scored_frames`` of the corpus, ``last_run``
    (start/end times, seconds, fps, counts, status: ok, partial, disk_full,
    error, running or interrupted), ``last_busy_run`` (time, seconds and fps of
    the last run that scanned frames), ``running`` (the lock holder while a run
    is in progress), ``roots``, ``normalization`` (how the corpus was normalised:
    ``normalize``, ``clip``, ``group_by``, ``n_groups``, ``eps_source``, ``smooth``, and
    ``name`` as reports print it; None without a corpus), ``warnings`` (problems with OUT itself), and up
    to ``list_limit`` ``failed_videos`` and ``pending_videos``.
    """
    out = check_out_folder(out)
    listed = [e for e in read_error_rows(out) if os.path.lexists(e["path"])]
    errors = [e for e in listed if e["stage"] != TOO_SHORT_STAGE]
    runs = read_runs(out)
    start = next((r for r in reversed(runs) if r.get("event") == "start"), None)
    end = next((r for r in reversed(runs) if r.get("event") == "end"
                and start and r.get("run_id") == start.get("run_id")), None)
    holder = read_holder(out)
    running = holder if holder and holder_alive(holder) is not False else None
    warnings: list[str] = []
    legacy = _legacy(out)
    if legacy:
        warnings.append(legacy)
    pending = _pending(out, start, {e["path"] for e in listed}) if start and not legacy else None
    corpus: CorpusMeta | None = None
    if (out / CORPUS_FILE).exists():
        try:
            corpus = stored_meta(out)
        except StoreError as exc:
            recorded = recorded_corpus_settings(out)
            warnings.append(f"{exc}; run `cornermine normalize {out}` to rebuild it with its "
                            f"recorded settings ({settings_phrase(recorded)})" if recorded else
                            f"{exc}; rebuild it with `cornermine normalize {out} --normalize MODE "
                            "--group-by SPEC --smooth SECONDS --eps-source COLUMN`, naming the "
                            "settings it was built with")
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
        "too_short": len(listed) - len(errors),
        "pending": None if pending is None else len(pending),
        "frames": corpus.n_frames if corpus else 0, "scored_frames": corpus.n_scored_frames if corpus else 0,
        "roots": start.get("roots") if start else None, "last_run": last, "running": running,
        "normalization": normalization(corpus) if corpus else None,
        "last_busy_run": None if busy is None else {
            "finished": _iso(busy.get("time")), "seconds": busy.get("seconds"),
            "fps": busy.get("fps"), "frames_scanned": busy.get("frames_scanned")},
        "warnings": warnings,
        "failed_videos": [{"path": display_name(e["path"]), "stage": e["stage"], "reason": e["reason"]}
                          for e in errors][:list_limit],
        "pending_videos": (pending or [])[:list_limit],
    }


def normalization(meta: CorpusMeta) -> dict:
    """The corpus' normalisation settings, from its metadata
    (:class:`~cornermine.corpus.meta.CorpusSettings`), as ``status --json`` prints them."""
    settings = meta.settings
    return {**dataclasses.asdict(settings), "name": settings.name}


def _legacy(out: Path) -> str | None:
    """The warning for an OUT that needs ``cornermine migrate``, or None."""
    try:
        inventory(out)
    except LegacyLayoutError as exc:
        return str(exc)
    except StoreError:
        return None  # a foreign or damaged table: scan names it
    return None


def _pending(out: Path, start: dict, failed: set[str]) -> list[str]:
    """Paths below the recorded roots that the next scan would scan: not known, by their
    stats alone (no hashing), to be done for the last run's configuration, as the
    scan's planner decides (:meth:`Planner.fresh`), or flagged as changed by a reader."""
    roots = [r for r in start.get("roots", []) if Path(r).exists()]
    if not roots:
        return []
    planner = Planner(out, start.get("config_hash"), {}, retry_failed=False, min_age=0.0,
                      rechecks=read_rechecks(out))
    todo = []
    for ref in discover_archive(roots, exclude=[out]).refs:
        path = str(ref.path)
        entry, key = planner.old_index.get(path), source_stat(ref)
        if path in failed or (entry and key and path not in planner.rechecks
                              and planner.fresh(entry, key)):
            continue
        todo.append(path)
    return todo


def _iso(t: float | None) -> str | None:
    if t is None:
        return None
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(t))
