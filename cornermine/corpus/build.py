"""Corpus normalisation (paper eq. 7): eps = (eps' - min) / (max - min) over T.

T is every scored frame of every video table in OUT. ``build_corpus`` reads
the stored eps' (no model runs), checks that all tables were made with one
configuration, and writes ``corpus.parquet`` in two streaming passes: one for
the extremes, one to write the parts whose key changed (:mod:`cornermine.corpus.parts`:
one per video, with the levels that eps scales, and a side table of the scaling, so
that a new video writes its part and the side table). The arithmetic is
:func:`score.minmax_normalize`, applied when the corpus is read.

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
``group_by`` (:mod:`cornermine.corpus.groups`) widens "each video" in the per-video modes
to a group of videos (a folder, the first N folders, a regex key), whose statistics
:mod:`cornermine.corpus.extremes` computes.
"""

from __future__ import annotations

import hashlib
import logging
import math
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import numpy as np

from cornermine.corpus.extremes import (
    Extremes,
    floor_flat_spreads,
    fold_extremes,
    group_minmax,
    quantile_extremes,
)
from cornermine.corpus.groups import (
    DEFAULT_GROUP_BY,
    GroupBy,
    check_group_by,
    group_keys,
    group_label,
    parse_group_by,
)
from cornermine.corpus.inventory import check_compatible, check_identity, table_facts
from cornermine.corpus.meta import CorpusMeta, GroupRecord, RebuildSettings, Stats, VideoRecord
from cornermine.corpus.modes import (
    DEFAULT_CLIP,
    DEFAULT_SMOOTH,
    DEFAULT_SOURCE,
    PAPER_SOURCE,
    SOURCE_FALLBACK,
    check_clip,
    check_source,
    corpus_schema,
)
from cornermine.corpus.parts import PartsWriter, level_table, part_key, parts_complete, recover_corpus
from cornermine.corpus.read import current_meta, damaged_corpus, damaged_corpus_settings
from cornermine.corpus.registry import DEFAULT_NORMALIZE, MODES
from cornermine.corpus.table_meta import TableMeta, TableRecord
from cornermine.errors import SourceMissing, StoreError, UsageError
from cornermine.store.index import tables_digest
from cornermine.store.layout import CORPUS_FILE
from cornermine.store.runs import record_settings
from cornermine.store.tables import (
    read_meta,
    read_video_table,
    video_tables,
)
from cornermine.version import __version__

log = logging.getLogger(__name__)


def resolve_settings(tables: list[Path], kept: RebuildSettings, smooth: float | None,
                     normalize: str | None, clip: float | None = None) -> tuple[float, str, float | None]:
    """(smooth seconds, normalisation mode, clip percentile or None) for a corpus build.

    An explicit argument wins; else a scan's ``--smooth`` (from the tables'
    configuration); else what the existing corpus used (``kept``); else (a new corpus)
    :data:`DEFAULT_SMOOTH` seconds and :data:`~cornermine.corpus.registry.DEFAULT_NORMALIZE`.
    ``clip`` only applies to the quantile modes (default :data:`DEFAULT_CLIP`).
    """
    if normalize is None:
        normalize = kept.normalize or DEFAULT_NORMALIZE
    clip = check_clip(normalize, clip, kept.clip)
    if smooth is None:
        scanned = float((read_meta(tables[0]).get("config") or {}).get("smooth") or 0.0) if tables else 0.0
        smooth = scanned if scanned > 0 else float(kept.smooth) if kept.smooth is not None else DEFAULT_SMOOTH
    if not (math.isfinite(smooth) and smooth >= 0):
        raise UsageError(f"--smooth must be >= 0 seconds, got {smooth}")
    return float(smooth), normalize, clip


def resolve_group_by(kept: RebuildSettings, group_by: str | None, mode: str) -> GroupBy:
    """The grouping of a corpus build: ``group_by`` if given (UsageError when it groups
    but ``mode`` does not, :func:`cornermine.corpus.groups.check_group_by`), else the corpus' last one,
    else :data:`cornermine.corpus.groups.DEFAULT_GROUP_BY`. A kept grouping is stored even where ``mode``
    does not use it, so that a later per-group mode finds it again."""
    if group_by is not None:
        return check_group_by(group_by, mode)
    return parse_group_by(kept.group_by or DEFAULT_GROUP_BY)


def extremes_stats(e: Extremes, smooth: float) -> Stats:
    """The min-max extremes of ``e`` as stored (those of eps_smooth when smoothing)."""
    return Stats(eps_prime_min=e.lo, eps_prime_max=e.hi, patch_eps_prime_min=e.patch_lo,
                 patch_eps_prime_max=e.patch_hi, eps_smooth_min=e.smooth_lo if smooth > 0 else None,
                 eps_smooth_max=e.smooth_hi if smooth > 0 else None)


def quantile_stats(e: Extremes, smooth: float) -> Stats:
    """The percentiles that the quantile modes map to 1."""
    return Stats(eps_prime_q=e.hi, patch_eps_prime_q=e.patch_hi,
                 eps_smooth_q=e.smooth_hi if smooth > 0 else None)


def robust_stats(e: Extremes) -> Stats:
    """The median and robust sigma of the robust mode."""
    return Stats(eps_prime_median=e.center, eps_prime_sigma=e.scale)


def _mode_stats(mode: str, smooth: float, minmax: Extremes, scaled: Extremes) -> list[Stats]:
    """What a per-video (or per-group) record stores under ``mode``: its min-max extremes
    (``minmax``) in the per-group modes, its percentiles (``scaled``) under video-quantile,
    its median and sigma under robust."""
    kind = MODES[mode]
    parts = []
    if kind.per_group:
        parts.append(extremes_stats(minmax, smooth))
    if kind.per_group and kind.quantile:
        parts.append(quantile_stats(scaled, smooth))
    if kind.robust and not kind.causal:
        parts.append(robust_stats(scaled))
    return parts


def build_corpus(out: Path, force: bool = False, *, smooth: float | None = None,
                 normalize: str | None = None, clip: float | None = None,
                 known: dict[str, TableRecord] | None = None, source: str | None = None,
                 group_by: str | None = None) -> CorpusMeta:
    """Rebuild ``OUT/corpus.parquet`` from the stored per-video tables.

    ``normalize``: a mode of :mod:`cornermine.corpus.registry` (``"corpus"``, min-max over
    every scored frame, is the paper's offline mode); ``known``: table records from
    :func:`cornermine.corpus.inventory.inventory` of the same run, so
    footers already checked are not read again; ``smooth``: seconds
    of causal moving average of eps' for the ``eps_smooth`` column (0 = none);
    ``source``: the stored frame column that eps and eps_smooth normalise (default:
    the corpus' last one, else :data:`DEFAULT_SOURCE`; when a table lacks that column, the
    whole corpus falls back along :data:`SOURCE_FALLBACK` to the paper's eps', with a
    warning for a table scanned before the column existed, and the metadata's
    ``eps_source`` says which was used); ``group_by``: what "each
    video" means in the per-video modes (:mod:`cornermine.corpus.groups`: ``video``,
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
    recover_corpus(out)
    tables = video_tables(out)
    current = current_meta(out)
    kept = current.rebuild_settings() if current is not None else RebuildSettings()
    if current is None and damaged_corpus(out):
        explicit = any(x is not None for x in (smooth, normalize, clip, source, group_by))
        kept = damaged_corpus_settings(out, explicit) or RebuildSettings()
    smooth, mode, clip = resolve_settings(tables, kept, smooth, normalize, clip)
    kind = MODES[mode]
    spec = resolve_group_by(kept, group_by, mode)
    grouped = kind.grouped and not spec.per_video
    source = check_source(source or kept.eps_source_asked or DEFAULT_SOURCE)
    schema = corpus_schema(smooth)
    settings = f"{__version__}:{schema}:{mode}:{smooth!r}:{clip!r}:{source}" + (f":{spec}" if grouped else "")
    digest = tables_digest(tables, settings)
    if (not force and current is not None and current.inputs_digest == digest and current.group_by == str(spec)
            and parts_complete(out / CORPUS_FILE)):
        return current
    asked = source
    robust = mode if kind.robust and not grouped else ""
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
    if robust and not kind.causal:  # per video: a flat video's sigma is at least the corpus' floor
        per = floor_flat_spreads(per)
    check_identity(out, metas, tables)
    chash = check_compatible(metas, tables)
    order = sorted(range(len(tables)), key=lambda i: metas[i].rel_path)
    keys = group_keys(spec, metas) if grouped else [m.video_id for m in metas]
    own, scale_per = per, per
    groups, group_cache, raw_by_group = None, None, {}
    if grouped:  # one Extremes per group, shared by its tables
        from cornermine.corpus.extremes import group_extremes

        by_group, group_cache = group_extremes(tables, per, cache, keys, order, mode, spec, smooth, clip,
                                               source, current.group_cache if current else None)
        if kind.robust and not kind.causal:
            by_group = dict(zip(by_group, floor_flat_spreads(list(by_group.values()))))
        own = [by_group[k] for k in keys]
        raw_by_group = group_minmax(per, keys)
        groups = _group_records(by_group, raw_by_group, keys, mode, smooth)
        scale_per = own
    ext = fold_extremes(list(by_group.values()) if grouped and kind.robust else per)
    scale_ext = ext
    if grouped and mode == "video-quantile":  # own: the group's min-max; scale_per: its percentiles
        own = [raw_by_group[k] for k in keys]
    q = DEFAULT_CLIP if clip is None else clip  # resolve_settings sets clip in the quantile modes
    if mode == "quantile":
        scale_ext = quantile_extremes(tables, ext, q, smooth, source)
    elif mode == "video-quantile" and not grouped:
        scale_per = [quantile_extremes([t], e, q, smooth, source) for t, e in zip(tables, per)]
    first = read_meta(tables[0]) if tables else None
    grid = first["patch_grid"] if first else None
    meta = CorpusMeta(
        cornermine_version=__version__, normalize=mode, clip=clip, smooth=smooth,
        eps_source=source, eps_source_asked=asked, group_by=str(spec), config_hash=chash,
        config=first["config"] if first else None,
        patch_grid=None if grid is None else (grid[0], grid[1]),
        n_videos=len(tables), n_frames=ext.n_frames, n_scored_frames=ext.n_scored, inputs_digest=digest,
        videos=_video_records(metas, order, mode, smooth, own, scale_per, keys if grouped else None),
        groups=groups, group_cache=group_cache, table_cache=cache, extremes_kind=robust,
    )
    meta.add_stats(extremes_stats(ext, smooth), *([quantile_stats(scale_ext, smooth)] if mode == "quantile" else []))
    if ext.n_scored and ext.hi == ext.lo:
        log.warning("every scored frame has the same eps' (%g); eps is 0 everywhere", ext.lo)

    writer = PartsWriter(out, smooth, force=force)
    own_of = (lambda i: own[i]) if kind.robust and not kind.causal else (lambda i: None)
    scale_of = (lambda i: scale_per[i]) if kind.per_group else (lambda i: scale_ext)
    _write_parts(writer, tables, metas, cache, order, keys, smooth, source, kind.causal and grouped,
                 kind.causal, own_of, scale_of)
    writer.commit(meta.to_dict())
    record_settings(out, meta.rebuild_settings().to_dict())
    return meta


def _write_parts(writer: PartsWriter, tables: list[Path], metas: list[TableMeta], records: list[TableRecord],
                 order: list[int], keys: list[str], smooth: float, source: str, chained: bool, causal: bool,
                 own_of: Callable[[int], Extremes | None], scale_of: Callable[[int], Extremes]) -> None:
    """Add every video to ``writer`` in corpus order, writing only the parts whose key
    changed (:func:`cornermine.corpus.parts.part_key`). ``chained`` (robust-causal over
    groups): a part continues the frames of its group's earlier videos, so its key holds
    theirs, and a group with a changed part is read from its first video on for that past."""
    keyed: list[tuple[int, str, bool]] = []
    before: dict[str, str] = {}  # group -> digest of its parts' keys so far
    for i in order:
        g = keys[i]
        key = part_key(records[i].table or tables[i].name, records[i].stat, smooth, source, causal,
                       own_of(i), before.get(g) if chained else None)
        if chained:
            before[g] = hashlib.sha256(f"{before.get(g)}:{key}".encode()).hexdigest()[:16]
        keyed.append((i, key, writer.reusable(metas[i].video_id, key)))
    stale = {keys[i] for i, _, reuse in keyed if not reuse} if chained else set()
    past: dict[str, dict[str, np.ndarray]] = {}  # chained: group -> its last frames so far
    for i, key, reuse in keyed:
        g = keys[i]
        table = None
        if g in stale or not reuse:
            table = level_table(read_video_table(tables[i]), smooth, source, causal, own_of(i),
                                past.setdefault(g, {}) if chained else None)
        writer.add(metas[i].video_id, key, scale_of(i), None if reuse else table)


def _video_records(metas: list[TableMeta], order: list[int], mode: str, smooth: float, own: list[Extremes],
                   scale_per: list[Extremes], keys: list[str] | None) -> list[VideoRecord]:
    """The corpus metadata's ``videos``, in corpus order: source facts, the group (when
    grouped) and the extremes, percentiles or median and sigma the video was normalised
    with (its own, or its group's)."""
    videos = []
    for i in order:
        v = VideoRecord.of_table(metas[i])
        v.add_stats(*_mode_stats(mode, smooth, own[i], scale_per[i]))
        if keys is not None:
            v.group = group_label(keys[i])
        videos.append(v)
    return videos


def _group_records(by_group: dict[str, Extremes], raw: dict[str, Extremes], keys: list[str], mode: str,
                   smooth: float) -> list[GroupRecord]:
    """One record per group: its key, size and the statistics it was normalised with."""
    sizes = Counter(keys)
    records = []
    for key, e in by_group.items():
        g = GroupRecord(group=group_label(key), n_videos=sizes[key], n_frames=e.n_frames, n_scored_frames=e.n_scored)
        g.add_stats(*_mode_stats(mode, smooth, raw[key], e))
        records.append(g)
    return records
