"""Every read of a scan's output folder OUT after the scan: whether it is one, the corpus
metadata, its frames one video at a time, the frames of given ranges, the top frames and
the events a selection picks. Writes belong to :mod:`cornermine.store`.

``OUT/corpus.parquet`` holds one row per frame, grouped by video (one row group each);
the columns are listed in docs/schema.md.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from cornermine.corpus.events import (
    Event,
    Selection,
    resolve_score,
    select,
    sort_key,
    video_events,
)
from cornermine.corpus.groups import DEFAULT_GROUP_BY
from cornermine.corpus.meta import CorpusMeta, RebuildSettings
from cornermine.corpus.modes import DEFAULT_SMOOTH, DEFAULT_SOURCE
from cornermine.corpus.registry import DEFAULT_NORMALIZE
from cornermine.errors import EmptyCorpus, StoreError, UsageError
from cornermine.store.layout import CORPUS_FILE, ERRORS_FILE, RUNS_FILE, SCORES_DIR
from cornermine.store.runs import held_back, recorded_settings
from cornermine.store.tables import FrameObject, read_errors, read_meta, reading

if TYPE_CHECKING:  # pandas comes with the first table read into a frame
    import pandas as pd

log = logging.getLogger(__name__)
T = TypeVar("T")


def corpus_path(out: str | Path) -> Path:
    """``OUT/corpus.parquet``. Where there is none: UsageError (exit 2, a bad path) when
    OUT was never scanned, StoreError naming ``cornermine normalize`` when its score
    tables are there but the corpus is gone."""
    path = Path(out) / CORPUS_FILE
    if not path.exists():
        if (Path(out) / SCORES_DIR).is_dir():
            raise StoreError(f"{path} does not exist; run `cornermine normalize {out}` to "
                             "rebuild it from the stored scores")
        raise UsageError(f"{out} is not the output of a scan (it has no {CORPUS_FILE}); give "
                         "the --out folder of `cornermine scan`, or run `cornermine scan` first")
    return path


def _reading(out: str | Path) -> AbstractContextManager[None]:
    """A failed read of the corpus as one line naming it and the command that rebuilds it."""
    return reading(Path(out) / CORPUS_FILE, f"rebuild it with `cornermine normalize {out}`")


def _reads_corpus(fn: Callable[..., T]) -> Callable[..., T]:
    """Run ``fn(out, ...)`` under :func:`_reading`."""
    @functools.wraps(fn)
    def wrapper(out: str | Path, *args: Any, **kwargs: Any) -> T:
        with _reading(out):
            return fn(out, *args, **kwargs)
    return wrapper


def _parse(path: Path) -> CorpusMeta:
    """The typed metadata of the corpus at ``path`` (StoreError: unreadable or invalid)."""
    return CorpusMeta.from_dict(read_meta(path), path)


def corpus_meta(out: str | Path) -> CorpusMeta:
    """The metadata of ``OUT/corpus.parquet``: StoreError if there is none,
    EmptyCorpus (exit 0) if it holds no scored frame; UsageError (exit 2) if OUT is not
    a folder."""
    if not Path(out).is_dir():
        raise UsageError(f"OUT {out} is not a folder; give the --out folder of a scan")
    meta = _parse(corpus_path(out))
    if not meta.n_scored_frames:
        failed = read_errors(Path(out)).num_rows
        held = held_back(Path(out))
        why = (f"{failed} failed, listed in {Path(out) / ERRORS_FILE}" if failed else
               f"none failed: {held} held back by --min-age (modified too recently), which the next "
               "scan takes" if held else "none failed: the scan found no video")
        raise EmptyCorpus(f"the corpus in {out} holds no scored frame "
                          f"({meta.n_videos} video(s); {why}); nothing to do")
    return meta


def current_meta(out: str | Path) -> CorpusMeta | None:
    """The corpus metadata if a readable corpus exists, else None (never raises)."""
    path = Path(out) / CORPUS_FILE
    if not path.exists():
        return None
    try:
        return _parse(path)
    except StoreError:
        return None


def damaged_corpus(out: str | Path) -> str | None:
    """Why ``OUT/corpus.parquet`` cannot be read (its footer, or a value in its metadata),
    or None if it is fine or absent."""
    path = Path(out) / CORPUS_FILE
    if not path.exists():
        return None
    try:
        _parse(path)
    except StoreError as exc:
        return str(exc)
    return None


def recorded_corpus_settings(out: str | Path) -> RebuildSettings | None:
    """The settings the runs log recorded for the last corpus build, or None."""
    recorded = recorded_settings(Path(out))
    return None if recorded is None else RebuildSettings.from_dict(recorded, Path(out) / RUNS_FILE)


def corpus_settings(out: str | Path) -> RebuildSettings:
    """The normalisation settings the corpus has: from its metadata, else (a damaged
    corpus) those recorded in the runs log, else none (every field None: a new corpus)."""
    current = current_meta(out)
    if current is not None:
        return current.rebuild_settings()
    return recorded_corpus_settings(out) or RebuildSettings()


def damaged_corpus_settings(out: Path, explicit: bool) -> RebuildSettings | None:
    """The settings to rebuild a corpus whose file cannot be read: those the runs log
    recorded (with a warning); else, when the call names some, None (those given and the
    defaults); else a StoreError with the command that rebuilds it (defaults would
    silently change the ranking)."""
    why = damaged_corpus(out)
    recorded = recorded_corpus_settings(out)
    if recorded is not None:
        log.warning("%s; rebuilt with its recorded settings (%s)", why, settings_phrase(recorded),
                    extra={"event": "corpus_rebuilt"})
        return recorded
    if explicit:
        log.warning("%s; rebuilt with the settings given", why, extra={"event": "corpus_rebuilt"})
        return None
    defaults = RebuildSettings(normalize=DEFAULT_NORMALIZE, group_by=DEFAULT_GROUP_BY, smooth=DEFAULT_SMOOTH,
                               eps_source_asked=DEFAULT_SOURCE)
    raise StoreError(f"{why}, and {out} records no settings for it; rebuild it with `cornermine "
                     f"normalize {out} {settings_phrase(defaults)}`, changing what it was not built with")


def settings_phrase(settings: RebuildSettings | None) -> str:
    """The flags of ``cornermine normalize`` that rebuild a corpus with ``settings``."""
    if settings is None:
        return ""
    flags = [f"--normalize {settings.normalize or DEFAULT_NORMALIZE}"]
    if settings.clip is not None:
        flags.append(f"--clip {settings.clip:g}")
    flags.append(f"--group-by '{settings.group_by or DEFAULT_GROUP_BY}'")
    flags.append(f"--smooth {float(settings.smooth or 0.0):g}")
    if settings.eps_source_asked:
        flags.append(f"--eps-source {settings.eps_source_asked}")
    return " ".join(flags)


def read_corpus(out: str | Path, columns: list[str] | None = None) -> pd.DataFrame:
    """The corpus table as a DataFrame (one row per frame)."""
    path = corpus_path(out)
    with _reading(out):
        return pq.read_table(path, columns=columns).to_pandas()


def read_frames(out: str | Path, columns: list[str], only: set[str] | None = None
                ) -> tuple[pd.DataFrame, CorpusMeta]:
    """``video_id``, ``frame`` and ``columns`` of every frame (of the videos in ``only``),
    sorted by video (in corpus order) then frame, and the corpus metadata. A column that
    the corpus lacks (built by an older version) is all NaN."""
    path = corpus_path(out)
    meta = corpus_meta(out)
    wanted = list(dict.fromkeys(["video_id", "frame", *columns]))
    filters = [("video_id", "in", sorted(only))] if only else None
    with _reading(out):
        names = pq.read_schema(path).names
        df = pq.read_table(path, columns=[c for c in wanted if c in names], filters=filters).to_pandas()
    for c in wanted:
        if c not in df:
            df[c] = np.nan
    order = {v.video_id: i for i, v in enumerate(meta.videos)}
    df["_v"] = df["video_id"].map(order)
    df = df.sort_values(["_v", "frame"], kind="stable").drop(columns="_v").reset_index(drop=True)
    return df, meta


def iter_video_columns(out: str | Path, columns: list[str]
                       ) -> Iterator[tuple[str, dict[str, np.ndarray]]]:
    """Stream the corpus one video at a time: (video_id, {column: (N,) array})."""
    path = corpus_path(out)
    with _reading(out):
        yield from _iter_video_columns(pq.ParquetFile(path), columns)


def _iter_video_columns(pf: pq.ParquetFile, columns: list[str]
                        ) -> Iterator[tuple[str, dict[str, np.ndarray]]]:
    missing = [c for c in columns if c not in pf.schema_arrow.names]
    if missing:
        raise UsageError(f"the corpus has no column {', '.join(missing)}; "
                         f"it has {', '.join(n for n in pf.schema_arrow.names if n.startswith('eps'))}")
    cur: str | None = None
    parts: list[dict[str, np.ndarray]] = []
    seen: set[str] = set()
    for b in pf.iter_batches(batch_size=1 << 16, columns=["video_id", *columns]):
        vids = b.column(0).to_numpy(zero_copy_only=False)
        cols = {c: b.column(c).to_numpy(zero_copy_only=False) for c in columns}
        cuts = [0, *(np.flatnonzero(vids[1:] != vids[:-1]) + 1).tolist(), len(vids)]
        for a, z in zip(cuts, cuts[1:]):
            if vids[a] != cur:
                if cur is not None:
                    yield cur, {c: np.concatenate([p[c] for p in parts]) for c in columns}
                if vids[a] in seen:
                    raise StoreError("corpus.parquet is not grouped by video; run `cornermine normalize`")
                cur, parts = vids[a], []
                seen.add(cur)
            parts.append({c: v[a:z] for c, v in cols.items()})
    if cur is not None:
        yield cur, {c: np.concatenate([p[c] for p in parts]) for c in columns}


def video_series(out: str | Path, video_id: str, columns: list[str]) -> dict[str, np.ndarray]:
    """``columns`` of one video as float64 arrays (reads only its rows)."""
    path = corpus_path(out)
    with _reading(out):
        t = pq.read_table(path, columns=columns, filters=[("video_id", "==", video_id)])
    return {c: t[c].to_numpy(zero_copy_only=False).astype(np.float64) for c in t.column_names}


def corpus_selection(out: str | Path, sel: Selection) -> Selection:
    """``sel`` with its score resolved against OUT's corpus columns (``auto``: eps_smooth
    when the corpus has it, else eps)."""
    path = corpus_path(out)
    with _reading(out):
        names = pq.read_schema(path).names
    return dataclasses.replace(sel, score=resolve_score(sel.score, names))


def find_events(out: str | Path, sel: Selection) -> list[Event]:
    """The events that ``sel`` picks from OUT's corpus, best first (see :mod:`cornermine.corpus.events`)."""
    corpus_meta(out)
    sel = corpus_selection(out, sel)
    cols = ["frame", "time_s", sel.score]
    per_video = (video_events(vid, c["frame"], c["time_s"], c[sel.score].astype(np.float64), sel)
                 for vid, c in iter_video_columns(out, cols))
    return select(per_video, sel)


def _rows_in_ranges(out: str | Path, columns: list[str], ranges: dict[str, list[tuple[int, int]]]
                    ) -> Iterator[tuple[pa.RecordBatch, np.ndarray, np.ndarray, list[int]]]:
    """(batch, positions) of the corpus rows whose frame lies in ``ranges`` (video_id ->
    [(lo, hi)], frames inclusive), a batch of ``["video_id", "frame", *columns]`` at a time."""
    pf = pq.ParquetFile(corpus_path(out))
    for b in pf.iter_batches(batch_size=1 << 14, columns=["video_id", "frame", *columns]):
        vids = b.column(0).to_numpy(zero_copy_only=False)
        frames = b.column(1).to_numpy()
        hit = np.zeros(len(vids), dtype=bool)
        for vid in set(np.unique(vids).tolist()) & ranges.keys():
            same = vids == vid
            for lo, hi in ranges[vid]:
                hit |= same & (frames >= lo) & (frames <= hi)
        yield b, vids, frames, np.flatnonzero(hit).tolist()


@_reads_corpus
def frame_patches(out: str | Path, ranges: dict[str, list[tuple[int, int]]], score: str
                  ) -> tuple[dict[tuple[str, int], np.ndarray], dict[tuple[str, int], float]]:
    """``patch_eps`` (float32, one value per patch) and ``score`` of the frames in
    ``ranges`` (video_id -> [(lo, hi)], frames inclusive), keyed by (video_id, frame)."""
    patches, scores = {}, {}
    for b, vids, frames, rows in _rows_in_ranges(out, [score, "patch_eps"], ranges):
        eps = b.column(2).to_numpy(zero_copy_only=False)
        lists = b.column(3)
        for i in rows:
            key = (vids[i], int(frames[i]))
            scores[key] = float(eps[i])
            if lists[i].is_valid:
                patches[key] = np.asarray(lists[i].values.to_numpy(zero_copy_only=False), np.float32)
    return patches, scores


@_reads_corpus
def frame_objects(out: str | Path, ranges: dict[str, list[tuple[int, int]]], *,
                  with_empty: bool = False) -> dict[tuple[str, int], list[FrameObject]]:
    """The stored objects of the frames in ``ranges`` (video_id -> [(lo, hi)], frames
    inclusive), keyed by (video_id, frame): the flow-cue objects and the detector's tracks
    (:class:`FrameObject`, the box as fractions of the frame), the detector fields None
    where the tables are of objects version 1. Frames without objects are left out, or
    with ``with_empty`` kept as [] where the frame was scored (null: not scored). Empty
    for a corpus built before objects were stored."""
    if "objects" not in pq.read_schema(corpus_path(out)).names:
        return {}
    found: dict[tuple[str, int], list[FrameObject]] = {}
    for b, vids, frames, rows in _rows_in_ranges(out, ["objects"], ranges):
        objects = b.column(2)
        for i in rows:
            entries = objects[i].as_py()
            if entries or (with_empty and entries is not None):
                found[(vids[i], int(frames[i]))] = [FrameObject.of(o) for o in entries]
    return found


@_reads_corpus
def top_frames(out: str | Path, k: int = 5, score: str = "auto") -> list[dict]:
    """The peak frames of the k events that ``cornermine export --top k`` selects with its
    default event settings, best first: the same column (``score`` resolved as export
    resolves it, :func:`resolve_score`: ``auto`` is ``eps_ego`` where the corpus has it)
    and the same greedy temporal NMS (:func:`cornermine.corpus.events.video_events`), so the
    scan's list is the export's. Each row holds path, frame (the peak), time_s, eps,
    eps_prime, the score column, ``score`` (its name) and the event's start/end frames.

    Reads only the row groups (one per video) whose maximum, from the Parquet statistics,
    can still beat the k-th best event so far (an event's peak is its video's maximum at
    best), so that an archive of 10,000 videos costs a few row groups, not the whole corpus.
    """
    pf = pq.ParquetFile(corpus_path(out))
    md = pf.metadata
    names = [md.schema.column(j).path for j in range(md.num_columns)]
    col = resolve_score(score, names)
    if col not in names:
        raise UsageError(f"the corpus has no column {col}")
    cols = list(dict.fromkeys(["video_id", "path", "frame", "time_s", "eps", "eps_prime", col]))
    j = names.index(col)
    groups = []
    for i in range(md.num_row_groups):
        st = md.row_group(i).column(j).statistics
        if st is not None and st.null_count == md.row_group(i).num_rows:
            continue  # no scored frame in this group
        groups.append((float(st.max) if st is not None and st.has_min_max else math.inf, i))
    sel = Selection(top=k, score=col)
    best: list[tuple[Event, dict]] = []
    for hi, i in sorted(groups, key=lambda g: (-g[0], g[1])):
        if len(best) >= k and hi < best[-1][0].eps_peak:
            break
        df = pf.read_row_group(i, columns=cols).to_pandas()
        for vid, g in df.groupby("video_id", sort=False):
            at = dict(zip(g["frame"].astype(int), g.index))
            for e in video_events(vid, g["frame"].to_numpy(), g["time_s"].to_numpy(),
                                  g[col].to_numpy(np.float64), sel):
                row = df.loc[at[e.peak_frame]].drop(labels="video_id").to_dict()
                best.append((e, {**row, "score": col, "start_frame": e.start_frame,
                                 "end_frame": e.end_frame}))
        best = sorted(best, key=lambda b: sort_key(b[0]))[:k]
    return [row for _, row in best]
