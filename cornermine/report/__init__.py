"""``cornermine report``: one self-contained HTML page to review a scan.

Rooms: ``build`` (the API: gathers events, stills and plots), ``config`` (``ReportConfig``),
``html`` (the page), ``review`` (its accept/reject controls, saved as review.csv).
"""

from typing import TYPE_CHECKING

from cornermine.lazy import lazy_exports

if TYPE_CHECKING:
    from cornermine.report.build import build_report
    from cornermine.report.config import ReportConfig

_EXPORTS = {"ReportConfig": "cornermine.report.config", "build_report": "cornermine.report.build"}
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)  # --help reads the config alone

__all__ = ["ReportConfig", "build_report"]
