"""``cornermine normalize``: rebuild the corpus from stored eps' without any model."""

from __future__ import annotations

from enum import Enum
from pathlib import Path
from typing import Optional

import typer

from ..api import normalize as api_normalize
from .common import handle_errors


class Mode(str, Enum):
    corpus = "corpus"
    video = "video"


@handle_errors
def normalize_cli(
    out: Path = typer.Argument(..., help="Output folder of an earlier scan."),
    smooth: Optional[float] = typer.Option(
        None, help="Add eps_smooth: causal moving average of eps' over this many seconds, "
                   "0 = none  [default: the scan's --smooth, else the corpus' last setting]"),
    normalize: Optional[Mode] = typer.Option(
        None, "--normalize", help="Min-max over the whole corpus (the paper's offline mode) or "
                                  "within each video  [default: the corpus' last setting, else corpus]"),
    wait: bool = typer.Option(False, "--wait", help="If a scan holds OUT, wait for it instead of "
                                                    "exiting with code 4."),
) -> None:
    """Recompute eps = (eps' - min)/(max - min) over every scored frame in OUT.

    Example: cornermine normalize /data/cm --smooth 0.5
    """
    meta = api_normalize(out, wait=float("inf") if wait else 0.0, force=True, smooth=smooth,
                         mode=normalize.value if normalize else None)
    extra = f"; eps_smooth over {meta['smooth']:g} s" if meta.get("smooth") else ""
    typer.echo(
        f"normalised {meta['n_videos']} video(s), {meta['n_frames']} frames "
        f"({meta['n_scored_frames']} scored) per {meta['normalize']}; eps' range "
        f"[{meta['eps_prime_min']:.4g}, {meta['eps_prime_max']:.4g}]{extra} "
        f"-> {Path(out) / 'corpus.parquet'}"
    )
