"""``cornermine evaluate``: detection quality of a scan against labelled corner cases."""

from __future__ import annotations

import json
import math
from enum import Enum
from pathlib import Path
from typing import TYPE_CHECKING

import typer

from cornermine.api import DEFAULT_GROUP_BY, GROUP_BY_HELP, EvalConfig, Selection
from cornermine.cli.common import (
    NormalizeMode,
    emit_summary,
    handle_errors,
    set_quiet,
    show_progress,
)
from cornermine.cli.options import field_default, out_argument, quiet_option
from cornermine.cli.selection import selection_options

if TYPE_CHECKING:
    from cornermine.api import EvalReport


class Unit(str, Enum):
    frames = "frames"
    seconds = "seconds"


def _f(x, fmt: str = ".3f") -> str:
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, fmt)


def _of(hits, n) -> str:
    """``6/10``, or n/a without a count."""
    return "n/a" if hits is None or n is None else f"{hits}/{n}"


def event_lines(r: EvalReport) -> list[str]:
    """The event view: best frame per labelled video, recall and precision of the top-k events."""
    if not r.n_events:
        return [f"events: none labelled{'' if r.top is None else f'; top {r.top}: no recall to measure'}"]
    k = f"top {r.event_top}" + ("" if r.top is not None else " (k = labelled events)")
    top_k = (f"events: {r.n_events} labelled; {k}, min gap {r.min_gap_s:g} s: recall "
             f"{_f(r.event_recall)} ({r.events_recalled}/{r.n_events}), precision "
             f"{_f(r.event_precision)}")
    best = (f"  best frame in an event: {r.best_frame_hits} of {r.best_frame_videos} videos "
            f"({_f(r.best_frame_share)})  (each labelled video's highest-scoring frame)")
    return [top_k, best]


def format_report(r: EvalReport) -> str:
    """The terminal table."""
    smooth = f", causal moving average over {r.smooth_s:g} s" if r.smooth_s else ""
    at = r.at_target_far
    lines = [
        f"labels: {r.labels['path']} ({r.labels['form']}, {r.labels['rows']} rows)",
        f"score: {r.score} from {r.eps_source}{smooth}; normalize: {r.normalize}",
        "not the paper's method: " + "; ".join(r.not_the_papers) if r.not_the_papers
        else "the paper's method (eps' of eq. 6, corpus min-max, no smoothing)",
        f"frames: {r.n_frames} evaluated in {r.n_videos} video(s): {r.n_positive} positive, "
        f"{r.n_negative} negative; {r.n_excluded_null} without a score excluded",
        f"  ROC AUC            {_f(r.auc)}",
        f"  average precision  {_f(r.ap)}",
    ]
    if r.theta is not None:
        lines.append(f"  at theta {r.theta:g}: FAR {_f(r.far)}, FRR {_f(r.frr)}  (flagged: score > theta)")
    lines.append(f"  for FAR <= {r.target_far:g}: theta {_f(at['theta'], '.6g')} gives FAR {_f(at['far'])}, "
                 f"FRR {_f(at['frr'])}")
    lines += event_lines(r)
    lines += r.notes
    if r.ablation:
        lines.append(f"ablation (each min-max normalised per {r.normalize}):")
        w = max(38, *(len(f"{a.name} [{a.column}]") for a in r.ablation))
        head = f"  {'score':<{w}} {'AUC':>6} {'AP':>6} {'FRR@FAR':>8}"
        events = r.event_top is not None
        if events:
            head += f" {'recall@' + str(r.event_top):>10} {'prec@' + str(r.event_top):>9} {'best frame':>10}"
        lines.append(head)
        for a in r.ablation:
            name = f"{a.name} [{a.column}]"
            row = f"  {name:<{w}} {_f(a.auc):>6} {_f(a.ap):>6} {_f(a.frr_at_target_far):>8}"
            if events:
                row += (f" {_f(a.event_recall):>10} {_f(a.event_precision):>9}"
                        f" {_of(a.best_frame_hits, a.best_frame_videos):>10}")
            lines.append(row)
    lines += [f"plot: {p}" for p in r.plots]
    return "\n".join(lines)


_V = EvalConfig


@handle_errors
@selection_options(None, ("top", "min_gap", "per_video_max", "extent"), optional=True, spacing=True,
                   top_help="Event recall and precision at this top-k budget (export's selection); "
                            "default: k = the number of labelled events.")
def evaluate_cli(
    out: Path = out_argument(),
    labels: Path = typer.Option(..., "--labels", "-l", metavar="PATH",
                                help="Labels: CSV or Parquet, intervals or per frame."),
    unit: Unit | None = typer.Option(field_default(_V, "unit"),
                                        help="Unit of start/end when the labels have no unit column."),
    normalize: NormalizeMode = typer.Option(
        NormalizeMode(field_default(_V, "normalize")), "--normalize",
        help="How eps' is normalised: a mode of `cornermine normalize --normalize`, which says what each does."),
    clip: float = typer.Option(field_default(_V, "clip"), "--clip", metavar="Q",
                               help="Percentile that the quantile modes map to 1."),
    smooth: float = typer.Option(field_default(_V, "smooth"), metavar="SECONDS",
                                 help="Score by a causal moving average of eps' over this many seconds, 0 = off."),
    theta: float | None = typer.Option(field_default(_V, "theta"), metavar="THETA",
                                          help="Report FAR and FRR at this threshold on eps."),
    target_far: float = typer.Option(field_default(_V, "target_far"), metavar="FAR",
                                     help="Report the smallest theta whose FAR is at most this."),
    selection: Selection = None,
    spacing: Selection = None,
    ablate: bool = typer.Option(field_default(_V, "ablate"), "--ablate",
                                help="Also score by each ingredient of eps."),
    only_labelled: bool = typer.Option(field_default(_V, "only_labelled"), "--only-labelled",
                                       help="Evaluate only videos the labels name (default: all are)."),
    group_by: str | None = typer.Option(
        field_default(_V, "group_by"), "--group-by", metavar="SPEC",
        help=f"{GROUP_BY_HELP}; default: the corpus' setting where --normalize groups, else "
             f"{DEFAULT_GROUP_BY}"),
    eps_source: str | None = typer.Option(
        field_default(_V, "eps_source"), "--eps-source", metavar="COLUMN",
        help="Stored score column the main score normalises (eps_prime is the paper's); "
             "default: the corpus' eps source"),
    as_json: bool = typer.Option(False, "--json", help="Print one JSON object instead of the table."),
    plot: Path | None = typer.Option(None, metavar="DIR",
                                        help="Write roc.png and score timelines into this folder."),
    quiet: bool = quiet_option("no progress bars, no table"),
) -> None:
    """Frame-level ROC AUC, AP, FAR/FRR and the event view (best frame per video, top-k event
    recall and precision) of OUT's scores against LABELS.

    Example: cornermine evaluate /data/cm --labels incidents.csv --unit seconds --top 50 --ablate
    """
    cfg = EvalConfig(unit=unit.value if unit else None, normalize=normalize.value, clip=clip,
                     smooth=smooth,
                     theta=theta, target_far=target_far, selection=selection, ablate=ablate,
                     only_labelled=only_labelled, eps_source=eps_source, group_by=group_by,
                     spacing=spacing)
    set_quiet(quiet)
    from cornermine.api import evaluate  # pandas: only once an evaluation runs

    report = evaluate(out, labels, cfg, plot_dir=plot, progress=show_progress(quiet))
    if as_json:  # kept as the indented document it always was
        typer.echo(json.dumps(report.to_dict(), indent=2))
    else:
        emit_summary("evaluate_summary", format_report(report), report.to_dict(), quiet=quiet)
