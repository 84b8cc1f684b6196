"""``cornermine report``: one self-contained HTML page to review a scan.

Rooms: ``build`` (the API: gathers events, stills and plots), ``html`` (the page),
``review`` (its accept/reject controls, saved as review.csv).
"""

from cornermine.report.build import ReportConfig, build_report

__all__ = ["ReportConfig", "build_report"]
