"""Incremental planning: which discovered videos need work in this run.

A video is skipped when its table matches its content and the configuration;
``index.parquet`` recognises unchanged files by their stats without hashing
them. Known failures of unchanged files are not retried unless asked to.
"""

from __future__ import annotations

import json
import logging
import os
import time
from pathlib import Path

from .errors import StoreError
from .pipeline import INPUT_STAGES, Task
from .store import (
    drop_parts, index_entry, read_errors, read_index, read_meta, stat_key, video_table_path,
    videos_in_progress,
)
from .video import VideoRef, file_fingerprint, same_content

log = logging.getLogger(__name__)


def is_done(out: Path, ref: VideoRef, chash: str, fingerprint: dict) -> bool:
    """Whether ``ref`` already has a complete table for this config and content."""
    path = video_table_path(out, ref.video_id)
    if not path.exists():
        return False
    try:
        meta = read_meta(path)
    except StoreError:
        return False
    return meta.get("config_hash") == chash and same_content(meta.get("fingerprint"), fingerprint)


def error_row(ref: VideoRef, stage: str, reason: str, fingerprint: dict | None, chash: str) -> dict:
    return {"video_id": ref.video_id, "path": str(ref.path), "stage": stage, "reason": reason,
            "fingerprint": json.dumps(fingerprint or {}, sort_keys=True), "config_hash": chash}


def _row_fingerprint(row: dict | None) -> dict:
    try:
        return json.loads(row["fingerprint"]) if row else {}
    except (ValueError, TypeError):
        return {}


class Planner:
    """Sorts discovered videos into done (skip), known failures and work to do.

    An unchanged video is recognised from ``index.parquet`` by two stats (the
    source's and its table's) without hashing it or opening its table; only a
    video whose stats moved is hashed and checked against its table's footer.
    """

    def __init__(self, out: Path, chash: str, retry_failed: bool, min_age: float) -> None:
        self.out, self.chash = out, chash
        self.scores = str(video_table_path(out, "x").parent)
        self.retry_failed, self.min_age = retry_failed, min_age
        self.old_index = read_index(out)
        self.old_errors = {r["video_id"]: r for r in read_errors(out).to_pylist()}
        self.index: dict[str, dict] = {}
        self.errors: dict[str, dict] = {}
        self.tasks: list[Task] = []
        self.skipped = self.pending = 0
        self.now = time.time()

    def add(self, ref: VideoRef) -> None:
        key = stat_key(ref.path) if ref.kind == "file" else None
        if ref.kind == "file" and key is None:
            self.errors[ref.video_id] = error_row(ref, "discover", "file disappeared", None,
                                                   self.chash)
            return
        if key and self.min_age and self.now - key[1] / 1e9 < self.min_age:
            self.pending += 1  # probably still being recorded; next run takes it
            return
        entry = self.old_index.get(ref.video_id)
        if key and entry and self._fresh(entry, key, ref):
            self.index[ref.video_id] = entry
            self.skipped += 1
            return
        try:
            fp = self._fingerprint(ref, key)
        except OSError as exc:
            reason = f"cannot read: {exc.strerror or exc}"
            self.errors[ref.video_id] = error_row(ref, "open", reason, None, self.chash)
            return
        self._decide(ref, fp)

    def _fresh(self, entry: dict, key: tuple[int, int], ref: VideoRef) -> bool:
        table = stat_key(os.path.join(self.scores, ref.video_id + ".parquet"))
        return (entry["config_hash"] == self.chash and (entry["size"], entry["mtime_ns"]) == key
                and table == (entry["table_size"], entry["table_mtime_ns"]))

    def _fingerprint(self, ref: VideoRef, key: tuple[int, int] | None) -> dict:
        prev = _row_fingerprint(self.old_errors.get(ref.video_id))
        if key and prev and (prev.get("size"), prev.get("mtime_ns")) == key:
            return prev  # a known failure with unchanged stats: no need to hash it again
        return file_fingerprint(ref.path)

    def _decide(self, ref: VideoRef, fp: dict) -> None:
        vid = ref.video_id
        table = video_table_path(self.out, vid)
        if is_done(self.out, ref, self.chash, fp):
            entry = index_entry(vid, ref.rel_path, str(ref.path), fp, self.chash, table)
            if entry:
                self.index[vid] = entry
            self.skipped += 1
            return
        prev = self.old_errors.get(vid)
        if (prev and not self.retry_failed and prev["stage"] in INPUT_STAGES
                and prev["config_hash"] == self.chash and same_content(_row_fingerprint(prev), fp)):
            self.errors[vid] = {**prev, "fingerprint": json.dumps(fp, sort_keys=True)}
            return
        self.tasks.append(Task(ref, fp))


def plan(out: Path, refs: list[VideoRef], rejects: list, chash: str, *,
         retry_failed: bool = False, min_age: float = 0.0) -> Planner:
    """Classify every discovered (and rejected) video; see :class:`Planner`."""
    planner = Planner(out, chash, retry_failed, min_age)
    for r in rejects:
        planner.errors[r.ref.video_id] = error_row(r.ref, "discover", r.reason, None, chash)
    for ref in refs:
        planner.add(ref)
    leftover = videos_in_progress(out) & set(planner.index)
    for vid in leftover:  # killed after its table was committed, before clean-up
        drop_parts(out, vid)
    return planner
