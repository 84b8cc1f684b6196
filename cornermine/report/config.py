"""What ``cornermine report`` shows: :class:`ReportConfig`, checked where it is built. Imports
nothing heavy: ``cornermine report --help`` reads its defaults."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from cornermine.corpus.events import Selection
from cornermine.errors import UsageError


@dataclass(frozen=True)
class ReportConfig:
    """``selection.top`` events shown (and exported), ``videos`` timelines, ``export_dir``
    to reuse instead of exporting."""

    selection: Selection = Selection(top=12)
    videos: int = 4
    export_dir: Path | None = None

    def __post_init__(self) -> None:
        top = self.selection.top
        if top is None or not (1 <= top <= 500):
            raise UsageError(f"--top must lie in 1..500 for a report, got {top}")
        if not (0 <= self.videos <= 50):
            raise UsageError(f"--videos must lie in 0..50, got {self.videos}")
