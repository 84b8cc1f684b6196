r"""Groups for normalisation: which videos share one median/MAD (or one min-max).

``--group-by`` says what "per video" means in the per-video normalisation modes
(``video``, ``video-quantile``, ``robust``, ``robust-causal``):

* ``video`` (the default): each video is its own group, as before;
* ``folder``: the video's folder in its ``rel_path`` (the path below the scan root,
  which starts with the root's own name: ``archive/car1/front/0001.mp4`` is in
  ``archive/car1/front``); a video given as a file root has no folder (group ``.``).
  Two folders on disk never share a group: where their rel_path folders read the same
  (two roots of one name, scanned by different runs), each is keyed by its absolute path;
* ``depth:N``: the first N folders of ``rel_path`` (``depth:3`` on the path above:
  ``archive/car1/front``); a video with fewer folders is grouped by all of them;
* ``regex:PATTERN``: :func:`re.search` of a Python regex in ``rel_path`` (``/``
  separators); the group is the first capture group that took part in the match,
  else the whole match. A video that it does not match is an error naming the
  video (a silently mis-grouped camera would rank wrongly without notice). To give
  such videos a group of their own, anchor the pattern with ``^`` and end it with
  ``|(.*)``: ``^archive/(cam\d+)/|(.*)`` (unanchored, ``(.*)`` would match first).

Everything here is pure: parsing, keys, and :func:`normalize_by_group`, the
arithmetic on arrays that ``cornermine evaluate`` and the benches use.
"""

from __future__ import annotations

import math
import posixpath
from collections.abc import Callable, Iterable, Iterator, Sequence
from typing import TYPE_CHECKING

import numpy as np

# The spellings and their parser sit with the scan's settings, which check --group-by.
from cornermine.config import NO_FOLDER, GroupBy, parse_group_by
from cornermine.corpus.registry import GROUPED_MODES
from cornermine.errors import UsageError
from cornermine.score import (
    CAUSAL_ROBUST_WINDOW,
    MAD_TO_SIGMA,
    MEAN_AD_TO_SIGMA,
    causal_robust_standardize,
    kth_values,
)

if TYPE_CHECKING:
    from cornermine.store.index import Located

DEFAULT_GROUP_BY = "video"
GROUP_BY_HELP = ("Videos that share one median/MAD (robust, robust-causal) or one min-max (video, "
                 "video-quantile): video (each its own), folder (its folder below the scan root), "
                 "depth:N (the first N folders of its path, root name included), regex:PATTERN (the "
                 "first capture group of a Python regex over that path; a video it misses is an error)")


def check_group_by(group_by: object, mode: str) -> GroupBy:
    """The parsed ``group_by``; UsageError when it groups (not ``video``) but ``mode`` has
    one scale for the whole corpus."""
    spec = parse_group_by(group_by)
    if not spec.per_video and mode not in GROUPED_MODES:
        raise UsageError(f"--group-by {spec} needs a per-group --normalize ({', '.join(GROUPED_MODES)}); "
                         f"--normalize {mode} scales the whole corpus at once")
    return spec


def group_keys(spec: GroupBy, videos: Sequence[Located]) -> list[str]:
    """The group of each video record (``rel_path``, ``video_id`` and ``path``), in order.

    Under ``folder``, videos whose rel_path folders read the same but lie in different
    folders on disk (same-named folders below two roots scanned by different runs) are
    kept apart: their key is then their absolute folder."""
    keys = [spec.key(v.rel_path or "", v.video_id) for v in videos]
    if spec.kind != "folder":
        return keys
    where: dict[str, set[str]] = {}
    folders = [posixpath.dirname(str(v.path or "").replace("\\", "/")) for v in videos]
    for k, f in zip(keys, folders):
        where.setdefault(k, set()).add(f)
    return [f if len(where[k]) > 1 and f else k for k, f in zip(keys, folders)]


def groups_phrase(n: int) -> str:
    """``1 group``, ``12 groups``."""
    return f"{n} group" + ("" if n == 1 else "s")


def group_label(key: str) -> str:
    """A group key as reports show it."""
    return key or NO_FOLDER


def finite_range(v: np.ndarray, clip: float | None = None) -> tuple[float, float]:
    """(min, max) of the finite values, or (min, clip-th percentile); NaN, NaN if none."""
    f = v[np.isfinite(v)]
    if not len(f):
        return math.nan, math.nan
    return float(f.min()), float(f.max() if clip is None else np.percentile(f, clip))


def streaming_center_scale(chunks: Callable[[], Iterable[np.ndarray]], max_exact: int = 1 << 20
                           ) -> tuple[float, float]:
    """(median, robust sigma) of :func:`streaming_spread`."""
    med, _, scale = streaming_spread(chunks, max_exact)
    return med, scale


def streaming_spread(chunks: Callable[[], Iterable[np.ndarray]], max_exact: int = 1 << 20
                     ) -> tuple[float, float, float]:
    """(median, MAD sigma, robust sigma) of the finite values of ``chunks``, exactly as
    :func:`score.robust_spread` gives them for the values joined, in flat memory.

    ``chunks()`` returns a fresh iterable of 1-D float arrays on each call (one pass over
    a group's tables); the order statistics come from :func:`score.kth_values`.
    """
    n = sum(int(np.isfinite(np.asarray(c, dtype=np.float64)).sum()) for c in chunks())
    if n == 0:
        return math.nan, math.nan, math.nan
    middle = ((n - 1) // 2, n // 2)  # np.median: the mean of the two middle values
    med = float(np.mean(kth_values(chunks, middle, max_exact=max_exact)))

    def deviations() -> Iterator[np.ndarray]:
        for c in chunks():
            f = np.asarray(c, dtype=np.float64)
            yield np.abs(f[np.isfinite(f)] - med)

    mad_sigma = MAD_TO_SIGMA * float(np.mean(kth_values(deviations, middle, max_exact=max_exact)))
    scale = mad_sigma if mad_sigma > 0 else MEAN_AD_TO_SIGMA * sum(float(d.sum()) for d in deviations()) / n
    return med, mad_sigma, scale if scale > 0 else 1.0


def causal_standardize_after(past: np.ndarray, values: np.ndarray,
                             window: int = CAUSAL_ROBUST_WINDOW) -> tuple[np.ndarray, np.ndarray]:
    """:func:`score.causal_robust_standardize` of ``values`` (T,) as the continuation of
    a series whose earlier values were ``past`` (the group's videos before this one).

    Returns (T,) standardised values and the new past (its last ``window`` values), so a
    group is processed one video at a time with ``window`` floats of state.
    """
    past = np.asarray(past, dtype=np.float64)[-window:]
    joined = np.concatenate([past, np.asarray(values, dtype=np.float64)])
    return causal_robust_standardize(joined, window, context=len(past)), joined[-window:]
