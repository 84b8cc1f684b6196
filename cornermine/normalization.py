"""Corpus normalisation (paper eq. 7): eps = (eps' - min) / (max - min) over T.

T is every scored frame of every video table in OUT. ``build_corpus`` reads
the stored eps' (no model runs), checks that all tables were made with one
configuration, and writes ``corpus.parquet`` in two streaming passes: one for
the extremes, one to write. The arithmetic is :func:`score.minmax_normalize`.

With ``normalize="video"`` the extremes are taken within each video instead.
With ``normalize="robust"`` each video's eps' is first standardised by its own
median and robust sigma (how unusual a frame is *for its video*), then min-max
mapped to [0, 1] over the corpus: clips of different cameras, weather and
speeds then rank by surprise rather than by their baseline error.
``"robust-causal"`` does the same with the median and robust sigma of the frames
*before* each frame (:func:`score.causal_robust_standardize`, the last 750
frames), so a frame's level does not depend on the future: what a cron scan
computes today stays what it would compute tomorrow.
``"quantile"`` (corpus-wide) and ``"video-quantile"`` (per video) replace the
maximum by the ``clip``-th percentile of eps' and clip above it
(:func:`score.quantile_normalize`), so one extreme clip no longer squeezes
every other event towards 0. The corpus-wide percentile is exact and streamed
(:func:`score.streaming_percentile`), in a few passes over the eps' columns.
With ``smooth`` > 0 seconds the corpus gets one more column, ``eps_smooth``:
the causal moving average of eps' within each video (:func:`smooth_eps_prime`),
normalised the same way as ``eps``.
``group_by`` (:mod:`cornermine.grouping`) widens "each video" in the per-video modes
to a group of videos (a folder, the first N folders, a regex key), whose statistics
:mod:`cornermine.group_corpus` computes.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from . import __version__
from .config import NON_SCORING_FIELDS
from .corpus import current_meta
from .errors import LegacyLayoutError, SourceMissing, StoreError, UsageError
from .grouping import (
    DEFAULT_GROUP_BY, GROUPED_MODES, GroupBy, causal_standardize_after, check_group_by, group_keys, group_label,
    parse_group_by,
)
from .score import (
    causal_moving_average, causal_robust_standardize, minmax_normalize, quantile_normalize, robust_center_scale,
    robust_standardize, streaming_percentile,
)
from .store import (
    CORPUS_FILE, VIDEO_SCHEMA, check_video_table, read_meta, read_video_table, tables_digest,
    video_tables,
    with_meta, write_batches_atomic,
)
from .video import content_id

log = logging.getLogger(__name__)

NORMALIZE_MODES = ("corpus", "video", "quantile", "video-quantile", "robust", "robust-causal")
ROBUST_MODES = ("robust", "robust-causal")  # standardised per video, then min-max over the corpus
QUANTILE_MODES = ("quantile", "video-quantile")
DEFAULT_CLIP = 99.0  # percentile mapped to 1 by the quantile modes
PAPER_SOURCE = "eps_prime"  # eq. 6, the paper's eps'; always stored
# Defaults chosen from bench/synthetic_corner_cases.py (README, "Defaults"), named in every
# report where they are not the paper's (:func:`not_the_papers`).
DEFAULT_SOURCE = "eps_prime_splat"  # the stored column that eps and eps_smooth normalise
# Where a table lacks a source (scanned before it existed, or a predictor that does not
# compute it), the whole corpus falls back along this chain, ending at the paper's eps'.
SOURCE_FALLBACK = {"eps_prime_splat": "eps_prime_exposure"}
DEFAULT_NORMALIZE = "robust"  # per-video median/MAD (the paper: corpus min-max)
DEFAULT_SMOOTH = 0.12  # seconds of eps_smooth in a new corpus (3 frames at 25 fps)

CORPUS_SCHEMA = VIDEO_SCHEMA.append(pa.field("eps", pa.float64())).append(
    pa.field("patch_eps", pa.list_(pa.float32()))
)


@dataclass(frozen=True)
class Extremes:
    """min/max of eps' over frames, of patch eps' over all patches, and of the
    smoothed eps' (NaN when not smoothed); NaN if there is no scored frame."""

    lo: float
    hi: float
    patch_lo: float
    patch_hi: float
    n_scored: int
    n_frames: int
    smooth_lo: float = np.nan
    smooth_hi: float = np.nan
    # normalize="robust": the video's median and robust sigma of eps' (and of the smoothed
    # eps'); lo/hi (smooth_lo/hi) are then the extremes of the standardised values.
    center: float = np.nan
    scale: float = np.nan
    smooth_center: float = np.nan
    smooth_scale: float = np.nan


def _minmax(arr: pa.Array | pa.ChunkedArray) -> tuple[float, float]:
    mm = pc.min_max(arr)
    lo, hi = mm["min"].as_py(), mm["max"].as_py()
    return (np.nan, np.nan) if lo is None else (float(lo), float(hi))


def combine_extremes(pairs: list[tuple[float, float]]) -> tuple[float, float]:
    """Fold per-table (min, max) pairs, ignoring NaN ones."""
    finite = [(lo, hi) for lo, hi in pairs if not np.isnan(lo)]
    if not finite:
        return np.nan, np.nan
    return min(p[0] for p in finite), max(p[1] for p in finite)


def config_diff(a: dict, b: dict) -> list[str]:
    """The scoring settings in which two stored configurations differ."""
    return sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k) and k not in NON_SCORING_FIELDS)


def check_compatible(metas: list[dict], paths: list[Path]) -> str | None:
    """The one config hash shared by all tables; StoreError if they differ."""
    hashes = {m["config_hash"] for m in metas}
    if len(hashes) > 1:
        first = metas[0]
        odd = next(i for i, m in enumerate(metas) if m["config_hash"] != first["config_hash"])
        diff = config_diff(read_meta(paths[0])["config"], read_meta(paths[odd])["config"])
        raise StoreError(
            f"cannot normalise tables made with different configurations together: "
            f"{paths[0].name} and {paths[odd].name} differ in {', '.join(diff) or 'config'}; "
            "rescan them with one configuration or use separate --out folders"
        )
    return hashes.pop() if hashes else None


def smooth_window(time_s: np.ndarray, seconds: float) -> int:
    """Frames in a window of ``seconds``: round(seconds * fps), at least 1.

    time_s: (N,) frame timestamps of one video in seconds, ascending. fps is
    taken from them, (N - 1) / (t_last - t_first), so ``--fps`` resampling is
    accounted for. Rounds half up (0.5 s at 25 fps is 13 frames).
    """
    t = np.asarray(time_s, dtype=np.float64)
    if seconds <= 0 or len(t) < 2 or not t[-1] > t[0]:
        return 1
    fps = (len(t) - 1) / (t[-1] - t[0])
    return max(1, int(math.floor(seconds * fps + 0.5)))


def smooth_eps_prime(eps_prime: np.ndarray, time_s: np.ndarray, seconds: float) -> np.ndarray:
    """Causal moving average of one video's eps' over ``seconds`` -> (N,) float64.

    eps_prime, time_s: (N,) in frame order. Frames whose eps' is NaN (no
    prediction yet) stay NaN; the others average the scored frames of their
    window, so the first scored frames average fewer values.
    """
    v = np.asarray(eps_prime, dtype=np.float64)
    out = causal_moving_average(v, smooth_window(time_s, seconds))
    return np.where(np.isnan(v), np.nan, out)


def _np(col: pa.ChunkedArray) -> np.ndarray:
    return np.asarray(col.to_numpy(zero_copy_only=False), dtype=np.float64)


def check_source(source: str) -> str:
    """``source`` if it is a stored per-frame score column; else a UsageError listing them."""
    from .store import FLOAT_SCORE_COLUMNS

    allowed = [c for c in FLOAT_SCORE_COLUMNS if c.startswith("eps_prime") or c in ("mse", "mse_blur",
                                                                                    "sse_rel", "sse_rel_blur")]
    if source not in allowed:
        raise UsageError(f"--eps-source must be one of {', '.join(allowed)}, got {source!r}")
    return source


def nan_range(v: np.ndarray) -> tuple[float, float]:
    """(min, max) of the finite values of ``v``; NaN, NaN when there are none."""
    return (float(np.nanmin(v)), float(np.nanmax(v))) if np.isfinite(v).any() else (np.nan, np.nan)


def table_extremes(path: Path, smooth: float = 0.0, robust: bool | str = False,
                   source: str = PAPER_SOURCE) -> Extremes:
    """Extremes of one video table; with ``smooth`` > 0 s also of its smoothed eps'.

    With ``robust`` the frame extremes are those of eps' standardised by the
    video's own median and robust sigma (:func:`score.robust_center_scale`);
    ``robust="robust-causal"`` standardises each frame by the frames before it
    (:func:`score.causal_robust_standardize`). Patch extremes stay those of the
    raw patch eps'. ``source``: the stored frame column that eps normalises.
    """
    with pq.ParquetFile(path) as table:  # one footer read for the column check and the read
        if source not in table.schema_arrow.names:
            raise SourceMissing(path)
        cols = list(dict.fromkeys(["eps_prime", source, "patch_eps_prime"])) + (["time_s"] if smooth > 0 else [])
        t = table.read(columns=cols)
    plo, phi = _minmax(pc.list_flatten(t["patch_eps_prime"]))
    n = t.num_rows - t["eps_prime"].null_count
    if t[source].null_count > t["eps_prime"].null_count:
        raise SourceMissing(path, computed=False)
    raw = _np(t[source])
    smoothed = smooth_eps_prime(raw, _np(t["time_s"]), smooth) if smooth > 0 else None
    if not robust:
        lo, hi = _minmax(t[source])
        slo, shi = nan_range(smoothed) if smoothed is not None else (np.nan, np.nan)
        return Extremes(lo, hi, plo, phi, n, t.num_rows, slo, shi)
    if robust == "robust-causal":
        lo, hi = nan_range(causal_robust_standardize(raw))
        slo, shi = nan_range(causal_robust_standardize(smoothed)) if smoothed is not None else (np.nan, np.nan)
        return Extremes(lo, hi, plo, phi, n, t.num_rows, slo, shi)
    c, s = robust_center_scale(raw)
    lo, hi = nan_range(robust_standardize(raw, c, s))
    sc = ss = slo = shi = np.nan
    if smoothed is not None:
        sc, ss = robust_center_scale(smoothed)
        slo, shi = nan_range(robust_standardize(smoothed, sc, ss))
    return Extremes(lo, hi, plo, phi, n, t.num_rows, slo, shi, c, s, sc, ss)


def fold_extremes(parts: list[Extremes]) -> Extremes:
    """The extremes of the union of tables."""
    lo, hi = combine_extremes([(e.lo, e.hi) for e in parts])
    plo, phi = combine_extremes([(e.patch_lo, e.patch_hi) for e in parts])
    slo, shi = combine_extremes([(e.smooth_lo, e.smooth_hi) for e in parts])
    return Extremes(lo, hi, plo, phi, sum(e.n_scored for e in parts),
                    sum(e.n_frames for e in parts), slo, shi)


def column_chunks(tables: list[Path], column: str, smooth: float = 0.0, source: str = PAPER_SOURCE):
    """One pass over a float column of every table, as ``score.kth_values`` wants it:
    a score column, ``patch_eps_prime`` (flattened) or ``eps_smooth`` (computed from
    ``source``)."""
    def chunks():
        for p in tables:
            if column == "eps_smooth":
                t = pq.read_table(p, columns=[source, "time_s"])
                yield smooth_eps_prime(_np(t[source]), _np(t["time_s"]), smooth)
            elif column == "patch_eps_prime":
                yield _np(pc.list_flatten(pq.read_table(p, columns=[column])[column]))
            else:
                yield _np(pq.read_table(p, columns=[column])[column])
    return chunks


def quantile_extremes(tables: list[Path], ext: Extremes, clip: float, smooth: float,
                      source: str = PAPER_SOURCE) -> Extremes:
    """``ext`` with each upper end replaced by the ``clip``-th percentile over ``tables``."""
    def pct(column: str) -> float:
        return streaming_percentile(column_chunks(tables, column, smooth, source), clip)

    return dataclasses.replace(
        ext, hi=pct(source), patch_hi=pct("patch_eps_prime"),
        smooth_hi=pct("eps_smooth") if smooth > 0 else ext.smooth_hi)


def corpus_schema(smooth: float = 0.0) -> pa.Schema:
    """The corpus columns: the video columns, eps, patch_eps, and eps_smooth when smoothing."""
    return CORPUS_SCHEMA.append(pa.field("eps_smooth", pa.float64())) if smooth > 0 else CORPUS_SCHEMA


def normalize_table(table: pa.Table, ext: Extremes, smooth: float = 0.0, clip: bool = False,
                    own: Extremes | None = None, causal: bool = False,
                    source: str = PAPER_SOURCE, past: dict | None = None) -> pa.Table:
    """Append ``eps`` and ``patch_eps`` (and ``eps_smooth`` when ``smooth`` > 0 s) to one
    video table, min-max normalised by ``ext``; with ``clip`` values above ``ext``'s
    upper ends (the percentiles of the quantile modes) become 1. With ``own`` (the
    video's robust :class:`Extremes`), eps' is first standardised by the video's
    median and robust sigma; with ``causal``, by those of the frames before each frame.
    ``source``: the stored frame column that eps and eps_smooth normalise. ``past``
    (causal only): the group's earlier frames, ``{"eps": (K,), "smooth": (K,)}``, which
    the frames before this video's first continue from; updated in place."""
    scale = quantile_normalize if clip else minmax_normalize
    eps_prime = _np(table[source])
    level = eps_prime if own is None else robust_standardize(eps_prime, own.center, own.scale)
    if causal:
        level = _causal(eps_prime, past, "eps")
    eps = scale(level, ext.lo, ext.hi)
    patches = table["patch_eps_prime"].combine_chunks()
    flat = np.asarray(patches.flatten().to_numpy(zero_copy_only=False), dtype=np.float64)
    flat_eps = scale(flat, ext.patch_lo, ext.patch_hi).astype(np.float32)
    patch_eps = pa.ListArray.from_arrays(patches.offsets, pa.array(flat_eps, pa.float32()),
                                         mask=patches.is_null())
    eps_arr = pa.array(eps, pa.float64(), from_pandas=True)
    table = table.append_column("eps", eps_arr).append_column("patch_eps", patch_eps)
    if smooth > 0:
        s = smooth_eps_prime(eps_prime, _np(table["time_s"]), smooth)
        if causal:
            s = _causal(s, past, "smooth")
        elif own is not None:
            s = robust_standardize(s, own.smooth_center, own.smooth_scale)
        s = scale(s, ext.smooth_lo, ext.smooth_hi)
        table = table.append_column("eps_smooth", pa.array(s, pa.float64(), from_pandas=True))
    return table


def _causal(values: np.ndarray, past: dict | None, name: str) -> np.ndarray:
    """Causal robust standardisation of one video, continuing ``past[name]`` if given."""
    if past is None:
        return causal_robust_standardize(values)
    z, past[name] = causal_standardize_after(past.get(name, np.empty(0)), values)
    return z


def resolve_settings(tables: list[Path], current: dict, smooth: float | None,
                     normalize: str | None, clip: float | None = None) -> tuple[float, str, float | None]:
    """(smooth seconds, normalisation mode, clip percentile or None) for a corpus build.

    An explicit argument wins; else a scan's ``--smooth`` (from the tables'
    configuration); else what the existing corpus used; else (a new corpus)
    :data:`DEFAULT_SMOOTH` seconds and :data:`DEFAULT_NORMALIZE`. ``clip`` only applies to the
    quantile modes (default :data:`DEFAULT_CLIP`).
    """
    if normalize is None:
        normalize = current.get("normalize") or DEFAULT_NORMALIZE
    check_mode(normalize)
    if normalize in QUANTILE_MODES:
        clip = float(clip if clip is not None else current.get("clip") or DEFAULT_CLIP)
        if not (0.0 < clip <= 100.0):
            raise UsageError(f"--clip must be a percentile in (0, 100], got {clip:g}")
    elif clip is not None:
        raise UsageError("--clip needs --normalize quantile or video-quantile")
    if smooth is None:
        scanned = float((read_meta(tables[0]).get("config") or {}).get("smooth") or 0.0) if tables else 0.0
        kept = current.get("smooth")
        smooth = scanned if scanned > 0 else float(kept) if kept is not None else DEFAULT_SMOOTH
    if not (math.isfinite(smooth) and smooth >= 0):
        raise UsageError(f"--smooth must be >= 0 seconds, got {smooth}")
    return float(smooth), normalize, clip if normalize in QUANTILE_MODES else None


def resolve_group_by(current: dict, group_by: str | None, mode: str) -> GroupBy:
    """The grouping of a corpus build: ``group_by`` if given (UsageError when it groups
    but ``mode`` does not, :func:`grouping.check_group_by`), else the corpus' last one,
    else :data:`grouping.DEFAULT_GROUP_BY`. A kept grouping is stored even where ``mode``
    does not use it, so that a later per-group mode finds it again."""
    if group_by is not None:
        return check_group_by(group_by, mode)
    return parse_group_by(current.get("group_by") or DEFAULT_GROUP_BY)


def normalize_name(mode: str | None, clip: float | None = None, group_by: str | None = None) -> str:
    """The mode as reports name it: ``quantile (99th percentile)``, ``robust, grouped by
    folder`` (a ``group_by`` other than video, in a mode that groups), or just the mode."""
    mode = mode or "corpus"
    name = mode
    if mode in QUANTILE_MODES:
        name = f"{mode} ({float(clip if clip is not None else DEFAULT_CLIP):g}th percentile)"
    if mode in GROUPED_MODES and (group_by or DEFAULT_GROUP_BY) != DEFAULT_GROUP_BY:
        name += f", grouped by {group_by}"
    return name


def not_the_papers(source: str | None, normalize: str | None, smooth: float = 0.0,
                   clip: float | None = None, group_by: str | None = None) -> list[str]:
    """How a ranking differs from the paper's (eps' of eq. 6, min-max over the corpus,
    no smoothing), one phrase each; empty when it is the paper's."""
    out = []
    if (source or PAPER_SOURCE) != PAPER_SOURCE:
        out.append(f"eps from {source} (the paper: eps_prime)")
    if (normalize or "corpus") != "corpus":
        out.append(f"normalize {normalize_name(normalize, clip, group_by)} (the paper: corpus min-max)")
    if smooth and smooth > 0:
        out.append(f"causal moving average over {smooth:g} s (the paper: none)")
    return out


def check_mode(mode: str) -> str:
    """``mode`` if it is a normalisation mode; else a UsageError listing them."""
    if mode not in NORMALIZE_MODES:
        raise UsageError(f"--normalize must be one of {', '.join(NORMALIZE_MODES)}, got {mode!r}")
    return mode


def _extremes_meta(e: Extremes, smooth: float) -> dict:
    d = {"eps_prime_min": e.lo, "eps_prime_max": e.hi,
         "patch_eps_prime_min": e.patch_lo, "patch_eps_prime_max": e.patch_hi}
    if smooth > 0:
        d.update(eps_smooth_min=e.smooth_lo, eps_smooth_max=e.smooth_hi)
    return d


def _quantile_meta(e: Extremes, smooth: float) -> dict:
    """The percentiles that the quantile modes map to 1."""
    d = {"eps_prime_q": e.hi, "patch_eps_prime_q": e.patch_hi}
    if smooth > 0:
        d["eps_smooth_q"] = e.smooth_hi
    return d


_CACHED_META_KEYS = ("video_id", "path", "rel_path", "kind", "source", "config_hash", "fingerprint")


def _cache(current: dict) -> dict[str, dict]:
    return {c["table"]: c for c in current.get("table_cache", [])}


def _table_meta(p: Path, *cached: dict | None) -> dict:
    """The metadata subset of one table: from a record (the last corpus', or an
    inventory of this run) whose stats still match (committed tables are
    immutable), else read and checked (:func:`store.check_video_table`)."""
    st = p.stat()
    for c in cached:
        if c and c["stat"] == [st.st_size, st.st_mtime_ns] and "fingerprint" in c["meta"]:
            return c["meta"]
    full = check_video_table(p)
    return {k: full[k] for k in _CACHED_META_KEYS}


def check_identity(out: Path, metas: list[dict], tables: list[Path]) -> None:
    """LegacyLayoutError when a table is named by a path-based id (OUT folders
    from cornermine 0.1), which ``cornermine migrate`` converts."""
    legacy = [p for p, m in zip(tables, metas)
              if p.stem != m["video_id"] or m["video_id"] != content_id(m["kind"], m["fingerprint"])]
    if legacy:
        raise LegacyLayoutError(
            f"{out} holds {len(legacy)} table(s) from cornermine 0.1, which identified videos by "
            f"path (e.g. {legacy[0].name}); run `cornermine migrate {out}` once: it renames "
            "them by content, keeps every row and runs no model")


def inventory(out: Path, records: dict[str, dict] | None = None) -> dict[str, dict]:
    """video_id -> checked metadata subset (path, rel_path, kind, source,
    config_hash, fingerprint) of every table in ``OUT/scores``.

    Reads only the footers of tables added or rewritten since the last corpus
    build. StoreError names a foreign or malformed file; LegacyLayoutError
    asks for ``cornermine migrate``. ``records``, if a dict, receives a record
    per table (name -> stat and metadata) that :func:`build_corpus` can reuse.
    """
    out = Path(out)
    tables = video_tables(out)
    cache = _cache(current_meta(out))
    metas = []
    for p in tables:
        meta = _table_meta(p, cache.get(p.name))
        metas.append(meta)
        if records is not None:
            st = p.stat()
            records[p.name] = {"stat": [st.st_size, st.st_mtime_ns], "meta": meta}
    check_identity(out, metas, tables)
    return {m["video_id"]: m for m in metas}


def cached_kind(current: dict) -> str:
    """What the last corpus' per-table extremes are: ``""`` (raw), ``robust`` or
    ``robust-causal`` (per-video standardised). Grouped builds cache raw ones."""
    if "extremes_kind" in current:
        return current["extremes_kind"]
    mode = current.get("normalize")  # a corpus from before --group-by
    return mode if mode in ROBUST_MODES else ""


def table_facts(tables: list[Path], current: dict, smooth: float, robust: bool | str = False,
                known: dict[str, dict] | None = None, source: str = PAPER_SOURCE
                ) -> tuple[list[dict], list[Extremes], list[dict]]:
    """(metadata subset, extremes, cache records) of every video table.

    Committed tables are immutable (a rescan replaces the file), so a table
    whose size and mtime match the last corpus' record is not read again:
    adding one video to 10,000 reads one table here, not 10,000.
    """
    cache = _cache(current)
    # Cached extremes hold for the same smoothing and the same kind (raw, robust, causal).
    robust = "robust" if robust is True else (robust or "")
    same_kind = (current.get("smooth") == smooth and cached_kind(current) == robust
                 and (current.get("eps_source") or PAPER_SOURCE) == source)
    width = len(dataclasses.fields(Extremes))
    metas, per, records = [], [], []
    for p in tables:
        st = p.stat()
        stat = [st.st_size, st.st_mtime_ns]
        c = cache.get(p.name)
        meta = _table_meta(p, c, (known or {}).get(p.name))
        if c and same_kind and c["stat"] == stat and len(c["extremes"]) == width:
            ext = Extremes(*c["extremes"])
        else:
            ext = table_extremes(p, smooth, robust, source)
        metas.append(meta)
        per.append(ext)
        records.append({"table": p.name, "stat": stat, "meta": meta,
                        "extremes": list(dataclasses.astuple(ext))})
    return metas, per, records


def build_corpus(out: Path, force: bool = False, *, smooth: float | None = None,
                 normalize: str | None = None, clip: float | None = None,
                 known: dict[str, dict] | None = None, source: str | None = None,
                 group_by: str | None = None) -> dict:
    """Rebuild ``OUT/corpus.parquet`` from the stored per-video tables.

    ``normalize``: ``"corpus"`` (min-max over every scored frame, the paper's
    offline mode), ``"video"`` (min-max within each video), or ``"quantile"`` /
    ``"video-quantile"`` (the ``clip``-th percentile maps to 1), or ``"robust"`` (each
    video standardised by its median and robust sigma, then min-max over the
    corpus), or ``"robust-causal"`` (the same with the statistics of the frames
    before each frame); ``known``: table records from :func:`inventory` of the same run, so
    footers already checked are not read again; ``smooth``: seconds
    of causal moving average of eps' for the ``eps_smooth`` column (0 = none);
    ``source``: the stored frame column that eps and eps_smooth normalise (default:
    the corpus' last one, else :data:`DEFAULT_SOURCE`; when a table lacks that column, the
    whole corpus falls back along :data:`SOURCE_FALLBACK` to the paper's eps', with a
    warning for a table scanned before the column existed, and the metadata's
    ``eps_source`` says which was used); ``group_by``: what "each
    video" means in the per-video modes (:mod:`cornermine.grouping`: ``video``,
    ``folder``, ``depth:N``, ``regex:PATTERN``; see :func:`resolve_group_by`).
    None keeps the setting described in :func:`resolve_settings`.

    Returns the corpus metadata (also stored in the file): the extremes,
    counts, configuration and the list of videos with their source facts
    (and, per video, their own extremes when normalised per video, or their group's).
    When no table was added, removed or rewritten since the last build (the
    ``inputs_digest`` in the corpus metadata) and the settings are the same,
    the corpus is left as it is unless ``force``. A bad setting raises before
    anything is written; the corpus is replaced atomically.
    """
    out = Path(out)
    tables = video_tables(out)
    current = current_meta(out)
    smooth, mode, clip = resolve_settings(tables, current, smooth, normalize, clip)
    spec = resolve_group_by(current, group_by, mode)
    grouped = mode in GROUPED_MODES and not spec.per_video
    source = check_source(source or current.get("eps_source_asked") or DEFAULT_SOURCE)
    schema = corpus_schema(smooth)
    settings = f"{__version__}:{schema}:{mode}:{smooth!r}:{clip!r}:{source}" + (f":{spec}" if grouped else "")
    digest = tables_digest(tables, settings)
    if not force and current.get("inputs_digest") == digest and current.get("group_by", "video") == str(spec):
        return current
    asked = source
    robust = mode if mode in ROBUST_MODES and not grouped else False
    while True:
        try:
            metas, per, cache = table_facts(tables, current, smooth, robust=robust, known=known,
                                            source=source)
            break
        except SourceMissing as e:
            if source == PAPER_SOURCE:  # always stored: a table without it is not ours
                raise StoreError(f"{e.path} has no eps_prime column") from None
            fallback = SOURCE_FALLBACK.get(source, PAPER_SOURCE)
            if e.computed:
                log.warning("%s was scanned before column %s existed; eps is normalised from "
                            "%s for the whole corpus until it is rescanned", e.path.name, source,
                            fallback)
            else:  # e.g. eps_prime_splat under a predictor without optical flow: expected,
                # so not printed on every run; the corpus metadata's eps_source names it
                log.debug("%s has no %s (its predictor does not compute it); eps is normalised "
                         "from %s for the whole corpus", e.path.name, source, fallback)
            source = fallback
    check_identity(out, metas, tables)
    chash = check_compatible(metas, tables)
    order = sorted(range(len(tables)), key=lambda i: metas[i]["rel_path"])
    keys = group_keys(spec, metas) if grouped else [m["video_id"] for m in metas]
    own, group_meta = per, {}
    if grouped:  # one Extremes per group, shared by its tables
        from .group_corpus import group_extremes

        by_group, group_cache = group_extremes(tables, per, cache, keys, order, mode, spec, smooth, clip,
                                               source, current)
        own = [by_group[k] for k in keys]
        raw_by_group = group_minmax(per, keys)
        group_meta = {"groups": _groups_meta(by_group, raw_by_group, keys, mode, smooth),
                      "group_cache": group_cache}
    ext = fold_extremes(list(by_group.values()) if grouped and mode in ROBUST_MODES else per)
    scale_ext, scale_per = ext, own
    if grouped and mode == "video-quantile":  # own: the group's min-max; scale_per: its percentiles
        own = [raw_by_group[k] for k in keys]
    if mode == "quantile":
        scale_ext = quantile_extremes(tables, ext, clip, smooth, source)
    elif mode == "video-quantile" and not grouped:
        scale_per = [quantile_extremes([t], e, clip, smooth, source) for t, e in zip(tables, per)]
    first = read_meta(tables[0]) if tables else None
    meta = {
        "cornermine_version": __version__, "normalize": mode, "clip": clip, "smooth": smooth,
        "eps_source": source, "eps_source_asked": asked, "group_by": str(spec),
        "config_hash": chash,
        "config": first["config"] if first else None,
        "patch_grid": first["patch_grid"] if first else None,
        **_extremes_meta(ext, smooth),
        **(_quantile_meta(scale_ext, smooth) if mode == "quantile" else {}),
        "n_videos": len(tables), "n_frames": ext.n_frames, "n_scored_frames": ext.n_scored,
        "inputs_digest": digest,
        "videos": _video_records(metas, order, mode, smooth, own, scale_per, keys if grouped else None),
        **group_meta, "table_cache": cache, "extremes_kind": robust or "",
    }
    if ext.n_scored and ext.hi == ext.lo:
        log.warning("every scored frame has the same eps' (%g); eps is 0 everywhere", ext.lo)

    def batches():
        past: dict[str, dict] = {}  # robust-causal per group: the group's last frames so far
        for i in order:
            t = read_video_table(tables[i])
            by_video = mode in ("video", "video-quantile")
            yield normalize_table(t, scale_per[i] if by_video else scale_ext, smooth,
                                  clip=mode in QUANTILE_MODES,
                                  own=own[i] if mode == "robust" else None,
                                  causal=mode == "robust-causal", source=source,
                                  past=past.setdefault(keys[i], {}) if grouped and mode == "robust-causal" else None)

    write_batches_atomic(with_meta(schema, meta), batches(), out / CORPUS_FILE)
    return meta


def _video_records(metas: list[dict], order: list[int], mode: str, smooth: float, own: list[Extremes],
                   scale_per: list[Extremes], keys: list[str] | None) -> list[dict]:
    """The corpus metadata's ``videos``, in corpus order: source facts, the group (when
    grouped) and the extremes, percentiles or median and sigma the video was normalised
    with (its own, or its group's)."""
    videos = []
    for i in order:
        v = {k: metas[i][k] for k in ("video_id", "path", "rel_path", "kind", "source")}
        if keys is not None:
            v["group"] = group_label(keys[i])
        if mode in ("video", "video-quantile"):
            v.update(_extremes_meta(own[i], smooth))
        if mode == "video-quantile":
            v.update(_quantile_meta(scale_per[i], smooth))
        if mode == "robust":
            v.update(eps_prime_median=own[i].center, eps_prime_sigma=own[i].scale)
        videos.append(v)
    return videos


def group_minmax(per: list[Extremes], keys: list[str]) -> dict[str, Extremes]:
    """group -> the raw extremes of its tables."""
    members: dict[str, list[Extremes]] = {}
    for e, k in zip(per, keys):
        members.setdefault(k, []).append(e)
    return {k: fold_extremes(v) for k, v in members.items()}


def _groups_meta(by_group: dict[str, Extremes], raw: dict[str, Extremes], keys: list[str], mode: str,
                 smooth: float) -> list[dict]:
    """One record per group: its key, size and the statistics it was normalised with."""
    sizes = Counter(keys)
    out = []
    for key, e in by_group.items():
        g = {"group": group_label(key), "n_videos": sizes[key],
             "n_frames": e.n_frames, "n_scored_frames": e.n_scored}
        if mode in ("video", "video-quantile"):
            g.update(_extremes_meta(raw[key], smooth))
        if mode == "video-quantile":
            g.update(_quantile_meta(e, smooth))
        if mode == "robust":
            g.update(eps_prime_median=e.center, eps_prime_sigma=e.scale)
        out.append(g)
    return out
