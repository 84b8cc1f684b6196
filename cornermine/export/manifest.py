"""The export manifest: ``DEST/manifest.parquet`` and its CSV copy, one row per event.

Paths are relative to DEST with ``/`` separators. In the CSV, ``frame_paths``
is joined with ``;``. A source name that is not UTF-8 is stored in ``path`` and
``rel_path`` in its display form, with its exact bytes in ``path_bytes`` and
``rel_path_bytes`` (null otherwise; :mod:`cornermine.store.names`); the CSV has the
display forms only. :func:`read_manifest` gives the exact names back. The Parquet
footer (key ``b"cornermine"``) holds the export settings, ``view_files`` (the files of
the labelling-tool views, relative to DEST) and ``pending_delete``: files of an
earlier export that this one no longer lists; they are removed right after the manifest is written, and
again by the next export should that removal have been interrupted.
"""

from __future__ import annotations

import logging
from pathlib import Path, PurePosixPath

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from cornermine.errors import StoreError
from cornermine.store.files import atomic_file
from cornermine.store.names import display_name, name_bytes, stored_name
from cornermine.store.tables import META_KEY, read_meta, with_meta, write_table_atomic

log = logging.getLogger(__name__)

MANIFEST = "manifest.parquet"
MANIFEST_CSV = "manifest.csv"

_i32, _i64, _f64, _str = pa.int32(), pa.int64(), pa.float64(), pa.string()
MANIFEST_SCHEMA = pa.schema([
    ("rank", _i32), ("video_id", _str), ("path", _str), ("rel_path", _str), ("kind", _str),
    ("start_frame", _i64), ("end_frame", _i64), ("peak_frame", _i64),
    ("start_s", _f64), ("end_s", _f64), ("peak_s", _f64),
    ("eps_peak", _f64), ("eps_mean", _f64), ("n_frames", _i64), ("score", _str),
    ("patch_row", _i32), ("patch_col", _i32),
    ("box_x0", _i32), ("box_y0", _i32), ("box_x1", _i32), ("box_y1", _i32),
    ("fps", _f64), ("source_width", _i32), ("source_height", _i32),
    ("clip_path", _str), ("clip_start_frame", _i64), ("clip_end_frame", _i64),
    ("clip_frames", _i64), ("clip_codec", _str),
    ("overlay_path", _str), ("overlay_peak_path", _str),
    ("peak_frame_path", _str), ("frame_paths", pa.list_(_str)),
    ("sample_weight", _f64), ("name", _str), ("key", _str),
    ("path_bytes", pa.binary()), ("rel_path_bytes", pa.binary()),
])
NAME_COLUMNS = ("path", "rel_path")  # source names, each with its *_bytes column


def write_manifest(dest: Path, rows: list[dict], meta: dict, pending: list[str]) -> None:
    """Write both manifest files atomically (Parquet first, then the CSV copy)."""
    dest = Path(dest)
    cols = {f.name: [r.get(f.name) for r in rows] for f in MANIFEST_SCHEMA}
    for c in NAME_COLUMNS:
        cols[f"{c}_bytes"] = [None if v is None else name_bytes(v) for v in cols[c]]
        cols[c] = [None if v is None else display_name(v) for v in cols[c]]
    table = pa.Table.from_pydict(cols, schema=MANIFEST_SCHEMA)
    meta = dict(meta, pending_delete=sorted(set(pending)), n_events=len(rows))
    write_table_atomic(table.replace_schema_metadata(with_meta(table.schema, meta).metadata),
                       dest / MANIFEST)
    df = table.drop_columns([f"{c}_bytes" for c in NAME_COLUMNS]).to_pandas()
    df["frame_paths"] = [";".join(p) if p is not None else "" for p in df["frame_paths"]]
    with atomic_file(dest / MANIFEST_CSV) as tmp:
        df.to_csv(tmp, index=False, lineterminator="\n")


def read_manifest(dest: str | Path, *, missing_ok: bool = False, as_frame: bool = False,
                  with_pending: bool = False):
    """The manifest of an export in DEST.

    Returns a DataFrame (``as_frame``) or a list of row dicts; with
    ``with_pending`` a tuple (rows, pending_delete paths). A missing manifest
    is an empty one when ``missing_ok``; anything unreadable is a StoreError.
    """
    path = Path(dest) / MANIFEST
    if not path.exists():
        if not missing_ok:
            raise StoreError(f"{path} does not exist; run `cornermine export` first")
        table, pending = MANIFEST_SCHEMA.empty_table(), []
    else:
        try:
            meta = read_meta(path)
            table = pq.read_table(path)
        except (StoreError, OSError, pa.ArrowInvalid) as exc:
            raise StoreError(f"{path} is not a cornermine export manifest ({exc}); "
                             "use an empty --dest folder") from None
        pending = list(meta.get("pending_delete", []))
        check_manifest_paths(path, table.to_pylist(), pending)
    rows = _exact_names(table, as_frame)
    return (rows, pending) if with_pending else rows


def _exact_names(table: pa.Table, as_frame: bool):
    """The manifest's rows (a DataFrame with ``as_frame``) with the name columns holding the
    exact source names and without the ``*_bytes`` columns (an older manifest has none).
    An Arrow table cannot hold a name that is not UTF-8; Python's objects can."""
    exact = {}
    for c in NAME_COLUMNS:
        raw = f"{c}_bytes"
        if raw in table.column_names:
            exact[c] = [stored_name(t, b) for t, b in zip(table[c].to_pylist(), table[raw].to_pylist())]
            table = table.drop_columns([raw])
    if as_frame:
        df = table.to_pandas()
        for c, names in exact.items():
            df[c] = pd.Series(names, index=df.index, dtype=object)
        return df
    rows = table.to_pylist()
    for c, names in exact.items():
        for r, n in zip(rows, names):
            r[c] = n
    return rows


PATH_COLUMNS = ("clip_path", "overlay_path", "overlay_peak_path", "peak_frame_path")


def check_manifest_paths(manifest: Path, rows: list[dict], pending: list[str]) -> None:
    """StoreError when a listed file is absolute or leaves DEST (``..``): an
    export only ever deletes or rewrites what its manifest lists, so such a
    manifest could make it touch files outside DEST."""
    listed = [r.get(c) for r in rows for c in PATH_COLUMNS]
    listed += [p for r in rows for p in (r.get("frame_paths") or [])] + list(pending)
    for p in listed:
        if p and (PurePosixPath(p).is_absolute() or Path(p).is_absolute() or ".." in PurePosixPath(p).parts):
            raise StoreError(f"{manifest} lists {p!r}, which is not a path inside DEST; refusing to "
                             "touch it: move that manifest away or export to a new --dest")


def manifest_meta(dest: str | Path) -> dict:
    """The export settings stored with the manifest."""
    return read_meta(Path(dest) / MANIFEST)


def _inside(root: Path, path: Path) -> bool:
    try:
        return root in path.resolve().parents
    except OSError:
        return False


def remove_stale(dest: Path, paths: list[Path]) -> int:
    """Delete files an earlier export wrote that the new manifest no longer lists.

    Only regular files (not symlinks) that resolve inside DEST are touched;
    folders left empty below ``DEST/frames`` are removed too. Returns the count.
    """
    root = Path(dest).resolve()
    removed = 0
    for p in sorted(set(paths)):
        if p.is_symlink() or not p.is_file() or not _inside(root, p):
            continue
        p.unlink()
        removed += 1
        parent = p.parent
        if parent.parent.resolve() == root / "frames":
            try:
                parent.rmdir()
            except OSError:
                pass
    if removed:
        log.info("removed %d file(s) of the previous export in %s", removed, dest)
    return removed


def remove_view_files(dest: Path, paths: list[Path]) -> int:
    """Delete files of an earlier labelling-tool view (as :func:`remove_stale`), and the
    folders below DEST that this leaves empty. Returns the count."""
    removed = remove_stale(dest, paths)
    root = Path(dest).resolve()
    for folder in sorted({p.parent for p in paths}, key=lambda f: -len(f.parts)):
        while folder.resolve() != root and _inside(root, folder) and not folder.is_symlink():
            try:
                folder.rmdir()
            except OSError:
                break
            folder = folder.parent
    return removed


__all__ = ["MANIFEST", "MANIFEST_CSV", "MANIFEST_SCHEMA", "META_KEY", "manifest_meta",
           "read_manifest", "remove_stale", "remove_view_files", "write_manifest"]
