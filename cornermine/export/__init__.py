"""``cornermine export``: from scored frames to clips, stills and labelling-tool files.

Rooms: ``run`` (the API: plan and render an export), ``render`` (one pass over a
source video feeding every clip cut from it), ``media`` (video and image writers),
``manifest`` (the record of what DEST holds), ``formats`` (Label Studio, CVAT, FiftyOne).
"""

from cornermine.export.config import ExportConfig, ExportSummary
from cornermine.export.run import export

__all__ = ["ExportConfig", "ExportSummary", "export"]
