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
``group_by`` (:mod:`cornermine.corpus.groups`) widens "each video" in the per-video modes
to a group of videos (a folder, the first N folders, a regex key), whose statistics
:mod:`cornermine.corpus.extremes` computes.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections import Counter
from pathlib import Path

import numpy as np
import pyarrow as pa

from cornermine.config import NON_SCORING_FIELDS
from cornermine.corpus.extremes import (
    Extremes,
    float64_values,
    fold_extremes,
    group_minmax,
    quantile_extremes,
    table_extremes,
)
from cornermine.corpus.groups import (
    DEFAULT_GROUP_BY,
    GROUPED_MODES,
    GroupBy,
    causal_standardize_after,
    check_group_by,
    group_keys,
    group_label,
    parse_group_by,
)
from cornermine.corpus.modes import (
    DEFAULT_CLIP,
    DEFAULT_NORMALIZE,
    DEFAULT_SMOOTH,
    DEFAULT_SOURCE,
    PAPER_SOURCE,
    QUANTILE_MODES,
    ROBUST_MODES,
    SOURCE_FALLBACK,
    CorpusSettings,
    check_mode,
    check_source,
    corpus_schema,
    smooth_eps_prime,
)
from cornermine.corpus.read import current_meta, damaged_corpus, damaged_corpus_settings
from cornermine.cues.ego import shock_level
from cornermine.errors import LegacyLayoutError, SourceMissing, StoreError, UsageError
from cornermine.score import (
    causal_robust_standardize,
    minmax_normalize,
    quantile_normalize,
    robust_standardize,
)
from cornermine.store.index import tables_digest
from cornermine.store.layout import CORPUS_FILE
from cornermine.store.runs import record_settings
from cornermine.store.tables import (
    check_video_table,
    read_meta,
    read_video_table,
    video_tables,
    with_meta,
    write_batches_atomic,
)
from cornermine.version import __version__
from cornermine.video.identity import content_id

log = logging.getLogger(__name__)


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
    eps_prime = float64_values(table[source])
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
        s = smooth_eps_prime(eps_prime, float64_values(table["time_s"]), smooth)
        if causal:
            s = _causal(s, past, "smooth")
        elif own is not None:
            s = robust_standardize(s, own.smooth_center, own.smooth_scale)
        s = scale(s, ext.smooth_lo, ext.smooth_hi)
        table = table.append_column("eps_smooth", pa.array(s, pa.float64(), from_pandas=True))
    ego = shock_level(float64_values(table["ego_shock"]))
    return table.append_column("ego", pa.array(ego, pa.float64(), from_pandas=True))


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
    but ``mode`` does not, :func:`cornermine.corpus.groups.check_group_by`), else the corpus' last one,
    else :data:`cornermine.corpus.groups.DEFAULT_GROUP_BY`. A kept grouping is stored even where ``mode``
    does not use it, so that a later per-group mode finds it again."""
    if group_by is not None:
        return check_group_by(group_by, mode)
    return parse_group_by(current.get("group_by") or DEFAULT_GROUP_BY)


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
                 and CorpusSettings.of(current).eps_source == source)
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
    tables = video_tables(out)
    current = current_meta(out)
    if not current and damaged_corpus(out):
        explicit = any(x is not None for x in (smooth, normalize, clip, source, group_by))
        current = damaged_corpus_settings(out, explicit)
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
        from cornermine.corpus.extremes import group_extremes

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
    record_settings(out, meta)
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
