"""``cornermine report``: a self-contained HTML page to review a scan's top corner cases."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from ..report import ReportConfig, build_report
from .common import handle_errors


@handle_errors
def report_cli(
    out: Path = typer.Argument(..., help="Output folder of a scan (holds corpus.parquet)."),
    dest: Path = typer.Option(..., "--dest", "-d", help="Folder for index.html (and clips/)."),
    top: int = typer.Option(12, "--top", "-k", help="Events to show (exported with overlays)."),
    videos: int = typer.Option(4, help="Timelines of the videos holding the top events."),
    min_gap: float = typer.Option(2.0, help="Seconds that separate two events of one video."),
    per_video_max: Optional[int] = typer.Option(None, help="At most M events per video."),
    score: str = typer.Option("eps", help="Corpus column to rank by: eps | eps_smooth."),
    export_dir: Optional[Path] = typer.Option(
        None, "--export", help="Reuse this export's manifest and clips instead of exporting."),
) -> None:
    """Write DEST/index.html: corpus statistics, score distribution, top events, timelines.

    Example: cornermine report /data/cm --dest /data/cm_report --top 24
    """
    cfg = ReportConfig(top=top, videos=videos, min_gap=min_gap, per_video_max=per_video_max,
                       score=score, export_dir=export_dir)
    path = build_report(out, dest, cfg)
    typer.echo(f"report: {path}")
