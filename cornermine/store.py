"""The output folder: per-video score tables, the corpus table, the errors table.

Layout of OUT::

    scores/<video_id>.parquet          one table per fully scanned video
    scores/.parts/<video_id>/part-*.parquet   progress of a video being scanned
    corpus.parquet                     every frame with normalised eps
    errors.parquet                     videos that failed, with stage and reason

Every file is written to a temporary name and renamed into place, so a
killed process never leaves a half-written table under a final name. A video
table is the commit marker of that video: it exists only once complete.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path
from typing import Iterable, Iterator

import pyarrow as pa
import pyarrow.parquet as pq

from .errors import DiskFullError, StoreError

META_KEY = b"cornermine"
SCORES_DIR = "scores"
PARTS_DIR = ".parts"
CORPUS_FILE = "corpus.parquet"
ERRORS_FILE = "errors.parquet"

FLOAT_SCORE_COLUMNS = (
    "eps_prime", "mse", "mse_blur", "psnr", "rel_frac",
    "sse_rel", "sse_rel_blur", "eps_prime_noblur",
)

VIDEO_SCHEMA = pa.schema(
    [
        ("video_id", pa.string()),
        ("path", pa.string()),
        ("frame", pa.int64()),
        ("time_s", pa.float64()),
        *[(c, pa.float64()) for c in FLOAT_SCORE_COLUMNS],
        ("patch_eps_prime", pa.list_(pa.float32())),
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
    try:
        md = pq.read_schema(path).metadata or {}
    except (OSError, pa.ArrowInvalid) as exc:
        raise StoreError(f"{path} is not a readable Parquet table: {exc}") from None
    if META_KEY not in md:
        raise StoreError(f"{path} has no cornermine metadata")
    return json.loads(md[META_KEY])


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _tmp_name(path: Path) -> Path:
    return path.with_name(f".{path.name}.tmp-{os.getpid()}")


def _disk_full(exc: OSError) -> bool:
    import errno

    return exc.errno in (errno.ENOSPC, errno.EDQUOT)


def write_table_atomic(table: pa.Table, path: Path) -> None:
    """Write ``table`` to ``path`` via a temporary file and a rename."""
    write_batches_atomic(table.schema, iter(table.to_batches()), path)


def write_batches_atomic(schema: pa.Schema, batches: Iterable[pa.RecordBatch | pa.Table],
                         path: Path) -> int:
    """Stream batches into ``path`` atomically; returns the number of rows."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _tmp_name(path)
    rows = 0
    try:
        with pq.ParquetWriter(tmp, schema, compression="zstd") as writer:
            for b in batches:
                t = b if isinstance(b, pa.Table) else pa.Table.from_batches([b], schema=schema)
                writer.write_table(t.cast(schema) if t.schema != schema else t)
                rows += t.num_rows
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
        _fsync_dir(path.parent)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        if _disk_full(exc):
            raise DiskFullError(f"no space left on device while writing {path}; "
                                "earlier results are intact") from None
        raise
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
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
            yield pq.read_table(p, schema=VIDEO_SCHEMA)

    path = video_table_path(out, video_id)
    write_batches_atomic(schema, batches(), path)
    drop_parts(out, video_id)
    return path


def video_tables(out: Path) -> list[Path]:
    """Completed per-video tables, sorted by name."""
    d = scores_dir(out)
    if not d.is_dir():
        return []
    return sorted(p for p in d.glob("*.parquet") if not p.name.startswith("."))


# --- errors -----------------------------------------------------------------

def read_errors(out: Path) -> pa.Table:
    path = Path(out) / ERRORS_FILE
    if not path.exists():
        return ERRORS_SCHEMA.empty_table()
    return pq.read_table(path, schema=ERRORS_SCHEMA)


def write_errors(out: Path, rows: list[dict]) -> None:
    """Replace ``errors.parquet`` with ``rows`` (dicts with ERRORS_SCHEMA keys)."""
    now = int(time.time())
    for r in rows:
        r.setdefault("time", now)
    table = pa.Table.from_pylist(rows, schema=ERRORS_SCHEMA)
    write_table_atomic(table, Path(out) / ERRORS_FILE)
