"""``cornermine export``: the top corner-case events of a scan as clips, frames and a manifest."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING

import typer

from cornermine.api import LABELLING_VIEWS, ExportConfig, Selection
from cornermine.cli.common import emit_summary, handle_errors, set_quiet, show_progress
from cornermine.cli.options import (
    dest_option,
    field_default,
    json_option,
    out_argument,
    quiet_option,
)
from cornermine.cli.selection import selection_options
from cornermine.errors import EXIT_OK, EXIT_PARTIAL

if TYPE_CHECKING:
    import pandas as pd

    from cornermine.api import ExportSummary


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


def shortfall(selected: int, top: int | None) -> str | None:
    """A line saying that fewer events exist than ``--top`` asked for, or None."""
    if top is None or selected >= top:
        return None
    return f"only {selected} event(s) exist, fewer than --top {top}"


def summary_data(s: ExportSummary, top: int | None, dry_run: bool = False) -> dict:
    """The export summary as one JSON-able object."""
    return {"dest": str(s.dest), "dry_run": dry_run, "events": len(s.rows), "selected": s.selected, "top": top,
            "written": s.written, "reused": s.reused, "removed": s.removed, "codec": s.encoder,
            "manifest": None if dry_run else str(s.dest / "manifest.parquet"),
            "seconds": round(s.seconds, 3), "failures": s.failures, "normalize": s.normalize,
            "views": [str(p) for p in s.views],
            "rows": json.loads(s.displayed_rows().to_json(orient="records")) if len(s.rows) else []}


def format_summary(s: ExportSummary, top: int | None = None) -> str:
    failed = len(s.failures)
    lines = [format_events(s.rows) if len(s.rows) or not failed
             else f"no events exported: {failed} of {s.selected} selected failed (FAILED below)"]
    short = shortfall(s.selected, top)
    if short:
        lines.append(short)
    lines += [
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


_E = ExportConfig


@handle_errors
@selection_options(None, ("top", "threshold", "min_gap", "per_video_max", "extent", "score"),
                   top_help="Export the K highest events.")
def export_cli(
    out: Path = out_argument(),
    dest: Path = dest_option("clips, frames and the manifest"),
    selection: Selection = None,
    before: float = typer.Option(field_default(_E, "before"), metavar="SECONDS",
                                 help="Seconds of video before each event."),
    after: float = typer.Option(field_default(_E, "after"), metavar="SECONDS",
                                help="Seconds of video after each event."),
    frames: str | None = typer.Option(field_default(_E, "frames"), metavar="peak|all",
                                         help="Also write PNG frames: peak | all."),
    overlay: bool = typer.Option(field_default(_E, "overlay"), "--overlay",
                                 help="Also write heat-map + mask review copies."),
    weighting: str = typer.Option(field_default(_E, "weighting"), metavar="RULE",
                                  help="sample_weight rule: eps | rank | uniform."),
    max_weight: float = typer.Option(
        field_default(_E, "max_weight"), metavar="W",
        help="Largest sample_weight at most W x the smallest (inf: unbounded)."),
    formats: list[str] = typer.Option(
        [], "--format", metavar="VIEW", help=f"Also write a labelling-tool view: {' | '.join(LABELLING_VIEWS)} "
        "(repeatable; the manifest is always written)."),
    codec: str = typer.Option(field_default(_E, "codec"), metavar="CODEC",
                              help="auto (H.264 if available, else mp4v) | h264 | mp4v."),
    dry_run: bool = typer.Option(False, "--dry-run", help="Print the events; write nothing."),
    quiet: bool = quiet_option(),
    as_json: bool = json_option(),
) -> None:
    """Cut the selected corner-case events of OUT into clips and a manifest in DEST.

    Example: cornermine export /data/cm --top 500 --per-video-max 5 --dest /data/cm_top500
    """
    top = selection.top
    cfg = ExportConfig(selection, before=before, after=after, frames=frames, overlay=overlay,
                       weighting=weighting, codec=codec, max_weight=max_weight,
                       formats=tuple(formats))
    set_quiet(quiet)
    from cornermine.api import export  # pandas and OpenCV: only once an export runs

    summary = export(out, dest, cfg, dry_run=dry_run, progress=show_progress(quiet))
    data = summary_data(summary, top, dry_run)
    if dry_run:
        text = [format_events(summary.rows), shortfall(summary.selected, top),
                f"dry run: {len(summary.rows)} event(s) would be exported to {dest} "
                f"(scores normalised per {summary.normalize})"]
        emit_summary("export_summary", "\n".join(t for t in text if t), data, quiet=quiet,
                     as_json=as_json)
        return
    emit_summary("export_summary", format_summary(summary, top), data, quiet=quiet,
                 as_json=as_json)
    raise typer.Exit(EXIT_PARTIAL if summary.failures else EXIT_OK)
