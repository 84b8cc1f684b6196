"""Order statistics and percentiles over data read in chunks, in flat memory."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable

import numpy as np

Chunks = Callable[[], Iterable[np.ndarray]]  # returns a fresh iterable of 1-D arrays per call


def kth_values(chunks: Chunks, ranks: tuple[int, ...], bins: int = 4096, max_exact: int = 1 << 20
               ) -> list[float]:
    """The order statistics ``ranks`` (0-based, ascending) of the finite values of ``chunks``.

    ``chunks()`` returns a fresh iterable of 1-D float arrays each time it is
    called (one pass over the data). Memory stays flat in the data size:
    histogram passes narrow a value range [a, b) that holds every wanted rank
    until at most ``max_exact`` values remain, which are then sorted.
    """
    ranks = tuple(sorted(ranks))
    lo, hi, n = math.inf, -math.inf, 0
    for c in chunks():
        f = np.asarray(c, dtype=np.float64)
        f = f[np.isfinite(f)]
        if len(f):
            lo, hi, n = min(lo, float(f.min())), max(hi, float(f.max())), n + len(f)
    if n == 0:
        return [math.nan] * len(ranks)
    a, b, closed, below, inside = lo, hi, True, 0, n

    def in_range(f: np.ndarray) -> np.ndarray:
        return f[(f >= a) & ((f <= b) if closed else (f < b))]

    while inside > max_exact and b > a:
        edges = np.linspace(a, b, bins + 1)
        counts = np.zeros(bins, dtype=np.int64)
        for c in chunks():
            f = np.asarray(c, dtype=np.float64)
            f = in_range(f[np.isfinite(f)])
            idx = np.clip(np.searchsorted(edges, f, side="right") - 1, 0, bins - 1)
            counts += np.bincount(idx, minlength=bins)
        cum = below + np.cumsum(counts)
        j0 = int(np.searchsorted(cum, ranks[0], side="right"))
        j1 = int(np.searchsorted(cum, ranks[-1], side="right"))
        below = below + (int(cum[j0 - 1] - below) if j0 > 0 else 0)
        inside = int(cum[j1] - below)
        closed = closed and j1 == bins - 1
        a, b = float(edges[j0]), float(edges[j1 + 1])
    vals = np.sort(np.concatenate([in_range(np.asarray(c, np.float64)) for c in chunks()] or [np.empty(0)]))
    if len(vals) == 0:  # the range shrank below float resolution: one value
        return [a] * len(ranks)
    return [float(vals[min(max(r - below, 0), len(vals) - 1)]) for r in ranks]


def streaming_percentile(chunks: Chunks, q: float) -> float:
    """The Q-th percentile (0..100, numpy's linear rule) of the finite values of ``chunks``
    (see :func:`kth_values`); NaN when there are none."""
    n = sum(int(np.isfinite(np.asarray(c, dtype=np.float64)).sum()) for c in chunks())
    if n == 0:
        return math.nan
    pos = q / 100.0 * (n - 1)
    k0 = int(math.floor(pos))
    k1 = min(k0 + 1, n - 1)
    v0, v1 = kth_values(chunks, (k0, k1))
    return v0 + (v1 - v0) * (pos - k0)
