"""``cornermine segment``: colour-coded Cityscapes overlays of an image or video, to see
what the segmentation model sees."""

from __future__ import annotations

from pathlib import Path

import typer

from cornermine.api import model_locations, segment_media, segmenter_specs
from cornermine.cli.common import emit_summary, handle_errors, set_quiet, show_progress
from cornermine.cli.options import (
    arg_default,
    deprecated_alias,
    field_default,
    prefer,
    quiet_option,
)
from cornermine.config import ScanConfig, parse_scales, parse_size
from cornermine.errors import UsageError
from cornermine.settings import format_value


def _scan_default(name: str) -> str:
    return format_value(field_default(ScanConfig, name))


def _media_default(name: str):
    return arg_default(segment_media, name)


@handle_errors
def segment_cli(
    source: Path = typer.Argument(..., help="An image (.png/.jpg) or a video file."),
    dest: Path | None = typer.Option(None, "--dest", "-d", metavar="DIR",
                                        help="Folder for the overlay and label PNGs."),
    old_out: Path | None = deprecated_alias("--out", "-o", instead="--dest"),
    segmenter: str = typer.Option(_scan_default("segmenter"), metavar="SPEC",
                                  help=segmenter_specs(with_none=False)),
    seg_size: str = typer.Option(_scan_default("seg_size"), metavar="WxH",
                                 help="Segmentation input size."),
    seg_scales: str = typer.Option(_scan_default("seg_scales"), metavar="SCALES",
                                   help="Multi-scale inference, e.g. 0.75,1,1.25."),
    seg_weights: Path | None = typer.Option(None, metavar="PATH",
                                               help="Segmentation weights file (skips model lookup)."),
    class_map: Path | None = typer.Option(None, metavar="PATH",
                                             help="JSON file mapping model outputs to Cityscapes trainIds."),
    device: str = typer.Option(_scan_default("device"), metavar="DEVICE", help="auto | cpu | cuda"),
    frames: str | None = typer.Option(None, metavar="LIST",
                                         help="Comma-separated 0-based frame indices, e.g. 0,20."),
    every: int = typer.Option(_media_default("every"), metavar="N",
                              help="Without --frames: every N-th frame."),
    max_frames: int = typer.Option(_media_default("max_frames"), metavar="N",
                                   help="At most this many frames."),
    alpha: float = typer.Option(_media_default("alpha"), metavar="ALPHA",
                                help="Colour weight in the overlay, 0..1."),
    ignore_mask: Path | None = typer.Option(
        None, metavar="PNG", help="Show this --ignore-mask (non-zero = ignored) in the overlays."),
    auto_mask: bool = typer.Option(
        False, "--auto-mask/--no-auto-mask",
        help="Also show the pixels a scan finds static relative to the camera (videos only)."),
    size: str = typer.Option(_scan_default("size"), metavar="WxH",
                             help="Analysis size of the scan whose ignored pixels are shown."),
    quiet: bool = quiet_option("no progress bars, no file list"),
) -> None:
    """Write colour-coded Cityscapes overlays (and trainId label PNGs) of SOURCE into DEST.

    Example: cornermine segment drive.mp4 --dest /tmp/seg --frames 0,250 --seg-size 512x256
    """
    dest = prefer(dest, old_out, "--out", "--dest")
    if dest is None:
        raise UsageError("no output folder: pass --dest DIR")
    try:
        picked = [int(f) for f in frames.split(",") if f.strip()] if frames else None
    except ValueError:
        raise UsageError(f"--frames must be comma-separated integers, got {frames!r}") from None
    cfg = ScanConfig(segmenter=segmenter, seg_size=parse_size(seg_size), seg_scales=parse_scales(seg_scales),
                     seg_weights=str(seg_weights) if seg_weights else None,
                     class_map=str(class_map) if class_map else None, device=device,
                     ignore_mask=str(ignore_mask) if ignore_mask else None, size=parse_size(size))
    set_quiet(quiet)
    paths = segment_media(source, dest, cfg, frames=picked, every=every, max_frames=max_frames,
                          alpha=alpha, locations=model_locations(),
                          progress=show_progress(quiet), show_auto=auto_mask)
    emit_summary("segment_summary", "\n".join(map(str, paths)),
                 {"source": str(source), "dest": str(dest), "files": [str(p) for p in paths]},
                 quiet=quiet)
