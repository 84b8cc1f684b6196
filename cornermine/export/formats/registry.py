"""The export views (``cornermine export --format NAME``): one entry each, read by the
CLI's help, :func:`cornermine.export.formats.check_formats` and the docs.

Adding a view is one module in this package (its ``write(dest, rows, meta)``) and one entry
here. Writers are named as ``"module:function"`` strings and imported when used, so this
module imports nothing heavy: ``--help`` reads it.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ExportView:
    """One ``--format``: its writer (``"module:function"`` taking (dest, rows, meta) and
    returning the paths written; None for the manifest, which is always written), a help
    line, and a check run when the view is asked for (``"module:function"``, no arguments,
    raising a UsageError when it cannot be written here), or None."""

    write: str | None
    help: str
    check: str | None = None


VIEWS: dict[str, ExportView] = {
    # listed so that `--format manifest` is valid
    "manifest": ExportView(None, "DEST/manifest.parquet alone (always written)"),
    "labelstudio": ExportView("cornermine.export.formats.labelstudio:write",
                              "Label Studio tasks JSON and labelling config"),
    "cvat": ExportView("cornermine.export.formats.cvat:write", "CVAT for video 1.1 XML, one per clip"),
    "fiftyone": ExportView("cornermine.export.formats.fiftyone_view:write",
                           "a FiftyOne video labels dataset (cornermine[fiftyone])",
                           "cornermine.export.formats.fiftyone_view:check_installed"),
}

FORMAT_NAMES = tuple(VIEWS)
LABELLING_VIEWS = tuple(name for name, v in VIEWS.items() if v.write is not None)
