"""``cornermine normalize``: rebuild the corpus from stored eps' without any model."""

from __future__ import annotations

from pathlib import Path

import typer

from ..api import normalize
from .common import handle_errors


@handle_errors
def normalize_cli(
    out: Path = typer.Argument(..., help="Output folder of an earlier scan."),
) -> None:
    """Recompute eps = (eps' - min)/(max - min) over every scored frame in OUT.

    Example: cornermine normalize /data/cm
    """
    meta = normalize(out)
    typer.echo(
        f"normalised {meta['n_videos']} video(s), {meta['n_frames']} frames "
        f"({meta['n_scored_frames']} scored); eps' range "
        f"[{meta['eps_prime_min']:.4g}, {meta['eps_prime_max']:.4g}] -> {Path(out) / 'corpus.parquet'}"
    )
