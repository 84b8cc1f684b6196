"""Normalisation modes (paper eq. 7 and cornermine's alternatives), their defaults, and
the arithmetic that needs no file: smoothing, names, and ``normalize_by_group``.

``corpus`` is the paper's: eps = (eps' - min) / (max - min) over every scored frame.
``video`` takes the extremes within each video; ``robust`` first standardises each video
by its median and robust sigma; ``robust-causal`` by those of the frames before each
frame; ``quantile`` / ``video-quantile`` map the ``clip``-th percentile to 1 and clip.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from cornermine.corpus.groups import (
    DEFAULT_GROUP_BY,
    finite_range,
)
from cornermine.corpus.registry import (
    GROUPED_MODES,
    LEGACY_NORMALIZE,
    MODES,
    NORMALIZE_MODES,
    PAPER_NORMALIZE,
    QUANTILE_MODES,
)
from cornermine.errors import UsageError
from cornermine.score import (
    causal_moving_average,
    causal_robust_standardize,
    floored_sigma,
    minmax_normalize,
    quantile_normalize,
    robust_spread,
    robust_standardize,
    sigma_floor,
)

if TYPE_CHECKING:
    import pyarrow as pa

DEFAULT_CLIP = 99.0  # percentile mapped to 1 by the quantile modes
PAPER_SOURCE = "eps_prime"  # eq. 6, the paper's eps'; always stored
# Defaults chosen from bench/synthetic_corner_cases.py (docs/benchmarks.md, "Defaults"), named in every
# report where they are not the paper's (:func:`not_the_papers`).
DEFAULT_SOURCE = "eps_prime_splat"  # the stored column that eps and eps_smooth normalise
# Where a table lacks a source (scanned before it existed, or a predictor that does not
# compute it), the whole corpus falls back along this chain, ending at the paper's eps'.
SOURCE_FALLBACK = {"eps_fused": "eps_prime_splat", "eps_prime_splat": "eps_prime_exposure"}
DEFAULT_SMOOTH = 0.12  # seconds of eps_smooth in a new corpus (3 frames at 25 fps)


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


def check_source(source: str) -> str:
    """``source`` if it is a stored per-frame score column; else a UsageError listing them."""
    from cornermine.store.tables import FLOAT_SCORE_COLUMNS

    allowed = [c for c in FLOAT_SCORE_COLUMNS if c.startswith("eps_prime") or c in (
        "mse", "mse_blur", "sse_rel", "sse_rel_blur", "sem_js", "obj_max", "obj_sum", "ego_shock",
        "feat_err", "eps_fused")]
    if source not in allowed:
        raise UsageError(f"--eps-source must be one of {', '.join(allowed)}, got {source!r}")
    return source


def corpus_schema(smooth: float = 0.0) -> pa.Schema:
    """The corpus columns: the video columns, eps, patch_eps, eps_smooth when smoothing,
    ``ego`` (the ego-motion shock in [0, 1), :func:`cornermine.cues.ego.shock_level`),
    ``ego_stop`` (:func:`cornermine.cues.ego.stop_level`) and ``eps_ego`` (the default ranking,
    :func:`cornermine.cues.fuse.ego_score`)."""
    import pyarrow as pa  # here: the modes' names and arithmetic are read without Parquet

    from cornermine.store.tables import VIDEO_SCHEMA

    schema = VIDEO_SCHEMA.append(pa.field("eps", pa.float64())).append(
        pa.field("patch_eps", pa.list_(pa.float32())))
    if smooth > 0:
        schema = schema.append(pa.field("eps_smooth", pa.float64()))
    return (schema.append(pa.field("ego", pa.float64())).append(pa.field("ego_stop", pa.float64()))
            .append(pa.field("eps_ego", pa.float64())))


def check_clip(mode: str, clip: float | None, kept: float | None = None) -> float | None:
    """The ``--clip`` percentile a build (``normalize``) or an evaluation under ``mode``
    uses: the quantile modes take ``clip``, else ``kept`` (the corpus' last), else
    :data:`DEFAULT_CLIP`; the other modes take none, and a ``clip`` given for one of
    them is a UsageError, for every command alike."""
    if MODES[check_mode(mode)].quantile:
        q = float(clip if clip is not None else kept or DEFAULT_CLIP)
        if not (0.0 < q <= 100.0):
            raise UsageError(f"--clip must be a percentile in (0, 100], got {q:g}")
        return q
    if clip is not None:
        raise UsageError("--clip needs --normalize quantile or video-quantile")
    return None


def normalize_name(mode: str | None, clip: float | None = None, group_by: str | None = None) -> str:
    """The mode as reports name it: ``quantile (99th percentile)``, ``robust, grouped by
    folder`` (a ``group_by`` other than video, in a mode that groups), or just the mode."""
    mode = mode or LEGACY_NORMALIZE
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
    if (normalize or LEGACY_NORMALIZE) != PAPER_NORMALIZE:
        out.append(f"normalize {normalize_name(normalize, clip, group_by)} (the paper: corpus min-max)")
    if smooth and smooth > 0:
        out.append(f"causal moving average over {smooth:g} s (the paper: none)")
    return out


def check_mode(mode: str) -> str:
    """``mode`` if it is a normalisation mode; else a UsageError listing them."""
    if mode not in NORMALIZE_MODES:
        raise UsageError(f"--normalize must be one of {', '.join(NORMALIZE_MODES)}, got {mode!r}")
    return mode


def normalize_by_group(values: np.ndarray, groups: np.ndarray, mode: str,
                       clip: float = DEFAULT_CLIP) -> np.ndarray:
    """Normalise (N,) values as ``cornermine normalize --normalize MODE`` does, with
    ``groups`` (N,) the group key of each value (the video, or its ``--group-by`` group).

    ``corpus``: min-max over all values; ``quantile``: the ``clip``-th percentile maps
    to 1, clipped above. ``video`` / ``video-quantile``: the same within each group.
    ``robust``: each group standardised by its median and robust sigma
    (:func:`score.robust_spread`; a group whose MAD is 0 by at least the groups' floor,
    :func:`score.sigma_floor`), then min-max over all; ``robust-causal``: each
    value by the 750 values before it *in its group*, in the order given (a group's
    videos one after the other, each in frame order). NaN stays NaN.
    """
    import pandas as pd  # pd.unique: the groups in order of first appearance

    v = np.asarray(values, dtype=np.float64)
    groups = np.asarray(groups)
    kind = MODES[check_mode(mode)]
    scale = quantile_normalize if kind.quantile else minmax_normalize
    percentile = clip if kind.quantile else None
    if not kind.grouped:
        return scale(v, *finite_range(v, percentile))
    out = np.empty_like(v)
    keys = pd.unique(groups)
    spreads = {key: robust_spread(v[groups == key]) for key in keys} if kind.robust and not kind.causal else {}
    floor = sigma_floor(np.array([m for _, m, _ in spreads.values()]))  # for groups whose MAD is 0
    for key in keys:
        sel = groups == key
        if kind.causal:
            out[sel] = causal_robust_standardize(v[sel])
        elif kind.robust:
            center, mad_sigma, sigma = spreads[key]
            out[sel] = robust_standardize(v[sel], center, floored_sigma(mad_sigma, sigma, floor))
        else:
            out[sel] = scale(v[sel], *finite_range(v[sel], percentile))
    return minmax_normalize(out, *finite_range(out)) if kind.robust else out
