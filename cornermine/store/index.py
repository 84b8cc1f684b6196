"""``OUT/index.parquet``: the identity cache of done videos.

It only caches what the tables' footers say, keyed by file stats, so that an unchanged
archive is recognised without opening 10,000 footers or hashing 10,000 videos; a missing
or stale entry falls back to the footer, so losing the index costs time, never results.
"""

from __future__ import annotations

import hashlib
import logging
import os
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from cornermine.store.layout import INDEX_FILE
from cornermine.store.tables import write_table_atomic

log = logging.getLogger(__name__)


# --- index: a cache of the done videos' stats --------------------------------

INDEX_SCHEMA = pa.schema(
    [
        ("video_id", pa.string()),    # content id of what lies at path
        ("rel_path", pa.string()),
        ("path", pa.string()),        # the key: one row per known location
        ("size", pa.int64()),         # source bytes, as last seen
        ("mtime_ns", pa.int64()),     # source mtime, as last seen
        ("content", pa.string()),     # head+tail hash of the source (video.file_fingerprint)
        ("config_hash", pa.string()),
        ("table_size", pa.int64()),   # stats of scores/<video_id>.parquet when verified
        ("table_mtime_ns", pa.int64()),
    ]
)


def stat_key(path: Path) -> tuple[int, int] | None:
    """(size, mtime_ns) of a file, or None if it cannot be stat'ed."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    return st.st_size, st.st_mtime_ns


def read_index(out: Path) -> dict[str, dict]:
    """source path -> index row; empty when missing or unreadable (it is only a cache)."""
    path = Path(out) / INDEX_FILE
    if not path.exists():
        return {}
    try:
        rows = pq.read_table(path, schema=INDEX_SCHEMA).to_pylist()
    except (OSError, pa.ArrowInvalid) as exc:
        log.warning("ignoring unreadable %s (%s); it is rebuilt from the tables", path, exc)
        return {}
    return {r["path"]: r for r in rows}


def write_index(out: Path, entries: dict[str, dict]) -> None:
    rows = [entries[k] for k in sorted(entries)]
    write_table_atomic(pa.Table.from_pylist(rows, schema=INDEX_SCHEMA), Path(out) / INDEX_FILE)


def index_entry(ref, fingerprint: dict, chash: str, table: Path) -> dict | None:
    """The index row of a path ``ref`` (a :class:`video.VideoRef` with its id)
    whose video's (just verified) table is ``table``; None if it is gone."""
    key = stat_key(table)
    if key is None:
        return None
    return {"video_id": ref.video_id, "rel_path": ref.rel_path, "path": str(ref.path),
            "size": fingerprint["size"], "mtime_ns": fingerprint["mtime_ns"],
            "content": fingerprint["content"], "config_hash": chash,
            "table_size": key[0], "table_mtime_ns": key[1]}


def tables_digest(tables: list[Path], extra: str = "") -> str:
    """A digest of the names and stats of ``tables``: it changes whenever one is
    added, removed or rewritten, so an unchanged corpus need not be rebuilt."""
    h = hashlib.sha256(extra.encode())
    for p in tables:
        h.update(f"{p.name}:{stat_key(p)}\n".encode())
    return h.hexdigest()[:32]
