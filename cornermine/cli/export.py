"""``cornermine export``: the top corner-case events of a scan as clips, frames and a manifest."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import pandas as pd
import typer

from ..errors import EXIT_OK, EXIT_PARTIAL
from ..events import DEFAULT_MAX_WEIGHT, Selection
from ..export import ExportConfig, ExportSummary, export
from .common import handle_errors


def format_events(rows: pd.DataFrame) -> str:
    """The events as a fixed-width table (one line per event, best first)."""
    if rows.empty:
        return "no events selected"
    lines = [f"{'rank':>4}  {'eps_peak':>8}  {'eps_mean':>8}  {'start_s':>8}  {'end_s':>8}  "
             f"{'peak':>6}  {'patch':>7}  {'box (source px)':>20}  name"]
    for r in rows.itertuples():
        patch = f"{r.patch_row},{r.patch_col}" if r.patch_row >= 0 else "-"
        box = f"{r.box_x0},{r.box_y0},{r.box_x1},{r.box_y1}" if r.patch_row >= 0 else "-"
        lines.append(f"{r.rank:4d}  {r.eps_peak:8.4f}  {r.eps_mean:8.4f}  {r.start_s:8.2f}  "
                     f"{r.end_s:8.2f}  {r.peak_frame:6d}  {patch:>7}  {box:>20}  {r.name}")
    return "\n".join(lines)


def format_summary(s: ExportSummary) -> str:
    lines = [format_events(s.rows),
             f"exported {len(s.rows)} event(s) to {s.dest} in {s.seconds:.1f} s: "
             f"{s.written} written, {s.reused} unchanged, {s.removed} stale file(s) removed; "
             f"codec {s.encoder}; scores normalised per {s.normalize}; "
             f"manifest {s.dest / 'manifest.parquet'}"]
    folders = sorted({p.relative_to(s.dest).parts[0] for p in s.views})
    if folders:
        lines.append(f"labelling-tool views: {', '.join(f'{s.dest / f}/' for f in folders)}")
    for f in s.failures:
        lines.append(f"FAILED frame {f['peak_frame']} of {f['path']}: {f['reason']}")
    return "\n".join(lines)


@handle_errors
def export_cli(
    out: Path = typer.Argument(..., help="Output folder of a scan (holds corpus.parquet)."),
    dest: Path = typer.Option(..., "--dest", "-d", help="Folder for clips, frames and the manifest."),
    top: Optional[int] = typer.Option(None, "--top", "-k", help="Export the K highest events."),
    threshold: Optional[float] = typer.Option(
        None, "--threshold", "-t", help="Export every event with eps > THETA, 0 < THETA < 1."),
    min_gap: float = typer.Option(2.0, help="Seconds that separate two events of one video (NMS)."),
    per_video_max: Optional[int] = typer.Option(None, help="At most M events per video."),
    extent: float = typer.Option(0.5, help="--top: an event spans the frames >= EXTENT x its peak."),
    score: str = typer.Option("eps", help="Corpus column to select on: eps | eps_smooth."),
    before: float = typer.Option(2.0, help="Seconds of video before each event."),
    after: float = typer.Option(2.0, help="Seconds of video after each event."),
    frames: Optional[str] = typer.Option(None, help="Also write PNG frames: peak | all."),
    overlay: bool = typer.Option(False, "--overlay", help="Also write heat-map + mask review copies."),
    weighting: str = typer.Option("eps", help="sample_weight rule: eps | rank | uniform."),
    max_weight: float = typer.Option(
        DEFAULT_MAX_WEIGHT, help="Largest sample_weight at most W x the smallest (inf: unbounded)."),
    formats: list[str] = typer.Option(
        [], "--format", help="Also write a labelling-tool view: labelstudio | cvat | fiftyone "
        "(repeatable; the manifest is always written)."),
    codec: str = typer.Option("auto", help="auto (H.264 if available, else mp4v) | h264 | mp4v."),
    dry_run: bool = typer.Option(False, "--dry-run", help="Print the events; write nothing."),
) -> None:
    """Cut the selected corner-case events of OUT into clips and a manifest in DEST.

    Example: cornermine export /data/cm --top 500 --per-video-max 5 --dest /data/cm_top500
    """
    sel = Selection(top=top, threshold=threshold, min_gap=min_gap, per_video_max=per_video_max,
                    extent=extent, score=score)
    cfg = ExportConfig(sel, before=before, after=after, frames=frames, overlay=overlay,
                       weighting=weighting, codec=codec, max_weight=max_weight,
                       formats=tuple(formats))
    summary = export(out, dest, cfg, dry_run=dry_run)
    if dry_run:
        typer.echo(format_events(summary.rows))
        typer.echo(f"dry run: {len(summary.rows)} event(s) would be exported to {dest} "
                   f"(scores normalised per {summary.normalize})")
        return
    typer.echo(format_summary(summary))
    raise typer.Exit(EXIT_PARTIAL if summary.failures else EXIT_OK)
