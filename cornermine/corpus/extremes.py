"""The statistics a normalisation scales by: per table (:func:`table_extremes`) and,
under ``--group-by``, per group (:func:`group_extremes`).

Per group: ``video`` / ``video-quantile`` take the group's min and max (or ``clip``-th
percentile); ``robust`` the group's exact median and robust sigma, from one read of each
table when the group has at most :data:`IN_MEMORY_FRAMES` frames, else streamed in flat
memory; ``robust-causal`` one pass over the group's tables in corpus order. A group's
result is cached in the corpus metadata (``group_cache``) under a digest of its members'
file stats and the settings: adding one video re-reads its group only.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from cornermine.corpus.groups import (
    GroupBy,
    causal_standardize_after,
    streaming_spread,
)
from cornermine.corpus.modes import DEFAULT_CLIP, PAPER_SOURCE, smooth_eps_prime
from cornermine.corpus.table_meta import TableRecord
from cornermine.errors import SourceMissing
from cornermine.score import (
    causal_robust_standardize,
    floored_sigma,
    robust_spread,
    robust_standardize,
    sigma_floor,
    streaming_percentile,
)
from cornermine.store.tables import META_KEY, reading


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
    # robust: 1.4826 x MAD of eps' (of the smoothed eps'), 0 when MAD is 0; the scale is
    # then at least the corpus' floor (score.sigma_floor, applied by floor_flat_spreads)
    mad_scale: float = np.nan
    smooth_mad_scale: float = np.nan

    @classmethod
    def from_list(cls, values: Sequence[float]) -> Extremes:
        """The Extremes that :func:`dataclasses.astuple` gave as ``values`` (a cache record)."""
        lo, hi, plo, phi, n_scored, n_frames, *rest = values
        return cls(lo, hi, plo, phi, int(n_scored), int(n_frames), *rest)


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


def float64_values(col: pa.ChunkedArray) -> np.ndarray:
    return np.asarray(col.to_numpy(zero_copy_only=False), dtype=np.float64)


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
    with reading(path), pq.ParquetFile(path) as table:  # one footer read for the check and the read
        if source not in table.schema_arrow.names or source in absent_columns(table.schema_arrow):
            raise SourceMissing(path)
        cols = list(dict.fromkeys(["eps_prime", source, "patch_eps_prime"])) + (["time_s"] if smooth > 0 else [])
        t = table.read(columns=cols)
    plo, phi = _minmax(pc.list_flatten(t["patch_eps_prime"]))
    n = t.num_rows - t["eps_prime"].null_count
    if t[source].null_count > t["eps_prime"].null_count:
        # Only eps_prime_splat is left out by a predictor (one without flow); any other
        # column with nulls where eps' has values is a table from before that column.
        raise SourceMissing(path, computed=source not in PREDICTOR_COLUMNS)
    raw = float64_values(t[source])
    smoothed = smooth_eps_prime(raw, float64_values(t["time_s"]), smooth) if smooth > 0 else None
    if not robust:
        lo, hi = _minmax(t[source])
        slo, shi = nan_range(smoothed) if smoothed is not None else (np.nan, np.nan)
        return Extremes(lo, hi, plo, phi, n, t.num_rows, slo, shi)
    if robust == "robust-causal":
        lo, hi = nan_range(causal_robust_standardize(raw))
        slo, shi = nan_range(causal_robust_standardize(smoothed)) if smoothed is not None else (np.nan, np.nan)
        return Extremes(lo, hi, plo, phi, n, t.num_rows, slo, shi)
    c, m, s = robust_spread(raw)
    lo, hi = nan_range(robust_standardize(raw, c, s))
    sc = sm = ss = slo = shi = np.nan
    if smoothed is not None:
        sc, sm, ss = robust_spread(smoothed)
        slo, shi = nan_range(robust_standardize(smoothed, sc, ss))
    return Extremes(lo, hi, plo, phi, n, t.num_rows, slo, shi, c, s, sc, ss, m, sm)


def floor_flat_spreads(per: list[Extremes]) -> list[Extremes]:
    """Robust Extremes (of videos or groups) with the scale of each whose MAD is 0 raised
    to the corpus' floor (:func:`score.sigma_floor` of all their MAD sigmas), and its
    standardised extremes rescaled to match: lo' = lo x scale / floor, as lo = (min - center)
    / scale. Extremes without a MAD sigma (NaN) are left as they are."""
    floor = sigma_floor(np.array([e.mad_scale for e in per]))
    smooth_floor = sigma_floor(np.array([e.smooth_mad_scale for e in per]))
    out = []
    for e in per:
        s = floored_sigma(e.mad_scale, e.scale, floor)
        ss = floored_sigma(e.smooth_mad_scale, e.smooth_scale, smooth_floor)
        if s != e.scale:
            e = dataclasses.replace(e, lo=e.lo * e.scale / s, hi=e.hi * e.scale / s, scale=s)
        if ss != e.smooth_scale:
            e = dataclasses.replace(e, smooth_lo=e.smooth_lo * e.smooth_scale / ss,
                                    smooth_hi=e.smooth_hi * e.smooth_scale / ss, smooth_scale=ss)
        out.append(e)
    return out


PREDICTOR_COLUMNS = ("eps_prime_splat",)  # stored only by predictors that compute flow


def _read(path: Path, columns: list[str]) -> pa.Table:
    with reading(path):
        return pq.read_table(path, columns=columns)


def absent_columns(schema: pa.Schema) -> list[str]:
    """Columns a table holds as nulls because the version that scanned it did not
    write them (recorded when it was rewritten, :func:`cornermine.store.tables.rewrite_table`)."""
    md = schema.metadata or {}
    try:
        return list(json.loads(md[META_KEY]).get("absent_columns") or []) if META_KEY in md else []
    except ValueError:
        return []


def fold_extremes(parts: list[Extremes]) -> Extremes:
    """The extremes of the union of tables."""
    lo, hi = combine_extremes([(e.lo, e.hi) for e in parts])
    plo, phi = combine_extremes([(e.patch_lo, e.patch_hi) for e in parts])
    slo, shi = combine_extremes([(e.smooth_lo, e.smooth_hi) for e in parts])
    return Extremes(lo, hi, plo, phi, sum(e.n_scored for e in parts),
                    sum(e.n_frames for e in parts), slo, shi)


def column_chunks(tables: list[Path], column: str, smooth: float = 0.0, source: str = PAPER_SOURCE
                  ) -> Callable[[], Iterator[np.ndarray]]:
    """One pass over a float column of every table, as ``score.kth_values`` wants it:
    a score column, ``patch_eps_prime`` (flattened) or ``eps_smooth`` (computed from
    ``source``)."""
    def chunks() -> Iterator[np.ndarray]:
        for p in tables:
            if column == "eps_smooth":
                t = _read(p, [source, "time_s"])
                yield smooth_eps_prime(float64_values(t[source]), float64_values(t["time_s"]), smooth)
            elif column == "patch_eps_prime":
                yield float64_values(pc.list_flatten(_read(p, [column])[column]))
            else:
                yield float64_values(_read(p, [column])[column])
    return chunks


def quantile_extremes(tables: list[Path], ext: Extremes, clip: float, smooth: float,
                      source: str = PAPER_SOURCE) -> Extremes:
    """``ext`` with each upper end replaced by the ``clip``-th percentile over ``tables``."""
    def pct(column: str) -> float:
        return streaming_percentile(column_chunks(tables, column, smooth, source), clip)

    return dataclasses.replace(
        ext, hi=pct(source), patch_hi=pct("patch_eps_prime"),
        smooth_hi=pct("eps_smooth") if smooth > 0 else ext.smooth_hi)


def group_minmax(per: list[Extremes], keys: list[str]) -> dict[str, Extremes]:
    """group -> the raw extremes of its tables."""
    members: dict[str, list[Extremes]] = {}
    for e, k in zip(per, keys):
        members.setdefault(k, []).append(e)
    return {k: fold_extremes(v) for k, v in members.items()}


IN_MEMORY_FRAMES = 1 << 21  # a group's frames held at once for its median (2 x 16 MiB); larger: streamed


def members_by_group(keys: list[str], order: list[int]) -> dict[str, list[int]]:
    """group -> indices of its tables, in corpus order (``order``)."""
    out: dict[str, list[int]] = {}
    for i in order:
        out.setdefault(keys[i], []).append(i)
    return out


def _digest(settings: str, records: list[TableRecord], idx: list[int]) -> str:
    blob = json.dumps([settings] + [[records[i].table, records[i].stat] for i in idx])
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def group_extremes(tables: list[Path], per: list[Extremes], records: list[TableRecord], keys: list[str],
                   order: list[int], mode: str, spec: GroupBy, smooth: float, clip: float | None, source: str,
                   group_cache: list[dict[str, Any]] | None) -> tuple[dict[str, Extremes], list[dict[str, Any]]]:
    """({group: Extremes}, cache records) for every group of ``tables``.

    per: the tables' raw (not standardised) Extremes; records: their cache records
    (``table``, ``stat``) from :func:`cornermine.corpus.inventory.table_facts`; keys: each table's
    group; order: the corpus order of the tables; group_cache: the last corpus' records
    ({group, digest, extremes}), reused where a group's tables and settings are unchanged.
    """
    settings = f"{mode}:{spec}:{smooth!r}:{clip!r}:{source}"
    cached = {c["group"]: c for c in group_cache or []}
    width = len(dataclasses.fields(Extremes))
    out, cache = {}, []
    for key, idx in members_by_group(keys, order).items():
        digest = _digest(settings, records, idx)
        hit = cached.get(key)
        if hit and hit["digest"] == digest and len(hit["extremes"]) == width:
            ext = Extremes(*hit["extremes"])
        else:
            ext = one_group(mode, [tables[i] for i in idx], [per[i] for i in idx], smooth, clip, source)
        out[key] = ext
        cache.append({"group": key, "digest": digest, "extremes": list(dataclasses.astuple(ext))})
    return out, cache


def one_group(mode: str, paths: list[Path], per: list[Extremes], smooth: float, clip: float | None,
              source: str) -> Extremes:
    """The Extremes that every table of one group is normalised with."""
    ext = fold_extremes(per)
    if mode == "video":
        return ext
    if mode == "video-quantile":
        return quantile_extremes(paths, ext, DEFAULT_CLIP if clip is None else clip, smooth, source)
    if mode == "robust-causal":
        return _causal_extremes(ext, paths, smooth, source)
    (c, m, s), (sc, sm, ss) = _center_scale(paths, ext.n_frames, smooth, source)
    return dataclasses.replace(ext, lo=(ext.lo - c) / s, hi=(ext.hi - c) / s,
                               smooth_lo=(ext.smooth_lo - sc) / ss, smooth_hi=(ext.smooth_hi - sc) / ss,
                               center=c, scale=s, smooth_center=sc, smooth_scale=ss,
                               mad_scale=m, smooth_mad_scale=sm)


Spread = tuple[float, float, float]  # (median, MAD sigma, robust sigma): score.robust_spread
NO_SPREAD: Spread = (np.nan, np.nan, np.nan)


def _center_scale(paths: list[Path], n_frames: int, smooth: float, source: str) -> tuple[Spread, Spread]:
    """The spread of a group's eps source and of its smoothed series (NaN without
    smoothing): exact either way, in memory for a small group, streamed otherwise."""
    if n_frames > IN_MEMORY_FRAMES:
        spread = streaming_spread(column_chunks(paths, source, smooth, source))
        smooth_spread = (streaming_spread(column_chunks(paths, "eps_smooth", smooth, source)) if smooth > 0
                         else NO_SPREAD)
        return spread, smooth_spread
    raw, smoothed = [], []
    for p in paths:
        t = _read(p, list(dict.fromkeys([source, "time_s"])))
        v = t[source].to_numpy(zero_copy_only=False).astype(np.float64)
        raw.append(v)
        if smooth > 0:
            smoothed.append(smooth_eps_prime(v, t["time_s"].to_numpy().astype(np.float64), smooth))
    spread = robust_spread(np.concatenate(raw or [np.empty(0)]))
    return spread, robust_spread(np.concatenate(smoothed)) if smooth > 0 else NO_SPREAD


def _causal_extremes(ext: Extremes, paths: list[Path], smooth: float, source: str) -> Extremes:
    """``ext`` with the frame (and smoothed) extremes of the group's causal standardised values."""
    past, past_s = np.empty(0), np.empty(0)
    lo = hi = slo = shi = np.nan
    for p in paths:
        t = _read(p, list(dict.fromkeys([source, "time_s"])))
        raw = t[source].to_numpy(zero_copy_only=False).astype(np.float64)
        z, past = causal_standardize_after(past, raw)
        lo, hi = combine_extremes([(lo, hi), nan_range(z)])
        if smooth > 0:
            s = smooth_eps_prime(raw, t["time_s"].to_numpy().astype(np.float64), smooth)
            zs, past_s = causal_standardize_after(past_s, s)
            slo, shi = combine_extremes([(slo, shi), nan_range(zs)])
    return dataclasses.replace(ext, lo=lo, hi=hi, smooth_lo=slo, smooth_hi=shi)
