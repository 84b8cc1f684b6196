"""``cornermine normalize``: rebuild the corpus from stored eps' without any model."""

from __future__ import annotations

from pathlib import Path

import typer

from cornermine.api import (
    DEFAULT_CLIP,
    DEFAULT_GROUP_BY,
    DEFAULT_NORMALIZE,
    DEFAULT_SMOOTH,
    DEFAULT_SOURCE,
    GROUP_BY_HELP,
    groups_phrase,
    modes_help,
    range_text,
)
from cornermine.api import normalize as api_normalize
from cornermine.cli.common import NormalizeMode, emit_summary, handle_errors


@handle_errors
def normalize_cli(
    out: Path = typer.Argument(..., help="Output folder of an earlier scan."),
    smooth: float | None = typer.Option(
        None, metavar="SECONDS",
        help="Add eps_smooth: causal moving average of eps' over this many seconds, "
             "0 = off; default: the scan's --smooth, else the corpus' last setting, else (a new "
             f"corpus) {DEFAULT_SMOOTH:g}"),
    normalize: NormalizeMode | None = typer.Option(
        None, "--normalize", help=f"{modes_help()}; default: the corpus' last setting, "
                                  f"else (a new corpus) {DEFAULT_NORMALIZE}"),
    clip: float | None = typer.Option(
        None, "--clip", metavar="Q", help="Percentile Q (0-100] that the quantile modes map to "
                                          f"1; default: {DEFAULT_CLIP:g}"),
    group_by: str | None = typer.Option(
        None, "--group-by", metavar="SPEC",
        help=f"{GROUP_BY_HELP}; default: the corpus' last setting, else {DEFAULT_GROUP_BY}"),
    eps_source: str | None = typer.Option(
        None, "--eps-source", metavar="COLUMN",
        help=f"Stored score column that eps and eps_smooth normalise (eps_prime is the paper's); "
             f"default: the corpus' last setting, else {DEFAULT_SOURCE}"),
    wait: bool = typer.Option(False, "--wait", help="If a scan holds OUT, wait for it instead of "
                                                    "exiting with code 4."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Print nothing but errors."),
) -> None:
    """Recompute eps = (eps' - min)/(max - min) over every scored frame in OUT.

    Example: cornermine normalize /data/cm --smooth 0.5 --normalize quantile --clip 99
    """
    meta = api_normalize(out, wait=float("inf") if wait else 0.0, force=True, smooth=smooth,
                         mode=normalize.value if normalize else None, clip=clip, source=eps_source,
                         group_by=group_by)
    groups = f", grouped by {meta.group_by} ({groups_phrase(len(meta.groups))})" if meta.groups else ""
    extra = f"; eps_smooth over {meta.smooth:g} s" if meta.smooth else ""
    if meta.clip is not None:
        extra += f"; {meta.clip:g}th percentile -> 1"
        if meta.eps_prime_q is not None:
            extra += f" ({meta.eps_source} {meta.eps_prime_q:.4g})"
    text = (f"normalised {meta.n_videos} video(s), {meta.n_frames} frames "
            f"({meta.n_scored_frames} scored) per {meta.normalize}{groups}; "
            f"{range_text(meta)}{extra} "
            f"-> {Path(out) / 'corpus.parquet'}; eps from {meta.eps_source}")
    unlike = meta.settings.not_the_papers()
    if unlike:
        text += "\nnot the paper's method: " + "; ".join(unlike)
    stored = meta.to_dict()  # the JSON summary shows the metadata as stored
    data = {"out": str(out), **{k: v for k, v in stored.items() if k not in ("videos", "group_cache")}}
    emit_summary("normalize_summary", text, data, quiet=quiet)
