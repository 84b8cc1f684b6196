"""What an export writes (:class:`ExportConfig`) and what it did (:class:`ExportSummary`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from cornermine.corpus.events import (
    DEFAULT_MAX_WEIGHT,
    WEIGHTINGS,
    Selection,
    bound_weights,
)
from cornermine.errors import UsageError
from cornermine.export.formats import check_formats
from cornermine.store.names import display_name

if TYPE_CHECKING:
    import pandas as pd

FRAME_MODES = (None, "peak", "all")  # --frames: none, the peak frame, every frame of the clip


@dataclass(frozen=True)
class ExportConfig:
    """What to write per event. ``before``/``after`` in seconds around the event."""

    selection: Selection
    before: float = 2.0
    after: float = 2.0
    frames: str | None = None
    overlay: bool = False
    weighting: str = "eps"
    codec: str = "auto"
    max_weight: float = DEFAULT_MAX_WEIGHT
    formats: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for name in ("before", "after"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0 <= v <= 3600):
                raise UsageError(f"--{name} must lie in 0..3600 seconds, got {v}")
        if self.frames not in FRAME_MODES:
            raise UsageError(f"--frames must be peak or all, got {self.frames!r}")
        if self.weighting not in WEIGHTINGS:
            raise UsageError(f"--weighting must be one of {', '.join(WEIGHTINGS)}, got {self.weighting!r}")
        bound_weights([1.0], self.max_weight)  # validates the bound
        object.__setattr__(self, "formats", check_formats(tuple(self.formats)))
        from cornermine.export.media import CODECS  # OpenCV: not for --help, which reads the defaults

        if self.codec not in CODECS:
            raise UsageError(f"--codec must be one of {', '.join(CODECS)}, got {self.codec!r}")


@dataclass
class ExportSummary:
    """What an export did; ``rows`` is the manifest (for a dry run: the planned rows)."""

    dest: Path
    rows: pd.DataFrame
    encoder: str | None = None
    written: int = 0
    reused: int = 0
    removed: int = 0
    failures: list[dict] = field(default_factory=list)
    seconds: float = 0.0
    # the corpus' mode as reports name it (CorpusSettings.name): given by the export, never a guess
    normalize: str = field(kw_only=True)
    views: list[Path] = field(default_factory=list)
    selected: int = 0  # events selected; those exported are ``rows``, the others ``failures``

    def displayed_rows(self) -> pd.DataFrame:
        """``rows`` with the source names in their display form (:mod:`cornermine.store.names`),
        as text for people and JSON must be UTF-8."""
        names = [c for c in ("path", "rel_path") if c in self.rows]
        return self.rows.assign(**{c: self.rows[c].map(display_name) for c in names})
