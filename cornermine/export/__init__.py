"""``cornermine export``: from scored frames to clips, stills and labelling-tool files.

Rooms: ``run`` (the API: plan and render an export), ``render`` (one pass over a
source video feeding every clip cut from it), ``media`` (video and image writers),
``manifest`` (the record of what DEST holds), ``formats`` (Label Studio, CVAT, FiftyOne).
"""

from typing import TYPE_CHECKING

from cornermine.lazy import lazy_exports

if TYPE_CHECKING:
    from cornermine.export.config import ExportConfig, ExportSummary
    from cornermine.export.run import export

_EXPORTS = {"ExportConfig": "cornermine.export.config", "ExportSummary": "cornermine.export.config",
            "export": "cornermine.export.run"}
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)  # --help reads the config alone

__all__ = ["ExportConfig", "ExportSummary", "export"]
