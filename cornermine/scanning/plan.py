"""Incremental planning: which discovered videos need work in this run.

A video is its content (:func:`video.content_id`); where it lies is an
attribute. The planner identifies every discovered path, then sorts:

- *done*: a table of that content and configuration exists; skipped. If the
  table records a path that no longer holds the video (the archive moved), or
  another rel_path than this run's roots give it, the table is *relocated*,
  without model work, so that a rescan equals a fresh scan;
- *duplicate*: a second path of content already found in this run (a copy,
  or one file reached through two roots); it is one video, scanned once;
- *known failure*: unchanged content that failed at open/decode before; not
  retried unless asked to;
- *task*: everything else, scanned.

``index.parquet`` maps paths to (stats, id), so an unchanged file is
identified without hashing it (unless ``--verify full``, or a reader flagged
it). After planning, :meth:`Planner.table_fate` says which existing tables are
*superseded* (their path now holds other content) and which may be *pruned*
(their file is gone, below a root that was listed and not empty, and below no
sub-folder that is empty or could not be listed).
"""

from __future__ import annotations

import json
import logging
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

from cornermine.corpus.table_meta import TableMeta
from cornermine.errors import StoreError
from cornermine.scanning.jobs import INPUT_STAGES, Task
from cornermine.store.index import read_index, stat_key
from cornermine.store.layout import video_table_path
from cornermine.store.tables import (
    drop_parts,
    read_error_rows,
    read_meta,
    videos_in_progress,
)
from cornermine.video.discover import Discovery, VideoRef
from cornermine.video.identity import (
    SourceStat,
    file_fingerprint,
    fingerprint_stat,
    identify,
    same_content,
    source_stat,
)

log = logging.getLogger(__name__)


FUTURE_SLACK_S = 60.0  # an mtime this far ahead of the clock is taken for a wrong clock


def error_row(ref: VideoRef, stage: str, reason: str, fingerprint: dict | None, config_hash: str) -> dict:
    return {"video_id": ref.video_id, "path": str(ref.path), "stage": stage, "reason": reason,
            "fingerprint": json.dumps(fingerprint or {}, sort_keys=True), "config_hash": config_hash}


def row_fingerprint(row: dict | None) -> dict:
    """The fingerprint stored (as JSON) in an errors.parquet row."""
    try:
        return json.loads(row["fingerprint"]) if row else {}
    except (ValueError, TypeError):
        return {}


def entry_fingerprint(entry: dict) -> dict:
    """The fingerprint an index row caches."""
    fp = {k: entry.get(k) for k in ("size", "mtime_ns", "ctime_ns", "ino", "content")}
    if entry.get("full"):
        fp["full"] = entry["full"]
    return fp


@dataclass
class TableFate:
    """What happens to existing tables after planning (video ids).

    ``relocate``: tables whose recorded path or rel_path this run's roots change;
    ``superseded``: their path now holds other content; ``prunable``: their file is
    gone; ``mined``: their "video" lies inside a folder cornermine wrote (scanned by
    a version that did not recognise it), removed.
    """

    relocate: dict[str, VideoRef] = field(default_factory=dict)  # id -> new location
    superseded: list[str] = field(default_factory=list)
    prunable: list[str] = field(default_factory=list)
    mined: list[str] = field(default_factory=list)
    kept_gone: dict[str, Path] = field(default_factory=dict)  # gone, below this protected folder


class Planner:
    """Identifies discovered videos and sorts them (see the module docstring).

    ``tables``: video_id -> footer facts (:class:`TableMeta`: ``path``, ``config_hash``,
    ``fingerprint``, ...) of every table in OUT, from :func:`cornermine.corpus.inventory.inventory`.
    ``verify``: ``quick`` (unchanged stats mean unchanged content; changed stats are
    settled by the size and the first and last MiB) or ``full`` (every file hashed in
    full on every run). ``rechecks``: paths that an export or a report found changed
    (:func:`cornermine.store.index.flag_changed`): hashed again whatever their stats.
    """

    def __init__(self, out: Path, config_hash: str, tables: dict[str, TableMeta], retry_failed: bool,
                 min_age: float, verify: str = "quick", rechecks: dict[str, Path] | None = None) -> None:
        self.out, self.config_hash, self.tables = out, config_hash, tables
        self.retry_failed, self.min_age = retry_failed, min_age
        self.verify, self.rechecks = verify, rechecks or {}
        self.old_index = read_index(out)
        self.old_errors = {r["path"]: r for r in read_error_rows(out)}
        self.identified: dict[str, tuple[VideoRef, dict]] = {}  # path -> (ref, fingerprint)
        self.first: dict[str, VideoRef] = {}  # video_id -> the path that represents it
        self.duplicates: list[tuple[VideoRef, VideoRef]] = []  # (copy, original)
        self.errors: dict[str, dict] = {}  # path -> errors.parquet row
        self.tasks: list[Task] = []
        self.succeeded: set[str] = set()  # video ids scanned successfully in this run
        self.seen_paths: set[str] = set()
        self.future: list[str] = []  # paths whose mtime lies ahead of the clock
        self.skipped = self.pending = 0
        self.now = time.time()

    def add(self, ref: VideoRef) -> None:
        path = str(ref.path)
        self.seen_paths.add(path)
        key = source_stat(ref)
        if key is None:
            self.errors[path] = error_row(ref, "discover", "file disappeared", None, self.config_hash)
            return
        if self.min_age and self.age(path, key) < self.min_age:
            self.pending += 1  # probably still being recorded; next run takes it
            return
        entry = self.old_index.get(path)
        if entry and self.verify != "full" and path not in self.rechecks and self.fresh(entry, key):
            self._place(VideoRef(ref.path, ref.kind, ref.rel_path, entry["video_id"]),
                        entry_fingerprint(entry), done=True)
            return
        try:
            fp = self._fingerprint(ref, key)
        except OSError as exc:
            reason = f"cannot read: {exc.strerror or exc}"
            self.errors[path] = error_row(ref, "open", reason, None, self.config_hash)
            return
        ref = identify(ref, fp)
        table = self.tables.get(ref.video_id)
        done = bool(table and table.config_hash == self.config_hash
                    and same_content(self._reference(table, entry, ref.video_id), fp))
        self._place(ref, fp, done)

    def age(self, path: str, key: SourceStat) -> float:
        """Seconds since the video was last written. An mtime ahead of the clock (a
        recorder with a wrong clock, a copied file from 2099) would keep it pending for
        ever; its ctime, which the system sets, is taken instead and the path noted."""
        mtime = key.mtime_ns / 1e9
        if mtime > self.now + FUTURE_SLACK_S:
            self.future.append(path)
            return self.now - key.ctime_ns / 1e9
        return self.now - mtime

    def fresh(self, entry: dict, key: SourceStat) -> bool:
        """Whether an index row still describes its path and table, by stats alone.

        The source's stats (size, mtime, ctime, inode) must be those the row recorded:
        an edit whose mtime was put back changes the ctime, a modified copy moved over
        the file the inode. A table whose own stats changed (OUT copied or restored)
        is judged by its footer: made from this content and configuration."""
        if entry["config_hash"] != self.config_hash or _entry_stat(entry) != key:
            return False
        table = video_table_path(self.out, entry["video_id"])
        if stat_key(table) == (entry["table_size"], entry["table_mtime_ns"]):
            return True
        facts = self.tables.get(entry["video_id"])
        if facts is None:
            try:
                facts = TableMeta.from_dict(read_meta(table), table)
            except StoreError:  # MetadataError included: an unreadable footer is not fresh
                return False
        return (facts.config_hash == self.config_hash
                and same_content(facts.fingerprint, entry_fingerprint(entry)))

    def _reference(self, table: TableMeta, entry: dict | None, vid: str) -> dict:
        """The fingerprint a file must match to be done: its table's, with the whole-file
        hash an earlier ``--verify full`` run recorded in the index where the table has none."""
        fp = table.fingerprint
        if not fp.get("full") and entry and entry.get("video_id") == vid and entry.get("full"):
            fp = {**fp, "full": entry["full"]}
        return fp

    def _fingerprint(self, ref: VideoRef, key: SourceStat) -> dict:
        full = self.verify == "full"
        prev = row_fingerprint(self.old_errors.get(str(ref.path)))
        if prev and fingerprint_stat(prev) == key and (prev.get("full") or not full) \
                and str(ref.path) not in self.rechecks:
            return prev  # a known failure with unchanged stats: no need to hash it again
        return file_fingerprint(ref.path, full=full)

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
                and prev["config_hash"] == self.config_hash and same_content(row_fingerprint(prev), fp)):
            self.errors[path] = {**prev, "video_id": vid, "fingerprint": json.dumps(fp, sort_keys=True)}
            return
        self.first[vid] = ref
        self.tasks.append(Task(ref, fp))

    def table_fate(self, found: Discovery) -> TableFate:
        """Relocations, superseded, mined and prunable tables, given this run's
        discovery: a table is prunable when its file is gone below a healthy root, and
        not below a folder that could not be listed or is empty (``found.protected``)."""
        fate = TableFate()
        id_at = {p: ref.video_id for p, (ref, _) in self.identified.items()}
        tasks = {t.ref.video_id for t in self.tasks}
        for vid, facts in self.tables.items():
            stored = facts.path
            if vid in tasks:
                continue  # rescanned at its new path anyway
            if vid in self.first:
                ref = self.first[vid]
                if stored == str(ref.path):
                    if facts.rel_path != ref.rel_path:
                        fate.relocate[vid] = ref  # the same file below this run's roots
                elif id_at.get(stored) == vid or not self._still_holds(stored, vid, facts):
                    # moved, or a copy that sorts before the recorded path: as a fresh scan
                    fate.relocate[vid] = ref
            elif stored in id_at:
                fate.superseded.append(vid)  # its path now holds other content
            elif below_roots(stored, found.tool_folders):
                fate.mined.append(vid)
            elif below_roots(stored, found.healthy_roots) and not os.path.lexists(stored):
                guard = next((f for f in found.protected if below_roots(stored, [f])), None)
                if guard is None:
                    fate.prunable.append(vid)
                else:
                    fate.kept_gone[vid] = guard
        return fate

    def _still_holds(self, path: str, vid: str, facts: TableMeta) -> bool:
        """Whether ``path`` (outside this run's discovery) still holds video ``vid``."""
        if not path or not os.path.exists(path):
            return False
        entry = self.old_index.get(path)
        ref = VideoRef(Path(path), facts.kind or "file", facts.rel_path)
        if entry and entry["video_id"] == vid and _entry_stat(entry) == source_stat(ref):
            return True
        try:
            return same_content(file_fingerprint(Path(path)), facts.fingerprint)
        except OSError:
            return False


def _entry_stat(entry: dict) -> SourceStat | None:
    return fingerprint_stat(entry_fingerprint(entry))


def below_roots(path: str, roots: list[Path]) -> bool:
    """Whether ``path`` is one of ``roots`` or lies below one."""
    p = Path(path)
    return any(p == r or r in p.parents for r in roots)


def plan(out: Path, refs: list[VideoRef], rejects: list, config_hash: str, tables: dict[str, TableMeta], *,
         retry_failed: bool = False, min_age: float = 0.0, verify: str = "quick",
         rechecks: dict[str, Path] | None = None) -> Planner:
    """Identify and classify every discovered (and rejected) video; see :class:`Planner`."""
    planner = Planner(out, config_hash, tables, retry_failed, min_age, verify, rechecks)
    for r in rejects:
        planner.seen_paths.add(str(r.ref.path))
        planner.errors[str(r.ref.path)] = error_row(r.ref, "discover", r.reason, None, config_hash)
    for ref in refs:
        planner.add(ref)
    tasks = {t.ref.video_id for t in planner.tasks}
    for vid in videos_in_progress(out) & (set(planner.first) - tasks):
        drop_parts(out, vid)  # killed after its table was committed, before clean-up
    return planner
