"""``cornermine report``: a self-contained HTML page to review a scan's top corner cases."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Optional

import typer

from ..report.build import ReportConfig, build_report
from .common import emit_summary, handle_errors, set_quiet, show_progress
from .options import field_default, json_option, quiet_option


_R = ReportConfig


@handle_errors
def report_cli(
    out: Path = typer.Argument(..., help="Output folder of a scan (holds corpus.parquet)."),
    dest: Path = typer.Option(..., "--dest", "-d", metavar="DIR",
                              help="Folder for index.html (and clips/)."),
    top: int = typer.Option(field_default(_R, "top"), "--top", "-k", metavar="K",
                            help="Events to show (exported with overlays)."),
    videos: int = typer.Option(field_default(_R, "videos"), metavar="N",
                               help="Timelines of the videos holding the top events."),
    min_gap: float = typer.Option(field_default(_R, "min_gap"), metavar="SECONDS",
                                  help="Seconds that separate two events of one video."),
    per_video_max: Optional[int] = typer.Option(field_default(_R, "per_video_max"), metavar="M",
                                                help="At most M events per video."),
    score: str = typer.Option(field_default(_R, "score"), metavar="COLUMN",
                              help="Corpus column to rank by: eps | eps_smooth | auto (eps_smooth when "
                                   "the corpus has it, else eps)."),
    export_dir: Optional[Path] = typer.Option(
        field_default(_R, "export_dir"), "--export", metavar="DIR",
        help="Reuse this export's manifest and clips instead of exporting."),
    quiet: bool = quiet_option(),
    as_json: bool = json_option(),
) -> None:
    """Write DEST/index.html: corpus statistics, score distribution, top events, timelines.

    Example: cornermine report /data/cm --dest /data/cm_report --top 24
    """
    cfg = ReportConfig(top=top, videos=videos, min_gap=min_gap, per_video_max=per_video_max,
                       score=score, export_dir=export_dir)
    set_quiet(quiet)
    t0 = time.perf_counter()
    path = build_report(out, dest, cfg, progress=show_progress(quiet))
    data = {"report": str(path), "out": str(out), "dest": str(dest), "top": top,
            "seconds": round(time.perf_counter() - t0, 3)}
    emit_summary("report_summary", f"report: {path}", data, quiet=quiet, as_json=as_json)
