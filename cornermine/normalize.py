"""Corpus normalisation (paper eq. 7): eps = (eps' - min) / (max - min) over T.

T is every scored frame of every video table in OUT. ``build_corpus`` reads
the stored eps' (no model runs), checks that all tables were made with one
configuration, and writes ``corpus.parquet`` in two streaming passes: one for
the extremes, one to write. The arithmetic is :func:`score.minmax_normalize`.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from . import __version__
from .errors import StoreError
from .score import minmax_normalize
from .store import (
    CORPUS_FILE, VIDEO_SCHEMA, read_meta, tables_digest, video_tables, with_meta,
    write_batches_atomic,
)

log = logging.getLogger(__name__)

CORPUS_SCHEMA = VIDEO_SCHEMA.append(pa.field("eps", pa.float64())).append(
    pa.field("patch_eps", pa.list_(pa.float32()))
)


@dataclass(frozen=True)
class Extremes:
    """min/max of eps' over frames, and of patch eps' over all patches; NaN if none."""

    lo: float
    hi: float
    patch_lo: float
    patch_hi: float
    n_scored: int
    n_frames: int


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


def check_compatible(metas: list[dict], paths: list[Path]) -> str | None:
    """The one config hash shared by all tables; StoreError if they differ."""
    hashes = {m["config_hash"] for m in metas}
    if len(hashes) > 1:
        first = metas[0]
        odd = next(i for i, m in enumerate(metas) if m["config_hash"] != first["config_hash"])
        a, b = first["config"], metas[odd]["config"]
        diff = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k) and k not in ("batch", "device"))
        raise StoreError(
            f"cannot normalise tables made with different configurations together: "
            f"{paths[0].name} and {paths[odd].name} differ in {', '.join(diff) or 'config'}; "
            "rescan them with one configuration or use separate --out folders"
        )
    return hashes.pop() if hashes else None


def corpus_extremes(tables: list[Path]) -> Extremes:
    frame_pairs, patch_pairs, n, total = [], [], 0, 0
    for p in tables:
        t = pq.read_table(p, columns=["eps_prime", "patch_eps_prime"])
        frame_pairs.append(_minmax(t["eps_prime"]))
        patch_pairs.append(_minmax(pc.list_flatten(t["patch_eps_prime"])))
        n += t.num_rows - t["eps_prime"].null_count
        total += t.num_rows
    lo, hi = combine_extremes(frame_pairs)
    plo, phi = combine_extremes(patch_pairs)
    return Extremes(lo, hi, plo, phi, n, total)


def normalize_table(table: pa.Table, ext: Extremes) -> pa.Table:
    """Append ``eps`` and ``patch_eps`` to one video table."""
    eps_prime = table["eps_prime"].to_numpy(zero_copy_only=False)
    eps = minmax_normalize(np.asarray(eps_prime, dtype=np.float64), ext.lo, ext.hi)
    patches = table["patch_eps_prime"].combine_chunks()
    flat = np.asarray(patches.flatten().to_numpy(zero_copy_only=False), dtype=np.float64)
    flat_eps = minmax_normalize(flat, ext.patch_lo, ext.patch_hi).astype(np.float32)
    patch_eps = pa.ListArray.from_arrays(patches.offsets, pa.array(flat_eps, pa.float32()),
                                         mask=patches.is_null())
    eps_arr = pa.array(eps, pa.float64(), from_pandas=True)
    return table.append_column("eps", eps_arr).append_column("patch_eps", patch_eps)


def build_corpus(out: Path, force: bool = False) -> dict:
    """Rebuild ``OUT/corpus.parquet`` from the stored per-video tables.

    Returns the corpus metadata (also stored in the file): the extremes,
    counts, configuration and the list of videos with their source facts.
    When no table was added, removed or rewritten since the last build (the
    ``inputs_digest`` in the corpus metadata), the corpus is left as it is
    unless ``force``.
    """
    out = Path(out)
    tables = video_tables(out)
    digest = tables_digest(tables, f"{__version__}:{CORPUS_SCHEMA}")
    if not force and (out / CORPUS_FILE).exists():
        try:
            current = read_meta(out / CORPUS_FILE)
        except StoreError:
            current = {}
        if current.get("inputs_digest") == digest:
            return current
    metas = [read_meta(p) for p in tables]
    chash = check_compatible(metas, tables)
    ext = corpus_extremes(tables)
    order = sorted(range(len(tables)), key=lambda i: metas[i]["rel_path"])
    meta = {
        "cornermine_version": __version__,
        "normalize": "corpus",
        "config_hash": chash,
        "config": metas[0]["config"] if metas else None,
        "patch_grid": metas[0]["patch_grid"] if metas else None,
        "eps_prime_min": ext.lo, "eps_prime_max": ext.hi,
        "patch_eps_prime_min": ext.patch_lo, "patch_eps_prime_max": ext.patch_hi,
        "n_videos": len(tables), "n_frames": ext.n_frames, "n_scored_frames": ext.n_scored,
        "inputs_digest": digest,
        "videos": [{k: metas[i][k] for k in ("video_id", "path", "rel_path", "kind", "source")}
                   for i in order],
    }
    if ext.n_scored and ext.hi == ext.lo:
        log.warning("every scored frame has the same eps' (%g); eps is 0 everywhere", ext.lo)

    def batches():
        for i in order:
            t = pq.read_table(tables[i], schema=VIDEO_SCHEMA)
            yield normalize_table(t, ext)

    write_batches_atomic(with_meta(CORPUS_SCHEMA, meta), batches(), out / CORPUS_FILE)
    return meta
