"""Every read of a scan's output folder OUT after the scan: whether it is one, the corpus
metadata, its frames one video at a time, the frames of given ranges, the top frames and
the events a selection picks. Writes belong to :mod:`cornermine.store`.

``OUT/corpus.parquet`` holds one row per frame, grouped by video: a folder of parts with
their side table (:mod:`cornermine.corpus.parts`), or a single file in an OUT of cornermine
<= 0.2; :mod:`cornermine.corpus.dataset` reads either. The columns are listed in
docs/schema.md.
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

from cornermine.corpus.dataset import (
    Filters,
    clipped,
    column_names,
    frame_rows,
    iter_video_tables,
    meta_file,
    parts,
    read_corpus_table,
)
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
from cornermine.corpus.parts import PartScale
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
    where = meta_file(path)
    return CorpusMeta.from_dict(read_meta(where), where)


def stored_meta(out: str | Path) -> CorpusMeta:
    """The metadata of OUT's corpus as stored, even one with no scored frame (StoreError:
    none, unreadable or invalid)."""
    return _parse(corpus_path(out))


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


def read_corpus(out: str | Path, columns: list[str] | None = None, filters: Filters | None = None
                ) -> pd.DataFrame:
    """The corpus of OUT as one DataFrame, one row per frame, in corpus order (videos by
    their path below the scan root, each in frame order).

    ``columns``: those to read (default: all, docs/schema.md); ``filters``: rows to keep, in
    pyarrow's form (``[("video_id", "in", ids), ("eps", ">", 0.9)]``, a list of such lists
    for OR), on any corpus column, eps included. Only the parts of the videos that a
    ``video_id`` filter names are read. For more rows than memory holds, stream with
    :func:`iter_video_columns`. UsageError (exit 2) for a column the corpus lacks.
    """
    path = corpus_path(out)
    with _reading(out):
        return read_corpus_table(path, columns, filters).to_pandas()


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
        names = column_names(path)
        df = read_corpus_table(path, [c for c in wanted if c in names], filters).to_pandas()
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
        for vid, t in iter_video_tables(path, columns):
            yield vid, {c: t[c].to_numpy(zero_copy_only=False) for c in columns}


def video_series(out: str | Path, video_id: str, columns: list[str]) -> dict[str, np.ndarray]:
    """``columns`` of one video as float64 arrays (reads only its rows)."""
    path = corpus_path(out)
    with _reading(out):
        found = dict(iter_video_tables(path, columns, {video_id}))
    t = found.get(video_id)
    if t is None:
        return {c: np.empty(0) for c in columns}
    return {c: t[c].to_numpy(zero_copy_only=False).astype(np.float64) for c in t.column_names}


def corpus_columns(out: str | Path) -> list[str]:
    """The names of the corpus' columns, in order (docs/schema.md)."""
    path = corpus_path(out)
    with _reading(out):
        return column_names(path)


def corpus_selection(out: str | Path, sel: Selection) -> Selection:
    """``sel`` with its score resolved against OUT's corpus columns (``auto``: eps_smooth
    when the corpus has it, else eps)."""
    path = corpus_path(out)
    with _reading(out):
        names = column_names(path)
    return dataclasses.replace(sel, score=resolve_score(sel.score, names))


def find_events(out: str | Path, sel: Selection) -> list[Event]:
    """The events that ``sel`` picks from OUT's corpus, best first (see :mod:`cornermine.corpus.events`)."""
    corpus_meta(out)
    sel = corpus_selection(out, sel)
    cols = ["frame", "time_s", sel.score]
    per_video = (video_events(vid, c["frame"], c["time_s"], c[sel.score].astype(np.float64), sel)
                 for vid, c in iter_video_columns(out, cols))
    return select(per_video, sel)


@_reads_corpus
def frame_patches(out: str | Path, ranges: dict[str, list[tuple[int, int]]], score: str
                  ) -> tuple[dict[tuple[str, int], np.ndarray], dict[tuple[str, int], float]]:
    """``patch_eps`` (float32, one value per patch) and ``score`` of the frames in
    ``ranges`` (video_id -> [(lo, hi)], frames inclusive), keyed by (video_id, frame)."""
    patches, scores = {}, {}
    for vid, t in frame_rows(corpus_path(out), [score, "patch_eps"], ranges):
        frames = t["frame"].to_numpy()
        eps = t[score].to_numpy(zero_copy_only=False)
        lists = t["patch_eps"].combine_chunks()
        for i in range(t.num_rows):
            key = (vid, int(frames[i]))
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
    path = corpus_path(out)
    if "objects" not in column_names(path):
        return {}
    found: dict[tuple[str, int], list[FrameObject]] = {}
    for vid, t in frame_rows(path, ["objects"], ranges):
        frames = t["frame"].to_numpy()
        for i, entries in enumerate(t["objects"].to_pylist()):
            if entries or (with_empty and entries is not None):
                found[(vid, int(frames[i]))] = [FrameObject.of(o) for o in entries]
    return found


@_reads_corpus
def top_frames(out: str | Path, k: int = 5, score: str = "auto") -> list[dict]:
    """The peak frames of the k events that ``cornermine export --top k`` selects with its
    default event settings, best first: the same column (``score`` resolved as export
    resolves it, :func:`resolve_score`: ``auto`` is ``eps_ego`` where the corpus has it)
    and the same greedy temporal NMS (:func:`cornermine.corpus.events.video_events`), so the
    scan's list is the export's. Each row holds path, frame (the peak), time_s, eps,
    eps_prime, the score column, ``score`` (its name) and the event's start/end frames.

    Reads the parts in the order of the largest value each can hold (the side table's
    bound, :meth:`cornermine.corpus.parts.PartScale.bound`) and stops when none left can
    beat the k-th best event so far (an event's peak is its video's maximum at best), so an
    archive of 10,000 videos costs a few parts, not the whole corpus. A single-file corpus
    (cornermine <= 0.2) is read whole, one video at a time.
    """
    path = corpus_path(out)
    col = resolve_score(score, column_names(path))
    cols = list(dict.fromkeys(["path", "frame", "time_s", "eps", "eps_prime", col]))
    order, bound = None, {}
    if path.is_dir():
        clip = clipped(path)
        side = parts(path)
        bound = {p.video_id: p.bound(col, clip) for p in side}
        order = sorted((p for p in side if bound[p.video_id] > -math.inf),
                       key=lambda p: -bound[p.video_id])
    sel = Selection(top=k, score=col)
    best: list[tuple[Event, dict]] = []

    def beaten(vid: str) -> bool:  # no frame of this part can enter the top k
        return len(best) >= k and bound[vid] < best[-1][0].eps_peak

    for vid, t in _bounded(path, cols, order, beaten):
        df = t.to_pandas()
        at = dict(zip(df["frame"].astype(int), df.index))
        for e in video_events(vid, df["frame"].to_numpy(), df["time_s"].to_numpy(),
                              df[col].to_numpy(np.float64), sel):
            row = df.loc[at[e.peak_frame]].to_dict()
            best.append((e, {**row, "score": col, "start_frame": e.start_frame, "end_frame": e.end_frame}))
        best[:] = sorted(best, key=lambda b: sort_key(b[0]))[:k]
    return [row for _, row in best]


def _bounded(path: Path, columns: list[str], order: list[PartScale] | None, done: Callable[[str], bool]
             ) -> Iterator[tuple[str, pa.Table]]:
    """The videos of ``order`` (all, for a single file) until ``done(video_id)``, checked
    before its part is read."""
    if order is None:
        yield from iter_video_tables(path, columns)
        return
    for p in order:
        if done(p.video_id):
            return
        yield from iter_video_tables(path, columns, order=[p])
