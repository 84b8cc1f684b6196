"""Reading the corpus of an OUT as one table, one video at a time: the parts of
``OUT/corpus.parquet/`` with their view (:mod:`cornermine.corpus.parts`), or the single
``corpus.parquet`` file of an OUT from cornermine <= 0.2, which reads as before until the
next build turns it into parts.

Every reader of the corpus goes through :func:`iter_video_tables` (streaming, one video's
rows at a time, flat memory) or :func:`read_corpus_table` (the whole selection as one
table); :func:`cornermine.corpus.read.read_corpus` is the Python API's name for the latter.
Paths here are the corpus (``OUT/corpus.parquet``), checked by the caller.
"""

from __future__ import annotations

import functools
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from cornermine.corpus.meta import CorpusMeta, CorpusSettings
from cornermine.corpus.modes import corpus_schema
from cornermine.corpus.parts import PartScale, part_columns, read_side_table, view_table
from cornermine.corpus.registry import MODES
from cornermine.errors import StoreError, UsageError
from cornermine.store.layout import CORPUS_SIDE_TABLE
from cornermine.store.tables import read_meta

Filters = Sequence[Any]  # pyarrow's DNF filters: [(column, op, value), ...] or a list of such lists


def meta_file(corpus: Path) -> Path:
    """The file whose footer holds the corpus metadata: the side table of a folder of
    parts, or the single file itself."""
    return corpus / CORPUS_SIDE_TABLE if corpus.is_dir() else corpus


@functools.lru_cache(maxsize=8)
def _settings(path: str, stamp: tuple[int, int]) -> CorpusSettings:
    """The settings of the corpus metadata in ``path``, parsed once per version of the file
    (``stamp``: its size and mtime_ns): a side table of 10,000 videos is megabytes of JSON."""
    return CorpusMeta.from_dict(read_meta(Path(path)), path).settings


def settings(corpus: Path) -> CorpusSettings:
    """How the corpus at ``corpus`` was normalised (its metadata's settings)."""
    where = meta_file(corpus)
    st = where.stat()
    return _settings(str(where), (st.st_size, st.st_mtime_ns))


def schema(corpus: Path) -> pa.Schema:
    """The corpus' columns and types, in order (the view's, for a folder of parts)."""
    if corpus.is_dir():
        return corpus_schema(settings(corpus).smooth)
    return pq.read_schema(corpus).remove_metadata()


def column_names(corpus: Path) -> list[str]:
    """The corpus' column names, in order."""
    return schema(corpus).names


def clipped(corpus: Path) -> bool:
    """Whether the view clips above 1 (the quantile modes)."""
    return MODES[settings(corpus).normalize].quantile


def parts(corpus: Path) -> list[PartScale]:
    """The side table of a folder of parts, in corpus order."""
    return read_side_table(corpus)


def _check(names: list[str], columns: list[str]) -> None:
    missing = [c for c in columns if c not in names]
    if missing:
        raise UsageError(f"the corpus has no column {', '.join(missing)}; "
                         f"it has {', '.join(n for n in names if n.startswith('eps'))}")


def iter_video_tables(corpus: Path, columns: list[str], videos: set[str] | None = None,
                      order: list[PartScale] | None = None) -> Iterator[tuple[str, pa.Table]]:
    """(video_id, its rows' ``columns``) for each video of the corpus in corpus order (of
    those in ``videos``; in the order of ``order``, a selection of :func:`parts`, if given),
    one video in memory at a time. UsageError naming a column the corpus lacks."""
    _check(column_names(corpus), columns)
    if not corpus.is_dir():
        yield from _legacy_videos(corpus, columns, videos)
        return
    clip = clipped(corpus)
    smoothed = settings(corpus).smooth > 0
    wanted = part_columns(columns, smoothed)
    for p in order if order is not None else parts(corpus):
        if videos is not None and p.video_id not in videos:
            continue
        yield p.video_id, view_table(pq.read_table(corpus / p.part, columns=wanted), p, clip, columns, smoothed)


def _legacy_videos(path: Path, columns: list[str], videos: set[str] | None
                   ) -> Iterator[tuple[str, pa.Table]]:
    """The single corpus file, cut into its videos (written grouped by video)."""
    pf = pq.ParquetFile(path)
    read = list(dict.fromkeys(["video_id", *columns]))
    cur: str | None = None
    pieces: list[pa.Table] = []
    seen: set[str] = set()
    for b in pf.iter_batches(batch_size=1 << 16, columns=read):
        t = pa.Table.from_batches([b])
        vids = t["video_id"].to_numpy(zero_copy_only=False)
        cuts = [0, *(np.flatnonzero(vids[1:] != vids[:-1]) + 1).tolist(), len(vids)]
        for a, z in zip(cuts, cuts[1:]):
            if vids[a] != cur:
                if cur is not None and (videos is None or cur in videos):
                    yield cur, pa.concat_tables(pieces).select(columns)
                if vids[a] in seen:
                    raise StoreError(f"{path} is not grouped by video; run `cornermine normalize`")
                cur, pieces = vids[a], []
                seen.add(cur)
            pieces.append(t.slice(a, z - a))
    if cur is not None and (videos is None or cur in videos):
        yield cur, pa.concat_tables(pieces).select(columns)


def _filter_columns(filters: Filters) -> list[str]:
    terms = [t for group in filters for t in group] if filters and isinstance(filters[0], list) else filters
    return [str(t[0]) for t in terms]


def _videos_of(filters: Filters | None) -> set[str] | None:
    """The videos a conjunction of filters limits the read to (``video_id`` ``==``/``in``)."""
    if not filters or isinstance(filters[0], list):
        return None
    found: set[str] | None = None
    for name, op, value in filters:
        if name == "video_id" and op in ("=", "=="):
            found = {value} if found is None else found & {value}
        elif name == "video_id" and op == "in":
            found = set(value) if found is None else found & set(value)
    return found


def read_corpus_table(corpus: Path, columns: list[str] | None = None,
                      filters: Filters | None = None) -> pa.Table:
    """The corpus as one table (its rows in corpus order): ``columns`` (default: all) of
    the rows that ``filters`` keep (pyarrow's DNF form, e.g. ``[("eps", ">", 0.5),
    ("video_id", "in", ids)]``, applied to the corpus' columns, eps included)."""
    full = schema(corpus)
    names = full.names
    columns = list(columns) if columns is not None else names
    _check(names, columns)
    if filters is not None and not len(filters):
        filters = None
    expr = pq.filters_to_expression(filters) if filters is not None else None
    needed = list(dict.fromkeys([*columns, *(_filter_columns(filters) if filters is not None else [])]))
    _check(names, needed)
    pieces = []
    for _, t in iter_video_tables(corpus, needed, _videos_of(filters)):
        if expr is not None:
            t = t.filter(expr)
        pieces.append(t.select(columns))
    if not pieces:
        return full.empty_table().select(columns)
    return pa.concat_tables(pieces)


def frame_rows(corpus: Path, columns: list[str], ranges: dict[str, list[tuple[int, int]]]
               ) -> Iterator[tuple[str, pa.Table]]:
    """(video_id, ``frame`` and ``columns`` of its rows in ``ranges``) for each video of
    ``ranges`` (video_id -> [(lo, hi)], frames inclusive); only those videos are read."""
    cols = list(dict.fromkeys(["frame", *columns]))
    for vid, t in iter_video_tables(corpus, cols, set(ranges)):
        frames = t["frame"].to_numpy()
        hit = np.zeros(len(frames), dtype=bool)
        for lo, hi in ranges[vid]:
            hit |= (frames >= lo) & (frames <= hi)
        yield vid, t.filter(pa.array(hit))
