"""The corpus as a dataset of parts: ``OUT/corpus.parquet/`` holds one Parquet part per
video and a side table, so that a build which adds a video writes that video's part and
the side table, not the archive.

A part (``part-<video_id>-<key>.parquet``) holds the video's stored columns, ``ego``, and
its *levels*: ``eps_level`` is what eps min-max maps (eps' of the source column, or that
standardised by the video's or group's median and robust sigma under the robust modes, or
by the frames before each frame under robust-causal), ``eps_smooth_level`` the same for the
smoothed eps'. These depend on the video alone (on its group, under ``--group-by`` with a
robust mode), so a part is rewritten only when its key changes: its table, the settings,
or the group statistics it was standardised with (:func:`part_key`).

The side table (``_corpus.parquet``) has one row per video in corpus order
(:class:`PartScale`): the part's file, and the extremes that its levels are mapped to 0 and
1 with, the corpus' (``corpus``, ``quantile``, ``robust``, ``robust-causal``) or the
video's or group's (``video``, ``video-quantile``). Its footer holds the corpus metadata
(:class:`~cornermine.corpus.meta.CorpusMeta`). It is written last: it is the commit record,
and parts it does not name are leftovers, deleted after it.

eps, patch_eps and eps_smooth are therefore a view, computed when read
(:func:`view_table`) with :func:`cornermine.score.minmax_normalize` (or
:func:`~cornermine.score.quantile_normalize` under the quantile modes) from the level and
the side table's extremes: the same arithmetic on the same float64 values as a build that
wrote them, so the values are identical. A new corpus extreme changes one row of the side
table per video, not the parts.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from cornermine.corpus.extremes import Extremes, float64_values
from cornermine.corpus.modes import corpus_schema
from cornermine.corpus.scaling import normalize_table
from cornermine.cues.fuse import ego_score
from cornermine.score import minmax_normalize, quantile_normalize
from cornermine.store.layout import CORPUS_FILE, CORPUS_SIDE_TABLE
from cornermine.store.tables import with_meta, write_batches_atomic, write_table_atomic
from cornermine.version import __version__

LEVEL = {"eps": "eps_level", "eps_smooth": "eps_smooth_level"}  # view column -> part column
PATCH_SOURCE = "patch_eps_prime"  # patch_eps is this, min-max mapped: the part does not repeat it
NEW_DIR = ".corpus.new"  # where a corpus folder is built when OUT holds a single file (or none)
OLD_DIR = ".corpus.old"  # the single file (or a broken folder) while the new folder moves in
# min-max by (0, 1) is the identity on float64, (v - 0.0) / 1.0 == v: normalize_table then
# returns the levels themselves, whatever its robust or causal arithmetic is.
_IDENTITY = Extremes(0.0, 1.0, 0.0, 1.0, 0, 0, 0.0, 1.0)


VIEWED = ("eps", "patch_eps", "eps_smooth", "eps_ego")  # corpus columns computed when read


def part_schema(smooth: float) -> pa.Schema:
    """A part's columns: the corpus' (:func:`cornermine.corpus.modes.corpus_schema`) with
    eps and eps_smooth as their levels, without patch_eps (patch eps' min-max mapped) and
    eps_ego (a fixed map of the scaled eps or eps_smooth and ego_stop)."""
    fields = [f.with_name(LEVEL.get(f.name, f.name)) for f in corpus_schema(smooth)
              if f.name not in ("patch_eps", "eps_ego")]
    return pa.schema(fields)


@dataclass(frozen=True)
class PartScale:
    """One row of the side table: a video's part and what its view is scaled by.

    part: the file name in ``corpus.parquet/``; key: what the part was made from
    (:func:`part_key`); n_rows: its frames; eps_lo/eps_hi: the levels mapped to 0 and 1
    (the upper one a percentile, clipped above, under the quantile modes); patch_lo/patch_hi:
    the same for patch eps'; smooth_lo/smooth_hi: for eps_smooth_level (NaN: no smoothing);
    eps_level_max, smooth_level_max: the part's largest levels (NaN: none scored), an upper
    bound of its eps and eps_smooth for top-k without reading it.
    """

    video_id: str
    part: str
    key: str
    n_rows: int
    eps_lo: float
    eps_hi: float
    patch_lo: float
    patch_hi: float
    smooth_lo: float
    smooth_hi: float
    eps_level_max: float
    smooth_level_max: float

    def bound(self, column: str, clip: bool) -> float:
        """The largest value ``column`` (eps or eps_smooth) can take in this part; inf for
        another column."""
        if column == "eps":
            return _bound(self.eps_level_max, self.eps_lo, self.eps_hi, clip)
        if column == "eps_smooth":
            return _bound(self.smooth_level_max, self.smooth_lo, self.smooth_hi, clip)
        return np.inf


def _bound(level_max: float, lo: float, hi: float, clip: bool) -> float:
    if np.isnan(level_max):
        return -np.inf  # no scored frame: nothing to find here
    return float((quantile_normalize if clip else minmax_normalize)(np.array([level_max]), lo, hi)[0])


SIDE_SCHEMA = pa.schema([
    ("video_id", pa.string()), ("part", pa.string()), ("key", pa.string()), ("n_rows", pa.int64()),
    *[(name, pa.float64()) for name in ("eps_lo", "eps_hi", "patch_lo", "patch_hi", "smooth_lo",
                                         "smooth_hi", "eps_level_max", "smooth_level_max")]])


def read_side_table(folder: Path) -> list[PartScale]:
    """The side table of a corpus folder, in corpus order."""
    t = pq.read_table(Path(folder) / CORPUS_SIDE_TABLE)
    names = [f.name for f in dataclasses.fields(PartScale)]
    cols = {n: t[n].to_pylist() for n in names}
    return [PartScale(**{n: cols[n][i] for n in names}) for i in range(t.num_rows)]


def parts_complete(corpus: Path) -> bool:
    """Whether every part that the side table of ``corpus`` names is there (a single
    corpus file: True); False for an unreadable side table."""
    if not corpus.is_dir():
        return True
    try:
        return all((corpus / r.part).is_file() for r in read_side_table(corpus))
    except (OSError, pa.ArrowException):
        return False


def part_key(table: str, stat: list[int], smooth: float, source: str, causal: bool,
             own: Extremes | None, before: str | None) -> str:
    """What a part is made from, hashed: the table (name and [size, mtime_ns]), the
    cornermine version, the smoothing seconds and source column, whether it is causal, the
    median and sigma it was standardised with (``own``, robust modes) and, under a grouped
    robust-causal mode, ``before``: a digest of the group's tables before it."""
    stats = None if own is None else [own.center, own.scale, own.smooth_center, own.smooth_scale]
    blob = json.dumps([__version__, table, stat, smooth, source, causal, stats, before])
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def level_table(table: pa.Table, smooth: float, source: str, causal: bool, own: Extremes | None,
                past: dict[str, np.ndarray] | None) -> pa.Table:
    """One video table as its part stores it: its columns, eps_level, eps_smooth_level
    (when smoothing) and ego, by :func:`cornermine.corpus.scaling.normalize_table` with the
    identity scaling (arguments as there)."""
    t = normalize_table(table, _IDENTITY, smooth, clip=False, own=own, causal=causal, source=source,
                        past=past)
    t = t.drop_columns(["patch_eps", "eps_ego"])  # computed when read, from the scaled eps
    return t.rename_columns([LEVEL.get(n, n) for n in t.column_names])


def view_table(part: pa.Table, scale: PartScale, clip: bool, columns: list[str], smoothed: bool) -> pa.Table:
    """``columns`` of one part as the corpus has them: eps, patch_eps and eps_smooth
    scaled from the part's levels by ``scale`` (clipped above under the quantile modes,
    ``clip``), eps_ego from the scaled eps_smooth (eps where the corpus is not ``smoothed``)
    and ego_stop, any other column as stored. ``part`` holds the part columns these need
    (:func:`part_columns`)."""
    fn = quantile_normalize if clip else minmax_normalize

    def scaled(name: str) -> np.ndarray:
        lo, hi = (scale.eps_lo, scale.eps_hi) if name == "eps" else (scale.smooth_lo, scale.smooth_hi)
        return fn(float64_values(part[LEVEL[name]]), lo, hi)

    out = []
    for name in columns:
        if name in LEVEL:
            out.append(pa.array(scaled(name), pa.float64(), from_pandas=True))
        elif name == "eps_ego":
            ranked = scaled("eps_smooth" if smoothed else "eps")
            out.append(pa.array(ego_score(ranked, float64_values(part["ego_stop"])), pa.float64(),
                                from_pandas=True))
        elif name == "patch_eps":
            patches = part[PATCH_SOURCE].combine_chunks()
            flat = np.asarray(patches.flatten().to_numpy(zero_copy_only=False), dtype=np.float64)
            values = pa.array(fn(flat, scale.patch_lo, scale.patch_hi).astype(np.float32), pa.float32())
            out.append(pa.ListArray.from_arrays(patches.offsets, values, mask=patches.is_null()))
        else:
            out.append(part[name])
    return pa.table(out, names=columns)


def part_columns(columns: list[str], smoothed: bool) -> list[str]:
    """The part columns that :func:`view_table` reads for ``columns``."""
    need: list[str] = []
    for c in columns:
        if c == "patch_eps":
            need.append(PATCH_SOURCE)
        elif c == "eps_ego":
            need += [LEVEL["eps_smooth" if smoothed else "eps"], "ego_stop"]
        else:
            need.append(LEVEL.get(c, c))
    return list(dict.fromkeys(need))


def _nanmax(col: pa.ChunkedArray) -> float:
    v = float64_values(col)
    return float(np.nanmax(v)) if np.isfinite(v).any() else np.nan


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


def recover_corpus(out: Path) -> None:
    """Put back the corpus that a build killed between its two renames left aside (call
    under the lock, before reading the corpus metadata)."""
    final, old = Path(out) / CORPUS_FILE, Path(out) / OLD_DIR
    if old.exists() and not final.exists():
        os.replace(old, final)


class PartsWriter:
    """Writes one corpus build into ``OUT/corpus.parquet/``: the parts whose key changed,
    then (:meth:`commit`) the side table, then removes the parts it no longer names.

    Where OUT holds a single ``corpus.parquet`` file (cornermine <= 0.2, or a damaged one)
    or none, the folder is built in ``OUT/.corpus.new`` and moved into place on commit.
    """

    def __init__(self, out: Path, smooth: float, *, force: bool = False) -> None:
        self.out = Path(out)
        final = self.out / CORPUS_FILE
        self.in_place = final.is_dir() and (final / CORPUS_SIDE_TABLE).is_file()
        self.folder = final if self.in_place else self.out / NEW_DIR
        if not self.in_place:
            shutil.rmtree(self.folder, ignore_errors=True)  # a killed build's, under the lock
        self.folder.mkdir(parents=True, exist_ok=True)
        self.smooth = smooth
        self.schema = part_schema(smooth)
        self.kept: dict[str, PartScale] = {}
        if self.in_place and not force:
            try:
                self.kept = {r.part: r for r in read_side_table(final)}
            except (OSError, pa.ArrowException):
                self.kept = {}  # an unreadable side table: every part is written again
        self.rows: list[PartScale] = []
        self.written = 0

    def reusable(self, video_id: str, key: str) -> bool:
        """Whether the committed part of ``video_id`` made from ``key`` is still there (a
        stat, not a read: ``normalize --force`` writes every part again)."""
        name = f"part-{video_id}-{key}.parquet"
        return name in self.kept and (self.folder / name).is_file()

    def add(self, video_id: str, key: str, scale: Extremes, table: pa.Table | None) -> None:
        """The next video in corpus order: its part is ``table`` (levels, from
        :func:`level_table`) or, with None, the committed one of the same key; ``scale``:
        the extremes its view maps to 0 and 1."""
        name = f"part-{video_id}-{key}.parquet"
        if table is None:
            old = self.kept[name]
            n, top, smooth_top = old.n_rows, old.eps_level_max, old.smooth_level_max
        else:
            write_table_atomic(table.cast(self.schema), self.folder / name)
            self.written += 1
            n, top = table.num_rows, _nanmax(table["eps_level"])
            smooth_top = _nanmax(table["eps_smooth_level"]) if self.smooth > 0 else np.nan
        nan = np.nan
        self.rows.append(PartScale(
            video_id=video_id, part=name, key=key, n_rows=n, eps_lo=scale.lo, eps_hi=scale.hi,
            patch_lo=scale.patch_lo, patch_hi=scale.patch_hi,
            smooth_lo=scale.smooth_lo if self.smooth > 0 else nan,
            smooth_hi=scale.smooth_hi if self.smooth > 0 else nan,
            eps_level_max=top, smooth_level_max=smooth_top))

    def commit(self, meta: dict) -> None:
        """Write the side table (with ``meta``, the corpus metadata, in its footer), move a
        new folder into place, and remove the parts and files it does not name."""
        cols = {f.name: [getattr(r, f.name) for r in self.rows] for f in dataclasses.fields(PartScale)}
        side = pa.table({n: pa.array(v, SIDE_SCHEMA.field(n).type) for n, v in cols.items()},
                        schema=SIDE_SCHEMA)
        write_batches_atomic(with_meta(SIDE_SCHEMA, meta), iter([side]), self.folder / CORPUS_SIDE_TABLE)
        final = self.out / CORPUS_FILE
        if not self.in_place:  # a single file (or a folder without a side table): aside, then gone
            old = self.out / OLD_DIR
            _remove(old)
            if final.exists():
                os.replace(final, old)
            os.replace(self.folder, final)
            _remove(old)
        named = {r.part for r in self.rows} | {CORPUS_SIDE_TABLE}
        for p in final.iterdir():
            if p.name not in named and p.is_file() and p.name.startswith("part-"):
                p.unlink(missing_ok=True)
