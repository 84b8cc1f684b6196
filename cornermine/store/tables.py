"""The Parquet tables of OUT: per-video score tables (and their parts while a video is
being scanned) and ``errors.parquet``.

A video table is the commit marker of that video: it exists only once complete. Its
footer carries the metadata (``META_KEY``): source facts, configuration and its hash.
"""

from __future__ import annotations

import json
import logging
import shutil
import time
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from cornermine.errors import StoreError, first_line, is_disk_full
from cornermine.store.files import atomic_file
from cornermine.store.layout import (
    ERRORS_FILE,
    PARTS_DIR,
    parts_dir,
    scores_dir,
    video_table_path,
)
from cornermine.store.names import display_name, name_bytes, stored_name

log = logging.getLogger(__name__)

META_KEY = b"cornermine"

FLOAT_SCORE_COLUMNS = (
    "eps_prime", "mse", "mse_blur", "psnr", "rel_frac",
    "sse_rel", "sse_rel_blur", "eps_prime_noblur", "eps_prime_exposure",
    "eps_prime_soft", "eps_prime_consistent", "eps_prime_ignore", "eps_prime_auto_ignore",
    "eps_prime_combined", "ignore_frac", "eps_prime_splat",
    "sem_js", "obj_max", "obj_sum", "ego_motion", "ego_shock", "feat_err", "eps_fused",
)
# Ablation columns added after cornermine 0.1. A table written without them stays
# valid: readers (read_video_table) give them nulls until the video is rescanned.
LATER_COLUMNS = ("eps_prime_exposure", "eps_prime_soft", "eps_prime_consistent",
                 "eps_prime_ignore", "eps_prime_auto_ignore", "eps_prime_combined", "ignore_frac",
                 "eps_prime_splat", "sem_js", "obj_max", "obj_sum", "ego_motion", "ego_shock",
                 "feat_err", "eps_fused", "objects")
# Columns computed from a whole video's other columns when its parts are joined
# (:func:`finalize_video`): the parts hold them as nulls.
WHOLE_VIDEO_COLUMNS = ("eps_fused",)
# One frame's objects (docs/schema.md), box as fractions of the frame's width and height.
# Version 1: the top flow-tracked objects (cornermine.cues), score as obj_max, event as
# cues.objects.TrackedObject.event. Version 2 (footer key ``objects_version``) adds the
# detector's tracks: entries with ``track`` set, ``label`` one of DETECTOR_LABELS and
# ``confidence`` the detector's (null where the tracker carried the box); flow-cue entries
# keep the three null. A table without the key reads as version 1 (see :func:`conform`).
OBJECT_FIELDS = ("x0", "y0", "x1", "y1", "score", "event", "label", "confidence", "track")
OBJECT_TYPE_V1 = pa.struct([("x0", pa.float32()), ("y0", pa.float32()), ("x1", pa.float32()),
                            ("y1", pa.float32()), ("score", pa.float32()), ("event", pa.string())])
OBJECT_TYPE = pa.struct([*OBJECT_TYPE_V1, ("label", pa.string()), ("confidence", pa.float32()),
                         ("track", pa.int32())])
# The footer key (video tables and parts) of the objects struct's version; absent: 1.
OBJECTS_VERSION_KEY = "objects_version"
OBJECTS_VERSION = 2
DETECTOR_LABELS = ("person", "bicycle", "car", "motorcycle", "bus", "truck", "train")


class FrameObject(NamedTuple):
    """One entry of a frame's ``objects``: the box (x0, y0, x1, y1) as fractions of the
    frame's width and height, ``score`` its unpredictability and ``event`` its state; for a
    detector track (``track`` set) also its class ``label`` and the detector's
    ``confidence`` (0-1, None where the tracker carried the box). A version-1 entry, and
    every flow-cue entry, has the three None."""

    x0: float
    y0: float
    x1: float
    y1: float
    score: float
    event: str
    label: str | None = None
    confidence: float | None = None
    track: int | None = None

    @classmethod
    def of(cls, entry: dict) -> FrameObject:
        """From a stored struct as a dict, of either version (absent fields: None)."""
        return cls(entry["x0"], entry["y0"], entry["x1"], entry["y1"], entry["score"], entry["event"],
                   entry.get("label"), entry.get("confidence"), entry.get("track"))

VIDEO_SCHEMA = pa.schema(
    [
        ("video_id", pa.string()),
        ("path", pa.string()),  # display form; the footer holds the exact name (store.names)
        ("frame", pa.int64()),
        ("time_s", pa.float64()),
        *[(c, pa.float64()) for c in FLOAT_SCORE_COLUMNS],
        ("patch_eps_prime", pa.list_(pa.float32())),
        # True: the segmenter ran on this frame; False: its class map was carried from the
        # previous frame by optical flow (--seg-every); null: not scored, or no segmenter.
        ("seg_keyframe", pa.bool_()),
        # the frame's top tracked objects, highest score first (empty: none; null: not scored)
        ("objects", pa.list_(OBJECT_TYPE)),
    ]
)

ERRORS_SCHEMA = pa.schema(
    [
        ("video_id", pa.string()),
        ("path", pa.string()),        # display form (cornermine.store.names)
        ("stage", pa.string()),
        ("reason", pa.string()),
        ("fingerprint", pa.string()),
        ("config_hash", pa.string()),
        ("time", pa.timestamp("s", tz="UTC")),
        ("path_bytes", pa.binary()),  # the exact name where it is not UTF-8, else null
    ]
)


TABLE_HINT = ("it is cornermine's own and cannot be repaired: delete it and run the same scan "
              "again, which rescans its video")


@contextmanager
def reading(path: Path, hint: str = TABLE_HINT) -> Iterator[None]:
    """Turn a failed read of the Parquet file ``path`` (damaged inside, truncated) into a
    one-line StoreError that names the file and what to do (``hint``)."""
    try:
        yield
    except (OSError, pa.ArrowException) as exc:
        if isinstance(exc, OSError) and is_disk_full(exc):
            raise
        raise StoreError(f"{path} is damaged and cannot be read ({first_line(exc)}); {hint}") from None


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


def read_part_columns(out: Path, video_id: str, columns: list[str]) -> dict:
    """name -> (N,) float64 of the committed parts of a video being scanned, in frame order
    (nulls as NaN): what :data:`WHOLE_VIDEO_COLUMNS` are computed from."""
    tables = []
    for p in part_files(out, video_id):
        with reading(p):
            tables.append(conform(pq.read_table(p)).select(columns))
    t = pa.concat_tables(tables) if tables else VIDEO_SCHEMA.empty_table().select(columns)
    return {c: t[c].to_numpy(zero_copy_only=False).astype("float64") for c in columns}


def finalize_video(out: Path, video_id: str, meta: dict, whole: dict | None = None) -> Path:
    """Concatenate a video's parts into ``scores/<video_id>.parquet`` (streaming).

    whole: name -> (N,) values of :data:`WHOLE_VIDEO_COLUMNS` for all the video's rows in
    order (NaN: null), which replace the parts' nulls."""
    parts = part_files(out, video_id)
    schema = with_meta(VIDEO_SCHEMA, meta)

    def batches() -> Iterator[pa.Table]:
        row = 0
        for p in parts:
            t = read_video_table(p)
            for name, values in (whole or {}).items():
                v = values[row:row + t.num_rows]
                i = VIDEO_SCHEMA.get_field_index(name)
                t = t.set_column(i, name, pa.array(v, pa.float64(), mask=np.isnan(v)))
            row += t.num_rows
            yield t

    path = video_table_path(out, video_id)
    write_batches_atomic(schema, batches(), path)
    drop_parts(out, video_id)
    return path


_REQUIRED_META = ("video_id", "path", "rel_path", "kind", "fingerprint", "config_hash", "source",
                  "patch_grid", "config")


def known_schema(schema: pa.Schema) -> bool:
    """Whether ``schema`` is VIDEO_SCHEMA, possibly without some LATER_COLUMNS, with
    ``objects`` of either version."""
    lacking = [n for n in LATER_COLUMNS if n not in schema.names]
    expected = VIDEO_SCHEMA
    for name in lacking:
        expected = expected.remove(expected.get_field_index(name))
    if "objects" in schema.names and schema.field("objects").type == pa.list_(OBJECT_TYPE_V1):
        i = expected.get_field_index("objects")
        expected = expected.set(i, expected.field(i).with_type(pa.list_(OBJECT_TYPE_V1)))
    return schema.remove_metadata().equals(expected)


def objects_version(meta: dict) -> int:
    """The version of the ``objects`` column a table's footer metadata records (1: none)."""
    return int(meta.get(OBJECTS_VERSION_KEY) or 1)


def objects_v2(column: pa.ChunkedArray) -> pa.ChunkedArray:
    """An ``objects`` column of version 1 (OBJECT_TYPE_V1) as version 2: label, confidence and
    track null in every entry; the lists, their nulls and the other fields unchanged."""
    chunks = []
    for arr in column.chunks:
        arr = pa.concat_arrays([arr])  # a slice copied to offset 0, so offsets and values agree
        values = arr.values
        n = len(values)
        fields = [values.field(f.name) for f in OBJECT_TYPE_V1]
        fields += [pa.nulls(n, OBJECT_TYPE.field(k).type) for k in ("label", "confidence", "track")]
        structs = pa.StructArray.from_arrays(fields, fields=list(OBJECT_TYPE),
                                             mask=values.is_null() if values.null_count else None)
        chunks.append(pa.ListArray.from_arrays(arr.offsets, structs, type=pa.list_(OBJECT_TYPE),
                                               mask=arr.is_null() if arr.null_count else None))
    return pa.chunked_array(chunks, pa.list_(OBJECT_TYPE))


def conform(table: pa.Table) -> pa.Table:
    """A video table (or part of one) with VIDEO_SCHEMA's columns, in its order:
    LATER_COLUMNS that an older version did not write become nulls, objects of version 1
    read as version 2 (:func:`objects_v2`), and so do the detector fields of ``objects`` in a
    table whose footer records no objects_version 2."""
    meta = table.schema.metadata or {}
    version = objects_version(json.loads(meta[META_KEY])) if META_KEY in meta else 1
    cols = [table.column(f.name) if f.name in table.column_names
            else pa.nulls(table.num_rows, f.type) for f in VIDEO_SCHEMA]
    i = VIDEO_SCHEMA.get_field_index("objects")
    if cols[i].type == pa.list_(OBJECT_TYPE_V1):
        cols[i] = objects_v2(cols[i])
    elif version < OBJECTS_VERSION:  # the version-1 fields kept, the detector's null
        cols[i] = objects_v2(cols[i].cast(pa.list_(OBJECT_TYPE_V1)))
    return pa.Table.from_arrays(cols, schema=VIDEO_SCHEMA)


def read_video_table(path: Path) -> pa.Table:
    """A whole video table (or part) conformed to VIDEO_SCHEMA (see :func:`conform`)."""
    with reading(path):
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


def rewrite_table(src: Path, dest: Path, **meta_updates: Any) -> Path:
    """Write video table ``src`` to ``dest`` (atomically, one row group at a
    time) with footer fields replaced by ``meta_updates``; the ``video_id`` and
    ``path`` columns follow the footer. Used when a video moves or is renamed;
    no model work. ``src`` may equal ``dest``."""
    meta = {**read_meta(src), **meta_updates}
    with reading(src):
        source = pq.ParquetFile(src)
    constant = {"video_id": meta["video_id"], "path": display_name(meta["path"])}
    # Columns an older version did not write become nulls; the footer says so, so that
    # a corpus built from them warns instead of taking them for "not computed".
    absent = set(meta.get("absent_columns") or ()) | {c for c in LATER_COLUMNS if c not in source.schema_arrow.names}
    if absent:
        meta["absent_columns"] = sorted(absent)

    def batches() -> Iterator[pa.Table]:
        for i in range(source.num_row_groups):
            with reading(src):
                t = conform(source.read_row_group(i))
            for name, value in constant.items():
                t = t.set_column(VIDEO_SCHEMA.get_field_index(name), name,
                                 pa.array([value] * t.num_rows, pa.string()))
            yield t

    write_batches_atomic(with_meta(VIDEO_SCHEMA, meta), batches(), dest)
    return dest


def video_tables(out: Path) -> list[Path]:
    """Completed per-video tables, sorted by name."""
    d = scores_dir(out)
    if not d.is_dir():
        return []
    return sorted(p for p in d.glob("*.parquet") if not p.name.startswith("."))


# --- errors -----------------------------------------------------------------

def read_whole(path: Path) -> pa.Table:
    """One Parquet file, whole. Not ``pq.read_table``: its dataset layer imports pandas, and
    ``cornermine status`` reads OUT's small tables without pandas."""
    with pq.ParquetFile(path) as f:
        return f.read()


def empty_table(schema: pa.Schema) -> pa.Table:
    """A table of no rows (``Schema.empty_table`` imports pandas)."""
    return pa.Table.from_batches([], schema=schema)


def read_errors(out: Path) -> pa.Table:
    """The errors table; an unreadable one is reported and treated as empty."""
    path = Path(out) / ERRORS_FILE
    if not path.exists():
        return empty_table(ERRORS_SCHEMA)
    try:
        table = read_whole(path)
        if not table.schema.equals(ERRORS_SCHEMA):
            # another column set (an older table, without path_bytes: its names were text)
            table = pa.Table.from_arrays(
                [table[f.name].cast(f.type) if f.name in table.column_names else pa.nulls(table.num_rows, f.type)
                 for f in ERRORS_SCHEMA], schema=ERRORS_SCHEMA)
        return table
    except (OSError, pa.ArrowInvalid, pa.ArrowNotImplementedError, KeyError) as exc:
        log.warning("ignoring unreadable %s (%s); failed videos will be retried", path, exc)
        return empty_table(ERRORS_SCHEMA)


def read_error_rows(out: Path) -> list[dict]:
    """The rows of the errors table, each ``path`` the exact name (see :mod:`store.names`)."""
    rows = read_errors(out).to_pylist()
    for r in rows:
        r["path"] = stored_name(r["path"], r.pop("path_bytes"))
    return rows


def write_errors(out: Path, rows: list[dict]) -> None:
    """Replace ``errors.parquet`` with ``rows`` (dicts with ERRORS_SCHEMA keys)."""
    now = int(time.time())
    stored = []
    for r in rows:
        r.setdefault("time", now)
        stored.append({**r, "path": display_name(r["path"]), "path_bytes": name_bytes(r["path"]),
                       "reason": None if r.get("reason") is None else display_name(r["reason"])})
    table = pa.Table.from_pylist(stored, schema=ERRORS_SCHEMA)
    write_table_atomic(table, Path(out) / ERRORS_FILE)


def videos_in_progress(out: Path) -> set[str]:
    """video_ids with a parts folder (one listdir, however large the archive)."""
    pdir = scores_dir(out) / PARTS_DIR
    return {d.name for d in pdir.iterdir() if d.is_dir()} if pdir.is_dir() else set()
