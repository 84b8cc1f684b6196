"""``cornermine report``: a self-contained HTML page to review a scan's top corner cases."""

from __future__ import annotations

import time
from pathlib import Path

import typer

from cornermine.api import ReportConfig, Selection
from cornermine.cli.common import emit_summary, handle_errors, set_quiet, show_progress
from cornermine.cli.options import (
    dest_option,
    field_default,
    json_option,
    out_argument,
    quiet_option,
)
from cornermine.cli.selection import selection_options

_R = ReportConfig


@handle_errors
@selection_options(field_default(_R, "selection"), ("top", "min_gap", "per_video_max", "extent", "score"),
                   top_help="Events to show (their clips are exported into DEST/clips).")
def report_cli(
    out: Path = out_argument(),
    dest: Path = dest_option("index.html (and clips/)"),
    selection: Selection = None,
    videos: int = typer.Option(field_default(_R, "videos"), metavar="N",
                               help="Timelines of the videos holding the top events."),
    export_dir: Path | None = typer.Option(
        field_default(_R, "export_dir"), "--export", metavar="DIR",
        help="Reuse this export's manifest and clips instead of exporting."),
    quiet: bool = quiet_option(),
    as_json: bool = json_option(),
) -> None:
    """Write DEST/index.html: corpus statistics, score distribution, top events, timelines.

    Example: cornermine report /data/cm --dest /data/cm_report --top 24
    """
    cfg = ReportConfig(selection=selection, videos=videos, export_dir=export_dir)
    set_quiet(quiet)
    t0 = time.perf_counter()
    from cornermine.api import build_report  # OpenCV: only once a report is built

    path = build_report(out, dest, cfg, progress=show_progress(quiet))
    data = {"report": str(path), "out": str(out), "dest": str(dest), "top": selection.top,
            "seconds": round(time.perf_counter() - t0, 3)}
    emit_summary("report_summary", f"report: {path}", data, quiet=quiet, as_json=as_json)
