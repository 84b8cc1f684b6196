"""The output folder: per-video score tables, the corpus table, the errors table.

Layout of OUT::

    scores/<video_id>.parquet          one table per fully scanned video
    scores/.parts/<video_id>/part-*.parquet   progress of a video being scanned
    corpus.parquet                     every frame with normalised eps
    errors.parquet                     videos that failed, with stage and reason
    index.parquet                      cache: source and table stats of done videos
    runs.jsonl                         one line when a run starts, one when it ends
    .lock                              see cornermine.lock

Every file is written to a temporary name and renamed into place, so a
killed process never leaves a half-written table under a final name. A video
table is the commit marker of that video: it exists only once complete.
``index.parquet`` only caches what the tables' footers say, keyed by file
stats, so that an unchanged archive is recognised without opening 10,000
footers or hashing 10,000 videos; a missing or stale entry falls back to the
footer, so losing the index costs time, never results.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import re
import shutil
import socket
import time
from pathlib import Path
from contextlib import contextmanager
from typing import Iterable, Iterator

import pyarrow as pa
import pyarrow.parquet as pq

from .errors import StoreError, disk_full_error, is_disk_full
from .lock import pid_alive
from .video import TOOL_MARKER

log = logging.getLogger(__name__)

META_KEY = b"cornermine"
SCORES_DIR = "scores"
PARTS_DIR = ".parts"
CORPUS_FILE = "corpus.parquet"
ERRORS_FILE = "errors.parquet"
INDEX_FILE = "index.parquet"
RUNS_FILE = "runs.jsonl"

FLOAT_SCORE_COLUMNS = (
    "eps_prime", "mse", "mse_blur", "psnr", "rel_frac",
    "sse_rel", "sse_rel_blur", "eps_prime_noblur", "eps_prime_exposure",
    "eps_prime_soft", "eps_prime_consistent", "eps_prime_ignore", "eps_prime_auto_ignore",
    "eps_prime_combined", "ignore_frac", "eps_prime_splat",
)
# Ablation columns added after cornermine 0.1. A table written without them stays
# valid: readers (read_video_table) give them nulls until the video is rescanned.
LATER_COLUMNS = ("eps_prime_exposure", "eps_prime_soft", "eps_prime_consistent",
                 "eps_prime_ignore", "eps_prime_auto_ignore", "eps_prime_combined", "ignore_frac",
                 "eps_prime_splat")

VIDEO_SCHEMA = pa.schema(
    [
        ("video_id", pa.string()),
        ("path", pa.string()),
        ("frame", pa.int64()),
        ("time_s", pa.float64()),
        *[(c, pa.float64()) for c in FLOAT_SCORE_COLUMNS],
        ("patch_eps_prime", pa.list_(pa.float32())),
        # True: the segmenter ran on this frame; False: its class map was carried from the
        # previous frame by optical flow (--seg-every); null: not scored, or no segmenter.
        ("seg_keyframe", pa.bool_()),
    ]
)

ERRORS_SCHEMA = pa.schema(
    [
        ("video_id", pa.string()),
        ("path", pa.string()),
        ("stage", pa.string()),
        ("reason", pa.string()),
        ("fingerprint", pa.string()),
        ("config_hash", pa.string()),
        ("time", pa.timestamp("s", tz="UTC")),
    ]
)


def scores_dir(out: Path) -> Path:
    return Path(out) / SCORES_DIR


def video_table_path(out: Path, video_id: str) -> Path:
    return scores_dir(out) / f"{video_id}.parquet"


def parts_dir(out: Path, video_id: str) -> Path:
    return scores_dir(out) / PARTS_DIR / video_id


def with_meta(schema: pa.Schema, meta: dict) -> pa.Schema:
    return schema.with_metadata({META_KEY: json.dumps(meta, sort_keys=True, default=str).encode()})


def read_meta(path: Path) -> dict:
    """The cornermine metadata of a Parquet file (reads only the footer)."""
    return _read_footer(path)[0]


def _read_footer(path: Path) -> tuple[dict, pa.Schema]:
    """(cornermine metadata, schema without metadata) from one read of the footer."""
    try:
        schema = pq.read_schema(path)
    except (OSError, pa.ArrowInvalid) as exc:
        raise StoreError(f"{path} is not a readable Parquet table: {exc}") from None
    md = schema.metadata or {}
    if META_KEY not in md:
        raise StoreError(f"{path} has no cornermine metadata")
    return json.loads(md[META_KEY]), schema.remove_metadata()


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def temporary_path(path: Path) -> Path:
    """The temporary sibling that ``path`` is written to before :func:`commit_file`.

    It keeps the extension (encoders pick formats by it) and matches ``.*.tmp-*``,
    which :func:`sweep_temporaries` removes after a kill.
    """
    path = Path(path)
    return path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix}")


def commit_file(tmp: Path, path: Path) -> None:
    """fsync ``tmp``, rename it to ``path`` and fsync the folder: after a crash the
    file is either the old one or the complete new one."""
    with open(tmp, "rb+") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    _fsync_dir(Path(path).parent)


@contextmanager
def atomic_file(path: Path) -> Iterator[Path]:
    """Write ``path`` all or nothing: yields a temporary sibling to write to.

    The temporary name keeps the extension (encoders pick formats by it) and
    matches ``.*.tmp-*``, which :func:`sweep_temporaries` removes after a kill.
    On success the file is fsynced and renamed into place; on any error it is
    deleted, and a full disk becomes a DiskFullError.
    """
    path = Path(path)
    tmp = temporary_path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        yield tmp
        commit_file(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        if is_disk_full(exc):
            raise disk_full_error(path) from None
        raise
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_table_atomic(table: pa.Table, path: Path) -> None:
    """Write ``table`` to ``path`` via a temporary file and a rename."""
    write_batches_atomic(table.schema, iter(table.to_batches()), path)


def write_batches_atomic(schema: pa.Schema, batches: Iterable[pa.RecordBatch | pa.Table],
                         path: Path) -> int:
    """Stream batches into ``path`` atomically; returns the number of rows."""
    rows = 0
    with atomic_file(path) as tmp, pq.ParquetWriter(tmp, schema, compression="zstd") as writer:
        for b in batches:
            t = b if isinstance(b, pa.Table) else pa.Table.from_batches([b], schema=schema)
            writer.write_table(t.cast(schema) if t.schema != schema else t)
            rows += t.num_rows
    return rows


# --- parts: progress of one video, committed chunk group by chunk group -----

def part_files(out: Path, video_id: str) -> list[Path]:
    d = parts_dir(out, video_id)
    if not d.is_dir():
        return []
    return sorted(p for p in d.glob("part-*.parquet"))


def write_part(out: Path, video_id: str, index: int, table: pa.Table, meta: dict) -> Path:
    """Commit one group of scored frames of a video being scanned."""
    path = parts_dir(out, video_id) / f"part-{index:06d}.parquet"
    write_table_atomic(table.replace_schema_metadata(with_meta(table.schema, meta).metadata), path)
    return path


def drop_parts(out: Path, video_id: str) -> None:
    d = parts_dir(out, video_id)
    shutil.rmtree(d, ignore_errors=True)
    try:
        d.parent.rmdir()  # only succeeds once no other video is in progress
    except OSError:
        pass


def finalize_video(out: Path, video_id: str, meta: dict) -> Path:
    """Concatenate a video's parts into ``scores/<video_id>.parquet`` (streaming)."""
    parts = part_files(out, video_id)
    schema = with_meta(VIDEO_SCHEMA, meta)

    def batches() -> Iterator[pa.Table]:
        for p in parts:
            yield read_video_table(p)

    path = video_table_path(out, video_id)
    write_batches_atomic(schema, batches(), path)
    drop_parts(out, video_id)
    return path


_REQUIRED_META = ("video_id", "path", "rel_path", "kind", "fingerprint", "config_hash", "source",
                  "patch_grid", "config")


def known_schema(schema: pa.Schema) -> bool:
    """Whether ``schema`` is VIDEO_SCHEMA, possibly without some LATER_COLUMNS."""
    lacking = [n for n in LATER_COLUMNS if n not in schema.names]
    expected = VIDEO_SCHEMA
    for name in lacking:
        expected = expected.remove(expected.get_field_index(name))
    return schema.remove_metadata().equals(expected)


def conform(table: pa.Table) -> pa.Table:
    """A video table (or part of one) with VIDEO_SCHEMA's columns, in its order:
    LATER_COLUMNS that an older version did not write become nulls."""
    cols = [table.column(f.name) if f.name in table.column_names
            else pa.nulls(table.num_rows, f.type) for f in VIDEO_SCHEMA]
    return pa.Table.from_arrays(cols, schema=VIDEO_SCHEMA)


def read_video_table(path: Path) -> pa.Table:
    """A whole video table (or part) conformed to VIDEO_SCHEMA (see :func:`conform`)."""
    return conform(pq.read_table(path))


def check_video_table(path: Path) -> dict:
    """The footer metadata of ``scores/<id>.parquet``, checked.

    StoreError naming the file and what to do when it is not a cornermine
    video table, has other columns, or lacks metadata. Such a file is never
    deleted: it may be somebody's data.
    """
    def foreign(why: str) -> StoreError:
        return StoreError(f"{path} is not a cornermine video table ({why}); move it out of "
                          f"{path.parent} (cornermine never deletes files it did not write)")

    try:
        meta, schema = _read_footer(path)
    except StoreError as exc:
        raise foreign(str(exc).removeprefix(f"{path} ")) from None
    if not known_schema(schema):
        raise foreign("its columns differ from cornermine's")
    missing = [k for k in _REQUIRED_META if k not in meta]
    if missing:
        raise foreign(f"its metadata lacks {', '.join(missing)}")
    return meta


def rewrite_table(src: Path, dest: Path, **meta_updates) -> Path:
    """Write video table ``src`` to ``dest`` (atomically, one row group at a
    time) with footer fields replaced by ``meta_updates``; the ``video_id`` and
    ``path`` columns follow the footer. Used when a video moves or is renamed;
    no model work. ``src`` may equal ``dest``."""
    meta = {**read_meta(src), **meta_updates}
    source = pq.ParquetFile(src)
    constant = {c: meta[c] for c in ("video_id", "path")}

    def batches() -> Iterator[pa.Table]:
        for i in range(source.num_row_groups):
            t = conform(source.read_row_group(i))
            for name, value in constant.items():
                t = t.set_column(VIDEO_SCHEMA.get_field_index(name), name,
                                 pa.array([value] * t.num_rows, pa.string()))
            yield t

    write_batches_atomic(with_meta(VIDEO_SCHEMA, meta), batches(), dest)
    return dest


def mark_tool_folder(folder: Path, kind: str) -> None:
    """Leave :data:`video.TOOL_MARKER` in an OUT or export DEST, so that a scan
    whose root contains it never reads cornermine's own output as videos."""
    marker = Path(folder) / TOOL_MARKER
    if not marker.exists():
        with atomic_file(marker) as tmp:
            tmp.write_text(json.dumps({"written_by": "cornermine", "kind": kind}) + "\n")


def video_tables(out: Path) -> list[Path]:
    """Completed per-video tables, sorted by name."""
    d = scores_dir(out)
    if not d.is_dir():
        return []
    return sorted(p for p in d.glob("*.parquet") if not p.name.startswith("."))


# --- errors -----------------------------------------------------------------

def read_errors(out: Path) -> pa.Table:
    """The errors table; an unreadable one is reported and treated as empty."""
    path = Path(out) / ERRORS_FILE
    if not path.exists():
        return ERRORS_SCHEMA.empty_table()
    try:
        return pq.read_table(path, schema=ERRORS_SCHEMA)
    except (OSError, pa.ArrowInvalid) as exc:
        log.warning("ignoring unreadable %s (%s); failed videos will be retried", path, exc)
        return ERRORS_SCHEMA.empty_table()


def write_errors(out: Path, rows: list[dict]) -> None:
    """Replace ``errors.parquet`` with ``rows`` (dicts with ERRORS_SCHEMA keys)."""
    now = int(time.time())
    for r in rows:
        r.setdefault("time", now)
    table = pa.Table.from_pylist(rows, schema=ERRORS_SCHEMA)
    write_table_atomic(table, Path(out) / ERRORS_FILE)


# --- crash leftovers ----------------------------------------------------------

def sweep_temporaries(out: Path) -> int:
    """Delete ``.*.tmp-*`` files left by killed writers; call only under the lock."""
    out = Path(out)
    n = 0
    dirs = [out, scores_dir(out)]
    pdir = scores_dir(out) / PARTS_DIR
    if pdir.is_dir():
        dirs += [d for d in pdir.iterdir() if d.is_dir()]
    for d in dirs:
        if not d.is_dir():
            continue
        for p in d.glob(".*.tmp-*"):
            p.unlink(missing_ok=True)
            n += 1
    if n:
        log.info("removed %d temporary file(s) left by an interrupted run", n)
    return n


def sweep_dead_temporaries(root: Path, trees: list[Path]) -> int:
    """Delete ``.*.tmp-<pid>*`` files in ``root`` and below ``trees`` whose
    writer process is gone (a killed export); a live writer's are kept, so two
    exports into one DEST never delete each other's work."""
    n = 0
    candidates = list(Path(root).glob(".*.tmp-*"))
    for t in trees:
        if t.is_dir() and not t.is_symlink():
            candidates += t.rglob(".*.tmp-*")
    for p in candidates:
        m = re.search(r"\.tmp-(\d+)", p.name)
        if m and not pid_alive(int(m.group(1))) and p.is_file() and not p.is_symlink():
            p.unlink(missing_ok=True)
            n += 1
    if n:
        log.info("removed %d temporary file(s) left by an interrupted export in %s", n, root)
    return n


def videos_in_progress(out: Path) -> set[str]:
    """video_ids with a parts folder (one listdir, however large the archive)."""
    pdir = scores_dir(out) / PARTS_DIR
    return {d.name for d in pdir.iterdir() if d.is_dir()} if pdir.is_dir() else set()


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


# --- runs.jsonl: one line per run start and end ------------------------------

RUNS_KEEP = 1000  # lines kept when the log is compacted


def append_run(out: Path, record: dict) -> None:
    """Append one JSON line; a line torn by a kill is skipped by :func:`read_runs`."""
    path = Path(out) / RUNS_FILE
    record = {"time": time.time(), "host": socket.gethostname(), "pid": os.getpid(), **record}
    line = json.dumps(record, sort_keys=True, default=str) + "\n"
    try:
        if path.exists() and path.stat().st_size > 4 << 20:
            lines = path.read_text().splitlines(keepends=True)[-RUNS_KEEP:]
            with atomic_file(path) as tmp:
                tmp.write_text("".join(lines))
        with open(path, "a") as fh:
            fh.write(line)
    except OSError as exc:
        if is_disk_full(exc):
            raise disk_full_error(path) from None
        raise


def read_runs(out: Path) -> list[dict]:
    path = Path(out) / RUNS_FILE
    if not path.exists():
        return []
    runs = []
    for line in path.read_text(errors="replace").splitlines():
        try:
            runs.append(json.loads(line))
        except ValueError:
            continue
    return runs
