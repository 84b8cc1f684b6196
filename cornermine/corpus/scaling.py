"""One video table normalised: eps, patch_eps, eps_smooth, ego, ego_stop and eps_ego appended to its
stored columns, scaled by the statistics a corpus build chose for it (paper eq. 7 and
the modes of :mod:`cornermine.corpus.registry`).
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa

from cornermine.corpus.extremes import Extremes, float64_values
from cornermine.corpus.groups import causal_standardize_after
from cornermine.corpus.modes import PAPER_SOURCE, smooth_eps_prime
from cornermine.cues.ego import shock_level, stop_level
from cornermine.cues.fuse import ego_score
from cornermine.score import (
    causal_robust_standardize,
    minmax_normalize,
    quantile_normalize,
    robust_standardize,
)


def normalize_table(table: pa.Table, ext: Extremes, smooth: float = 0.0, clip: bool = False,
                    own: Extremes | None = None, causal: bool = False,
                    source: str = PAPER_SOURCE, past: dict[str, np.ndarray] | None = None) -> pa.Table:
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
    table = table.append_column("ego", pa.array(ego, pa.float64(), from_pandas=True))
    stop = stop_level(float64_values(table["ego_motion"]))
    table = table.append_column("ego_stop", pa.array(stop, pa.float64(), from_pandas=True))
    ranked = float64_values(table["eps_smooth" if smooth > 0 else "eps"])
    return table.append_column("eps_ego", pa.array(ego_score(ranked, stop), pa.float64(), from_pandas=True))


def _causal(values: np.ndarray, past: dict[str, np.ndarray] | None, name: str) -> np.ndarray:
    """Causal robust standardisation of one video, continuing ``past[name]`` if given."""
    if past is None:
        return causal_robust_standardize(values)
    z, past[name] = causal_standardize_after(past.get(name, np.empty(0)), values)
    return z
