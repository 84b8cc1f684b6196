"""The per-group statistics of a corpus build under ``--group-by`` (not ``video``).

:func:`normalization.build_corpus` calls :func:`group_extremes` once per build: for
each group of video tables it returns one :class:`normalization.Extremes` that every
table of the group is then normalised with, as a table is under per-video modes.

* ``video`` / ``video-quantile``: the group's min and max (or ``clip``-th percentile),
  from the tables' own extremes (and a streamed percentile);
* ``robust``: the group's exact median and robust sigma of the eps source (and of its
  smoothed series): from one read of each table when the group has at most
  :data:`IN_MEMORY_FRAMES` frames, else streamed over its tables in flat memory
  (:func:`grouping.streaming_center_scale`, a few passes); standardising is monotone,
  so the group's standardised extremes follow from its raw ones;
* ``robust-causal``: one pass over the group's tables in corpus order (``rel_path``),
  each frame standardised by the 750 frames before it in the *group*, so a video's
  first frames are compared with the end of the group's previous video.

A group's result is cached in the corpus metadata (``group_cache``) under a digest
of its members' file stats and the settings: adding one video re-reads its group only.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from .grouping import GroupBy, causal_standardize_after, streaming_center_scale
from .score import robust_center_scale
from .normalization import (
    Extremes, nan_range, column_chunks, combine_extremes, fold_extremes, quantile_extremes, smooth_eps_prime,
)


IN_MEMORY_FRAMES = 1 << 21  # a group's frames held at once for its median (2 x 16 MiB); larger: streamed


def members_by_group(keys: list[str], order: list[int]) -> dict[str, list[int]]:
    """group -> indices of its tables, in corpus order (``order``)."""
    out: dict[str, list[int]] = {}
    for i in order:
        out.setdefault(keys[i], []).append(i)
    return out


def _digest(settings: str, records: list[dict], idx: list[int]) -> str:
    blob = json.dumps([settings] + [[records[i]["table"], records[i]["stat"]] for i in idx])
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def group_extremes(tables: list[Path], per: list[Extremes], records: list[dict], keys: list[str], order: list[int],
                   mode: str, spec: GroupBy, smooth: float, clip: float | None, source: str,
                   current: dict) -> tuple[dict[str, Extremes], list[dict]]:
    """({group: Extremes}, cache records) for every group of ``tables``.

    per: the tables' raw (not standardised) Extremes; records: their cache records
    (``table``, ``stat``) from :func:`normalization.table_facts`; keys: each table's
    group; order: the corpus order of the tables.
    """
    settings = f"{mode}:{spec}:{smooth!r}:{clip!r}:{source}"
    cached = {c["group"]: c for c in current.get("group_cache", [])}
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
        return quantile_extremes(paths, ext, clip, smooth, source)
    if mode == "robust-causal":
        return _causal_extremes(ext, paths, smooth, source)
    c, s, sc, ss = _center_scale(paths, ext.n_frames, smooth, source)
    return dataclasses.replace(ext, lo=(ext.lo - c) / s, hi=(ext.hi - c) / s,
                               smooth_lo=(ext.smooth_lo - sc) / ss, smooth_hi=(ext.smooth_hi - sc) / ss,
                               center=c, scale=s, smooth_center=sc, smooth_scale=ss)


def _center_scale(paths: list[Path], n_frames: int, smooth: float, source: str
                  ) -> tuple[float, float, float, float]:
    """(median, sigma) of a group's eps source and of its smoothed series (NaN, NaN
    without smoothing): exact either way, in memory for a small group, streamed otherwise."""
    if n_frames > IN_MEMORY_FRAMES:
        c, s = streaming_center_scale(column_chunks(paths, source, smooth, source))
        sc, ss = (streaming_center_scale(column_chunks(paths, "eps_smooth", smooth, source)) if smooth > 0
                  else (np.nan, np.nan))
        return c, s, sc, ss
    raw, smoothed = [], []
    for p in paths:
        t = pq.read_table(p, columns=list(dict.fromkeys([source, "time_s"])))
        v = t[source].to_numpy(zero_copy_only=False).astype(np.float64)
        raw.append(v)
        if smooth > 0:
            smoothed.append(smooth_eps_prime(v, t["time_s"].to_numpy().astype(np.float64), smooth))
    c, s = robust_center_scale(np.concatenate(raw or [np.empty(0)]))
    sc, ss = robust_center_scale(np.concatenate(smoothed)) if smooth > 0 else (np.nan, np.nan)
    return c, s, sc, ss


def _causal_extremes(ext: Extremes, paths: list[Path], smooth: float, source: str) -> Extremes:
    """``ext`` with the frame (and smoothed) extremes of the group's causal standardised values."""
    past, past_s = np.empty(0), np.empty(0)
    lo = hi = slo = shi = np.nan
    for p in paths:
        t = pq.read_table(p, columns=list(dict.fromkeys([source, "time_s"])))
        raw = t[source].to_numpy(zero_copy_only=False).astype(np.float64)
        z, past = causal_standardize_after(past, raw)
        lo, hi = combine_extremes([(lo, hi), nan_range(z)])
        if smooth > 0:
            s = smooth_eps_prime(raw, t["time_s"].to_numpy().astype(np.float64), smooth)
            zs, past_s = causal_standardize_after(past_s, s)
            slo, shi = combine_extremes([(slo, shi), nan_range(zs)])
    return dataclasses.replace(ext, lo=lo, hi=hi, smooth_lo=slo, smooth_hi=shi)

