"""Incremental planning: which discovered videos need work in this run.

A video is its content (:func:`video.content_id`); where it lies is an
attribute. The planner identifies every discovered path, then sorts:

- *done*: a table of that content and configuration exists; skipped. If the
  table records a path that no longer holds the video (the archive moved),
  the table is *relocated* to the new path, without model work;
- *duplicate*: a second path of content already found in this run (a copy,
  or one file reached through two roots); it is one video, scanned once;
- *known failure*: unchanged content that failed at open/decode before; not
  retried unless asked to;
- *task*: everything else, scanned.

``index.parquet`` maps paths to (stats, id), so an unchanged file is
identified without hashing it. After planning, :meth:`Planner.outcome_for_tables`
says which existing tables are *superseded* (their path now holds other
content) and which may be *pruned* (their file is gone, below a root that
was listed and not empty).
"""

from __future__ import annotations

import json
import logging
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

from cornermine.scanning.worker import INPUT_STAGES, Task
from cornermine.store.index import read_index, stat_key
from cornermine.store.layout import video_table_path
from cornermine.store.tables import drop_parts, read_errors, videos_in_progress
from cornermine.video.discover import VideoRef
from cornermine.video.identity import (
    file_fingerprint,
    identify,
    same_content,
    source_stat,
)

log = logging.getLogger(__name__)


def error_row(ref: VideoRef, stage: str, reason: str, fingerprint: dict | None, chash: str) -> dict:
    return {"video_id": ref.video_id, "path": str(ref.path), "stage": stage, "reason": reason,
            "fingerprint": json.dumps(fingerprint or {}, sort_keys=True), "config_hash": chash}


def row_fingerprint(row: dict | None) -> dict:
    """The fingerprint stored (as JSON) in an errors.parquet row."""
    try:
        return json.loads(row["fingerprint"]) if row else {}
    except (ValueError, TypeError):
        return {}


def entry_fingerprint(entry: dict) -> dict:
    """The fingerprint an index row caches."""
    return {"size": entry["size"], "mtime_ns": entry["mtime_ns"], "content": entry["content"]}


@dataclass
class TableFate:
    """What happens to existing tables after planning (video ids)."""

    relocate: dict[str, VideoRef] = field(default_factory=dict)  # id -> new location
    superseded: list[str] = field(default_factory=list)
    prunable: list[str] = field(default_factory=list)


class Planner:
    """Identifies discovered videos and sorts them (see the module docstring).

    ``tables``: video_id -> footer facts (``path``, ``config_hash``,
    ``fingerprint``, ...) of every table in OUT, from :func:`store.check_tables`.
    """

    def __init__(self, out: Path, chash: str, tables: dict[str, dict], retry_failed: bool,
                 min_age: float) -> None:
        self.out, self.chash, self.tables = out, chash, tables
        self.retry_failed, self.min_age = retry_failed, min_age
        self.old_index = read_index(out)
        self.old_errors = {r["path"]: r for r in read_errors(out).to_pylist()}
        self.identified: dict[str, tuple[VideoRef, dict]] = {}  # path -> (ref, fingerprint)
        self.first: dict[str, VideoRef] = {}  # video_id -> the path that represents it
        self.duplicates: list[tuple[VideoRef, VideoRef]] = []  # (copy, original)
        self.errors: dict[str, dict] = {}  # path -> errors.parquet row
        self.tasks: list[Task] = []
        self.succeeded: set[str] = set()  # video ids scanned successfully in this run
        self.seen_paths: set[str] = set()
        self.skipped = self.pending = 0
        self.now = time.time()

    def add(self, ref: VideoRef) -> None:
        path = str(ref.path)
        self.seen_paths.add(path)
        key = source_stat(ref)
        if key is None:
            self.errors[path] = error_row(ref, "discover", "file disappeared", None, self.chash)
            return
        if self.min_age and self.now - key[1] / 1e9 < self.min_age:
            self.pending += 1  # probably still being recorded; next run takes it
            return
        entry = self.old_index.get(path)
        if entry and self.fresh(entry, key):
            self._place(VideoRef(ref.path, ref.kind, ref.rel_path, entry["video_id"]),
                        entry_fingerprint(entry), done=True)
            return
        try:
            fp = self._fingerprint(ref, key)
        except OSError as exc:
            reason = f"cannot read: {exc.strerror or exc}"
            self.errors[path] = error_row(ref, "open", reason, None, self.chash)
            return
        ref = identify(ref, fp)
        table = self.tables.get(ref.video_id)
        done = bool(table and table["config_hash"] == self.chash
                    and same_content(table["fingerprint"], fp))
        self._place(ref, fp, done)

    def fresh(self, entry: dict, key: tuple[int, int]) -> bool:
        """Whether an index row still describes its path and table, by stats alone."""
        table = stat_key(video_table_path(self.out, entry["video_id"]))
        return (entry["config_hash"] == self.chash and (entry["size"], entry["mtime_ns"]) == key
                and table == (entry["table_size"], entry["table_mtime_ns"]))

    def _fingerprint(self, ref: VideoRef, key: tuple[int, int]) -> dict:
        prev = row_fingerprint(self.old_errors.get(str(ref.path)))
        if prev and (prev.get("size"), prev.get("mtime_ns")) == key:
            return prev  # a known failure with unchanged stats: no need to hash it again
        return file_fingerprint(ref.path)

    def _place(self, ref: VideoRef, fp: dict, done: bool) -> None:
        vid, path = ref.video_id, str(ref.path)
        self.identified[path] = (ref, fp)
        if vid in self.first:
            self.duplicates.append((ref, self.first[vid]))
            log.info("%s has the same content as %s: one video, scanned once", ref.path,
                     self.first[vid].path, extra={"event": "video_duplicate", "video_id": vid})
            return
        if done:
            self.first[vid] = ref
            self.skipped += 1
            return
        prev = self.old_errors.get(path)
        if (prev and not self.retry_failed and prev["stage"] in INPUT_STAGES
                and prev["config_hash"] == self.chash and same_content(row_fingerprint(prev), fp)):
            self.errors[path] = {**prev, "video_id": vid, "fingerprint": json.dumps(fp, sort_keys=True)}
            return
        self.first[vid] = ref
        self.tasks.append(Task(ref, fp))

    def table_fate(self, healthy_roots: list[Path], unlisted: list[Path] = ()) -> TableFate:
        """Relocations, superseded and prunable tables, given this run's discovery:
        a table is prunable when its file is gone below a healthy root, and not
        below a folder that could not be listed."""
        fate = TableFate()
        id_at = {p: ref.video_id for p, (ref, _) in self.identified.items()}
        tasks = {t.ref.video_id for t in self.tasks}
        for vid, facts in self.tables.items():
            stored = facts.get("path") or ""
            if vid in tasks:
                continue  # rescanned at its new path anyway
            if vid in self.first:
                if id_at.get(stored) != vid and not self._still_holds(stored, vid, facts):
                    fate.relocate[vid] = self.first[vid]
            elif stored in id_at:
                fate.superseded.append(vid)  # its path now holds other content
            elif (below_roots(stored, healthy_roots) and not below_roots(stored, list(unlisted))
                  and not os.path.lexists(stored)):
                fate.prunable.append(vid)
        return fate

    def _still_holds(self, path: str, vid: str, facts: dict) -> bool:
        """Whether ``path`` (outside this run's discovery) still holds video ``vid``."""
        if not path or not os.path.exists(path):
            return False
        entry = self.old_index.get(path)
        if entry and entry["video_id"] == vid and stat_key(Path(path)) == (entry["size"], entry["mtime_ns"]):
            return True
        try:
            return same_content(file_fingerprint(Path(path)), facts.get("fingerprint"))
        except OSError:
            return False


def below_roots(path: str, roots: list[Path]) -> bool:
    """Whether ``path`` is one of ``roots`` or lies below one."""
    p = Path(path)
    return any(p == r or r in p.parents for r in roots)


def plan(out: Path, refs: list[VideoRef], rejects: list, chash: str, tables: dict[str, dict], *,
         retry_failed: bool = False, min_age: float = 0.0) -> Planner:
    """Identify and classify every discovered (and rejected) video; see :class:`Planner`."""
    planner = Planner(out, chash, tables, retry_failed, min_age)
    for r in rejects:
        planner.seen_paths.add(str(r.ref.path))
        planner.errors[str(r.ref.path)] = error_row(r.ref, "discover", r.reason, None, chash)
    for ref in refs:
        planner.add(ref)
    tasks = {t.ref.video_id for t in planner.tasks}
    for vid in videos_in_progress(out) & (set(planner.first) - tasks):
        drop_parts(out, vid)  # killed after its table was committed, before clean-up
    return planner
