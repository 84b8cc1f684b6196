"""How ``cornermine evaluate`` evaluates: :class:`EvalConfig`, checked where it is built."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from cornermine.corpus.events import Selection, threshold_problem
from cornermine.corpus.groups import check_group_by
from cornermine.corpus.modes import (
    DEFAULT_SMOOTH,
    check_clip,
    check_mode,
    check_source,
)
from cornermine.corpus.registry import DEFAULT_NORMALIZE
from cornermine.errors import UsageError

# The spacing of the event view's top-k events without --top (its k is then the number of
# labelled events): the Selection defaults, as export --top uses them.
DEFAULT_SPACING = Selection(top=1)


@dataclass(frozen=True)
class EvalConfig:
    """How to evaluate. ``smooth`` and ``min_gap`` in seconds; ``theta`` and
    ``target_far`` on the normalised score in [0, 1]. ``eps_source``: the stored column
    the main score normalises (None: the corpus' ``eps_source``, else the default).
    ``group_by``: what "per video" means in the per-video modes (:mod:`cornermine.corpus.groups`;
    None: the corpus' ``group_by`` where the mode groups, else ``video``).
    ``selection``: the top-k events of the event view; None takes k = the number of
    labelled events, spaced by ``spacing`` (its ``min_gap``, ``per_video_max`` and
    ``extent``; its ``top`` is replaced). ``clip``: only with a quantile mode, as for
    ``normalize`` (:func:`cornermine.corpus.modes.check_clip`)."""

    unit: str | None = None
    normalize: str = DEFAULT_NORMALIZE
    clip: float | None = None  # the quantile modes' percentile (None there: DEFAULT_CLIP)
    smooth: float = DEFAULT_SMOOTH
    theta: float | None = None
    target_far: float = 0.05
    selection: Selection | None = None
    ablate: bool = False
    only_labelled: bool = False
    eps_source: str | None = None
    group_by: str | None = None
    spacing: Selection = DEFAULT_SPACING

    def __post_init__(self) -> None:
        check_mode(self.normalize)
        if self.group_by is not None:
            object.__setattr__(self, "group_by", str(check_group_by(self.group_by, self.normalize)))
        if self.eps_source is not None:
            check_source(self.eps_source)
        # the rules of `normalize` and `export`, decided in one place each
        object.__setattr__(self, "clip", check_clip(self.normalize, self.clip))
        if not (math.isfinite(self.smooth) and self.smooth >= 0):
            raise UsageError(f"--smooth must be >= 0 seconds, got {self.smooth}")
        if self.theta is not None and threshold_problem(self.theta):
            raise UsageError(f"--theta must lie strictly between 0 and 1, as export's --threshold, "
                             f"got {self.theta:g}")
        if not (0.0 <= self.target_far < 1.0):
            raise UsageError(f"--target-far must lie in [0, 1), got {self.target_far}")
        if self.selection is not None and self.selection.top is None:
            raise UsageError("evaluate measures event recall at a --top K budget, not at a threshold")
        if self.spacing.top is None:
            raise UsageError("evaluate spaces its top-k events as --top does, not as a threshold")

    def event_selection(self, n_events: int) -> Selection | None:
        """The top-k selection of the event view: ``selection``, else k = ``n_events``
        (None without labelled events)."""
        if self.selection is not None:
            return self.selection
        return dataclasses.replace(self.spacing, top=n_events) if n_events else None
