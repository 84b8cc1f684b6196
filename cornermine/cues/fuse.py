"""The combined score: one number per frame from the pixel, object and semantic columns.

Each ingredient is first put on its video's own scale, the robust z-score
(v - median) / robust sigma of :func:`cornermine.score.robust_center_scale`, because the
columns have unrelated units (grey levels squared, weighted 1 - IoU, bits). Only the part of a
z-score above 0 counts: a column that finds a frame unusually *quiet* must not cancel one that
finds it unusually surprising. The combined score is the weighted sum of those parts.
No I/O; every array is one video's (N,) frames in order, NaN where a frame is unscored.
"""

from __future__ import annotations

import numpy as np

from cornermine.score import robust_center_scale, robust_standardize


def positive_robust_z(values: np.ndarray, low: float = 0.0, high: float = np.inf) -> np.ndarray:
    """(N,) (v - median) / robust sigma over the finite values of one video, clipped to
    [low, high] (default: its positive part); NaN stays NaN."""
    v = np.asarray(values, dtype=np.float64)
    center, scale = robust_center_scale(v)
    if not np.isfinite(center):
        return np.full(len(v), np.nan)
    return np.clip(robust_standardize(v, center, scale), low, high)


def fuse(columns: dict[str, np.ndarray], weights: dict[str, float], low: float = 0.0,
         high: float = np.inf) -> np.ndarray:
    """(N,) sum over ``weights`` of weight * :func:`positive_robust_z` (column, low, high).

    columns: name -> (N,) one video's values; a frame is NaN when any weighted ingredient is
    NaN there (unscored). weights: name -> weight >= 0.
    """
    parts = [w * positive_robust_z(columns[name], low, high) for name, w in weights.items() if w]
    if not parts:
        raise ValueError("fuse needs at least one column with a weight > 0")
    return np.sum(parts, axis=0)


# The combined score's ingredients and weights: the best of the combinations that
# bench/fusion_search.py measured on the harder bench (docs/benchmarks.md, "Defaults"); it does not
# beat eps_prime_splat alone there, so it is stored and selectable, not the default.
FUSED_WEIGHTS = {"eps_prime_splat": 1.0, "obj_max": 0.5, "sem_js": 0.5}
# A predictor without flow stores no eps_prime_splat: its pixel ingredient is then this one.
PIXEL_FALLBACK = {"eps_prime_splat": "eps_prime_exposure"}
FUSED_INPUTS = tuple(dict.fromkeys([*FUSED_WEIGHTS, *PIXEL_FALLBACK.values()]))  # columns it reads


def fused_score(columns: dict[str, np.ndarray], weights: dict[str, float] | None = None) -> np.ndarray:
    """(N,) the stored ``eps_fused`` of one video: :func:`fuse` of ``weights`` (default
    FUSED_WEIGHTS), an ingredient with no finite value (not computed: a predictor without flow,
    a scan without a segmenter) replaced by its PIXEL_FALLBACK or left out. NaN where unscored."""
    weights = dict(FUSED_WEIGHTS if weights is None else weights)
    use = {}
    for name, w in weights.items():
        values = columns.get(name)
        if values is None or not np.isfinite(values).any():
            name = PIXEL_FALLBACK.get(name, "")
            values = columns.get(name)
            if values is None or not np.isfinite(values).any():
                continue
        use[name] = w
    if not use:
        return np.full(len(next(iter(columns.values()))), np.nan)
    return fuse(columns, use)


# ``eps_ego``, the default ranking (``export --score auto``): the corpus' eps (``eps_smooth`` where
# the corpus smooths) plus the ego vehicle's sudden stop (``ego_stop``), each as its robust z within
# the video clipped to EGO_Z_RANGE. Chosen on the real-footage benchmark (bench/real_footage.py:
# 0.636 -> 0.763 frame AUC on real crashes) and checked on the harder bench (0.825 against 0.831
# for eps_prime_splat smoothed, seeds 0-2: docs/benchmarks.md, "Real crash footage"). The clip
# keeps a quiet stretch below the median (down to -3) apart from the median, unlike eps_fused's
# positive part, and one extreme frame from outweighing the other cue.
EGO_WEIGHTS = {"eps": 1.0, "ego_stop": 1.0}
EGO_Z_RANGE = (-3.0, 10.0)


def ego_score(eps: np.ndarray, stop: np.ndarray) -> np.ndarray:
    """(N,) ``eps_ego`` of one video in [0, 1]: :func:`fuse` of its eps (N,) and ego_stop (N,)
    with EGO_WEIGHTS, clipped to EGO_Z_RANGE, mapped linearly from the range the clipped sum can
    take to [0, 1] (a fixed map: the same sum scores the same in every corpus). NaN where
    either is NaN."""
    lo, hi = EGO_Z_RANGE
    total = sum(EGO_WEIGHTS.values())
    s = fuse({"eps": eps, "ego_stop": stop}, EGO_WEIGHTS, lo, hi)
    return (s - lo * total) / ((hi - lo) * total)
