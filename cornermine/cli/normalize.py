"""``cornermine normalize``: rebuild the corpus from stored eps' without any model."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from cornermine.api import (
    DEFAULT_CLIP,
    DEFAULT_SOURCE,
    GROUP_BY_HELP,
    CorpusSettings,
    groups_phrase,
    range_text,
)
from cornermine.api import normalize as api_normalize
from cornermine.cli.common import NormalizeMode, emit_summary, handle_errors


@handle_errors
def normalize_cli(
    out: Path = typer.Argument(..., help="Output folder of an earlier scan."),
    smooth: Optional[float] = typer.Option(
        None, metavar="SECONDS",
        help="Add eps_smooth: causal moving average of eps' over this many seconds, "
             "0 = none; default: the scan's --smooth, else the corpus' last setting"),
    normalize: Optional[NormalizeMode] = typer.Option(
        None, "--normalize", help="Min-max over the whole corpus (the paper's offline mode) or "
                                  "within each video; robust: each video standardised by its "
                                  "median and MAD, then min-max over the corpus (ranks mixed "
                                  "archives by surprise, not by scene); robust-causal: the same with the "
                                  "median and MAD of the 750 frames before each frame (online-safe); "
                                  "quantile / video-quantile: "
                                  "the --clip percentile maps to 1, clipped above; default: the "
                                  "corpus' last setting, else corpus"),
    clip: Optional[float] = typer.Option(
        None, "--clip", metavar="Q", help="Percentile Q (0-100] that the quantile modes map to "
                                          f"1; default: {DEFAULT_CLIP:g}"),
    group_by: Optional[str] = typer.Option(
        None, "--group-by", metavar="SPEC",
        help=f"{GROUP_BY_HELP}; default: the corpus' last setting, else video"),
    eps_source: Optional[str] = typer.Option(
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
    groups = f", grouped by {meta['group_by']} ({groups_phrase(len(meta['groups']))})" if meta.get("groups") else ""
    extra = f"; eps_smooth over {meta['smooth']:g} s" if meta.get("smooth") else ""
    if meta.get("clip") is not None:
        extra += f"; {meta['clip']:g}th percentile -> 1"
        if meta.get("eps_prime_q") is not None:
            extra += f" ({meta['eps_source']} {meta['eps_prime_q']:.4g})"
    text = (f"normalised {meta['n_videos']} video(s), {meta['n_frames']} frames "
            f"({meta['n_scored_frames']} scored) per {meta['normalize']}{groups}; "
            f"{range_text(meta)}{extra} "
            f"-> {Path(out) / 'corpus.parquet'}; eps from {meta['eps_source']}")
    unlike = CorpusSettings.of(meta).not_the_papers()
    if unlike:
        text += "\nnot the paper's method: " + "; ".join(unlike)
    data = {"out": str(out), **{k: v for k, v in meta.items() if k not in ("videos", "group_cache")}}
    emit_summary("normalize_summary", text, data, quiet=quiet)
