"""``cornermine scan``: videos in, per-frame corner-case scores out."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import typer

from ..api import ScanSummary, scan
from ..config import ScanConfig, parse_relevant, parse_scales, parse_size
from ..errors import EXIT_OK, EXIT_PARTIAL
from .common import handle_errors


def config_from_flags(**flags) -> ScanConfig:
    """A ScanConfig from the flags the user gave (None = not given)."""
    given = {k: v for k, v in flags.items() if v is not None}
    parsers = {"size": parse_size, "seg_size": parse_size, "relevant": parse_relevant,
               "seg_scales": parse_scales}
    for key, parse in parsers.items():
        if key in given:
            given[key] = parse(given[key])
    return ScanConfig(**given)


def format_summary(s: ScanSummary) -> str:
    """The one-screen end-of-scan report."""
    c = s.corpus
    lines = [
        f"scanned {s.videos_scanned} video(s), skipped {s.videos_skipped} unchanged, "
        f"failed {s.videos_failed}: {s.frames_scanned} frames in {s.seconds:.1f} s "
        f"({s.fps:.1f} frames/s)",
        f"corpus: {c.get('n_videos', 0)} video(s), {c.get('n_frames', 0)} frames, "
        f"{c.get('n_scored_frames', 0)} scored; eps' range "
        f"[{c.get('eps_prime_min', float('nan')):.4g}, {c.get('eps_prime_max', float('nan')):.4g}]"
        f" -> {s.out / 'corpus.parquet'}",
    ]
    if s.top:
        lines.append("top frames by eps:")
        lines.append(f"  {'eps':>6}  {'time_s':>8}  {'frame':>6}  path")
        for r in s.top:
            lines.append(f"  {r['eps']:6.3f}  {r['time_s']:8.2f}  {r['frame']:6d}  {r['path']}")
    for f in s.failures:
        lines.append(f"FAILED {f['path']} ({f['stage']}): {f['reason']}")
    if s.failures:
        lines.append(f"{len(s.failures)} video(s) failed; see {s.out / 'errors.parquet'}")
    return "\n".join(lines)


@handle_errors
def scan_cli(
    roots: List[Path] = typer.Argument(..., help="Video files or folders to scan (recursively)."),
    out: Path = typer.Option(..., "--out", "-o", help="Output folder for the score tables."),
    predictor: Optional[str] = typer.Option(None, help="last | flow | ae:PATH  [default: flow]"),
    segmenter: Optional[str] = typer.Option(
        None, help="espnetv2 | none | torchscript:PATH | onnx:PATH  [default: espnetv2]"),
    relevant: Optional[str] = typer.Option(
        None, help="Comma-separated relevant Cityscapes classes  "
                   "[default: person,rider,car,truck,bus,train,motorcycle,bicycle]"),
    size: Optional[str] = typer.Option(None, help="Analysis size WxH  [default: 512x256]"),
    fps: Optional[float] = typer.Option(None, help="Resample to this many frames/s  [default: native]"),
    image_fps: Optional[float] = typer.Option(None, help="Frame rate of image-sequence folders  [default: 10]"),
    batch: Optional[int] = typer.Option(None, help="Frames per decoded chunk  [default: 16]"),
    history: Optional[int] = typer.Option(None, help="Previous frames the predictor sees (n)  [default: 8]"),
    blur: Optional[int] = typer.Option(None, help="Gaussian blur kernel in pixels, 0 = off  [default: 10]"),
    patch: Optional[int] = typer.Option(None, help="Patch size P for localisation  [default: 32]"),
    smooth: Optional[float] = typer.Option(None, help="Causal moving average of eps' in seconds, 0 = off  [default: 0]"),
    seg_size: Optional[str] = typer.Option(None, help="Segmentation input size WxH  [default: 1024x512]"),
    seg_scales: Optional[str] = typer.Option(None, help="Multi-scale inference, e.g. 0.75,1,1.25  [default: 1]"),
    seg_weights: Optional[Path] = typer.Option(None, help="Segmentation weights file (skips model lookup)."),
    class_map: Optional[Path] = typer.Option(None, help="JSON file mapping model outputs to Cityscapes trainIds."),
    device: Optional[str] = typer.Option(None, help="auto | cpu | cuda  [default: auto]"),
    prune: bool = typer.Option(False, "--prune", help="Drop tables of videos that no longer exist."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bars."),
) -> None:
    """Score every frame of every video below ROOTS; write OUT/scores/ and OUT/corpus.parquet.

    Example: cornermine scan /data/drives --out /data/cm --segmenter none
    """
    cfg = config_from_flags(
        predictor=predictor, segmenter=segmenter, relevant=relevant, size=size, fps=fps,
        image_fps=image_fps, batch=batch, history=history, blur=blur, patch=patch,
        smooth=smooth, seg_size=seg_size, seg_scales=seg_scales,
        seg_weights=str(seg_weights) if seg_weights else None,
        class_map=str(class_map) if class_map else None, device=device,
    )
    summary = scan(roots, out, cfg, progress=False if quiet else None, prune=prune)
    typer.echo(format_summary(summary))
    raise typer.Exit(EXIT_PARTIAL if summary.failures else EXIT_OK)
