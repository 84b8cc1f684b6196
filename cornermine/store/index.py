"""``OUT/index.parquet``: the identity cache of done videos.

It only caches what the tables' footers say, keyed by file stats, so that an unchanged
archive is recognised without opening 10,000 footers or hashing 10,000 videos; a missing
or stale entry falls back to the footer, so losing the index costs time, never results.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from pathlib import Path
from typing import Protocol

import pyarrow as pa

from cornermine.errors import CornermineError
from cornermine.store.layout import INDEX_FILE
from cornermine.store.names import display_name, name_bytes, stored_name
from cornermine.store.tables import read_whole, write_table_atomic

log = logging.getLogger(__name__)


# --- index: a cache of the done videos' stats --------------------------------

INDEX_SCHEMA = pa.schema(
    [
        ("video_id", pa.string()),    # content id of what lies at path
        ("rel_path", pa.string()),
        ("path", pa.string()),        # the key: one row per known location
        ("size", pa.int64()),         # source bytes, as last seen
        ("mtime_ns", pa.int64()),     # source mtime, as last seen
        ("ctime_ns", pa.int64()),     # source ctime, as last seen (null: an index of 0.2)
        ("ino", pa.uint64()),         # source inode (image folder: its frame count)
        ("content", pa.string()),     # head+tail hash of the source (video.file_fingerprint)
        ("full", pa.string()),        # sha256 of every byte (scan --verify full), else null
        ("config_hash", pa.string()),
        ("table_size", pa.int64()),   # stats of scores/<video_id>.parquet when verified
        ("table_mtime_ns", pa.int64()),
        # the exact names where they are not UTF-8 (path and rel_path then hold their
        # display form, cornermine.store.names), else null
        ("path_bytes", pa.binary()),
        ("rel_path_bytes", pa.binary()),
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
        table = read_whole(path)
        # An index of an older version lacks the newer columns: nulls, so that its rows
        # match no current stats and each file is hashed once more.
        rows = pa.Table.from_arrays(
            [table[f.name].cast(f.type) if f.name in table.column_names else pa.nulls(table.num_rows, f.type)
             for f in INDEX_SCHEMA], schema=INDEX_SCHEMA).to_pylist()
    except (OSError, pa.ArrowInvalid, KeyError, pa.ArrowNotImplementedError) as exc:
        log.warning("ignoring unreadable %s (%s); it is rebuilt from the tables", path, exc)
        return {}
    for r in rows:
        r["path"] = stored_name(r["path"], r.pop("path_bytes"))
        r["rel_path"] = stored_name(r["rel_path"], r.pop("rel_path_bytes"))
    return {r["path"]: r for r in rows}


def write_index(out: Path, entries: dict[str, dict]) -> None:
    rows = [{**entries[k], "path": display_name(entries[k]["path"]), "path_bytes": name_bytes(entries[k]["path"]),
             "rel_path": display_name(entries[k]["rel_path"] or ""),
             "rel_path_bytes": name_bytes(entries[k]["rel_path"] or "")} for k in sorted(entries)]
    write_table_atomic(pa.Table.from_pylist(rows, schema=INDEX_SCHEMA), Path(out) / INDEX_FILE)


class Located(Protocol):
    """A video with its id, its path below the scan root and on disk: a scan's
    :class:`cornermine.video.discover.VideoRef`, or a corpus' record of it (path as text)."""

    @property
    def video_id(self) -> str: ...
    @property
    def rel_path(self) -> str: ...
    @property
    def path(self) -> str | Path: ...


def index_entry(ref: Located, fingerprint: dict, config_hash: str, table: Path) -> dict | None:
    """The index row of a path ``ref`` (a :class:`video.VideoRef` with its id)
    whose video's (just verified) table is ``table``; None if it is gone."""
    key = stat_key(table)
    if key is None:
        return None
    return {"video_id": ref.video_id, "rel_path": ref.rel_path, "path": str(ref.path),
            "size": fingerprint["size"], "mtime_ns": fingerprint["mtime_ns"],
            "ctime_ns": fingerprint.get("ctime_ns"), "ino": fingerprint.get("ino"),
            "content": fingerprint["content"], "full": fingerprint.get("full"), "config_hash": config_hash,
            "table_size": key[0], "table_mtime_ns": key[1]}


def tables_digest(tables: list[Path], extra: str = "") -> str:
    """A digest of the names and stats of ``tables``: it changes whenever one is
    added, removed or rewritten, so an unchanged corpus need not be rebuilt."""
    h = hashlib.sha256(extra.encode())
    for p in tables:
        h.update(f"{p.name}:{stat_key(p)}\n".encode())
    return h.hexdigest()[:32]


# --- recheck flags: sources a reader found changed ----------------------------

RECHECK_DIR = ".recheck"  # OUT/.recheck/<hash of path>.json, one per flagged source


def _recheck_file(out: Path, path: str) -> Path:
    return Path(out) / RECHECK_DIR / f"{hashlib.sha256(os.fsencode(path)).hexdigest()[:24]}.json"


def flag_changed(out: Path, path: str, video_id: str, reason: str) -> bool:
    """Record that the source at ``path`` no longer matches its table (an export or a
    report found it changed), so that the next scan hashes it again whatever its stats
    say. Written without the lock (one small file per source, created atomically);
    False, with a warning, when OUT cannot be written (a read-only OUT of a labeller)."""
    from cornermine.store.files import atomic_file

    target = _recheck_file(out, path)
    try:
        with atomic_file(target) as tmp:
            tmp.write_text(json.dumps({"path": path, "video_id": video_id, "reason": reason}) + "\n")
    except (OSError, CornermineError) as exc:
        log.warning("cannot record in %s that %s changed (%s); rescan it with "
                    "`cornermine scan ... --verify full`", Path(out) / RECHECK_DIR, path, exc)
        return False
    return True


def read_rechecks(out: Path) -> dict[str, Path]:
    """source path -> its flag file, for every source flagged by :func:`flag_changed`."""
    folder = Path(out) / RECHECK_DIR
    if not folder.is_dir():
        return {}
    found = {}
    for f in sorted(folder.glob("*.json")):
        if f.name.startswith("."):
            continue  # a flag being written
        try:
            found[json.loads(f.read_text())["path"]] = f
        except (OSError, ValueError, KeyError, TypeError):
            found[f"<unreadable flag {f.name}>"] = f  # matches no path; cleared by the scan
    return found


def clear_rechecks(flags: list[Path]) -> None:
    """Remove flags a scan has acted on, and those a killed reader left half written
    (call under the lock)."""
    from cornermine.store.files import sweep_dead_temporaries

    for f in flags:
        f.unlink(missing_ok=True)
    if flags:
        sweep_dead_temporaries(flags[0].parent, [])
        try:
            flags[0].parent.rmdir()
        except OSError:
            pass
