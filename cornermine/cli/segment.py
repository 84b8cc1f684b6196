"""``cornermine segment``: colour-coded Cityscapes overlays of an image or video, to see
what the segmentation model sees."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Optional

import cv2
import numpy as np
import typer

from ..config import ScanConfig, parse_scales, parse_size
from ..errors import InputError, UsageError
from ..models.registry import ModelLocations, default_locations
from ..relevance_stream import StaticPixelEstimator, load_ignore_mask
from ..segment import build_segmenter, overlay, segmenter_specs
from ..progress import Progress
from ..store import atomic_file
from ..video import IMAGE_EXTS, discover, iter_chunks, read_image, to_analysis_grey
from ..config_file import format_value
from .common import emit_summary, handle_errors, set_quiet, show_progress
from .options import arg_default, deprecated_alias, field_default, prefer, quiet_option


IGNORED_COLOUR = (255, 0, 255)  # magenta outline of ignored pixels in overlays


def show_ignored(frame_rgb: np.ndarray, ignored: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 RGB with the ignored pixels ((h, w) bool, nearest-resized to H, W)
    darkened to 40 % and outlined in magenta (``--ignore-mask`` and the automatic estimate)."""
    h, w = frame_rgb.shape[:2]
    mask = ignored.astype(np.uint8)
    if mask.shape != (h, w):
        mask = cv2.resize(mask, (w, h), interpolation=cv2.INTER_NEAREST)
    out = frame_rgb.copy()
    out[mask > 0] = (out[mask > 0] * 0.4).astype(np.uint8)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    cv2.drawContours(out, contours, -1, IGNORED_COLOUR, max(1, h // 240))
    return out


def _write_png(path: Path, rgb_or_labels: np.ndarray) -> None:
    img = rgb_or_labels if rgb_or_labels.ndim == 2 else cv2.cvtColor(rgb_or_labels, cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise InputError(f"cannot encode {path.name} as PNG")
    with atomic_file(path) as tmp:
        tmp.write_bytes(buf.tobytes())


def _frames(source: Path, frames: list[int] | None, every: int, max_frames: int,
            static: StaticPixelEstimator | None = None, size: tuple[int, int] = (512, 256)):
    """(frame index, (H, W, 3) uint8 RGB, (h, w) bool automatically ignored pixels or None)
    of the selected frames; every decoded frame feeds ``static`` (at the analysis ``size``)."""
    if source.suffix.lower() in IMAGE_EXTS:
        yield 0, cv2.cvtColor(read_image(source), cv2.COLOR_BGR2RGB), None
        return
    refs = discover([source])
    if len(refs) != 1 or refs[0].kind != "file":
        raise UsageError(f"{source}: give one image or one video file")
    wanted = set(frames) if frames else None
    done = 0
    for chunk in iter_chunks(refs[0], batch=8):
        auto = static.push(to_analysis_grey(chunk.rgb, size)) if static else [None] * len(chunk.rgb)
        for idx, rgb, ign in zip(chunk.frame.tolist(), chunk.rgb, auto):
            if (idx in wanted) if wanted is not None else idx % every == 0:
                yield idx, rgb, ign
                done += 1
                if done >= max_frames or (wanted is not None and done == len(wanted)):
                    return


def segment_media(source: str | Path, out: str | Path, cfg: ScanConfig, *,
                  frames: list[int] | None = None, every: int = 25, max_frames: int = 20,
                  alpha: float = 0.5, locations: ModelLocations | None = None,
                  progress: bool = False, show_auto: bool = False) -> list[Path]:
    """Segment selected frames of ``source`` and write, per frame, ``<stem>_f<frame>.png``
    (overlay at source resolution) and ``<stem>_f<frame>_labels.png`` (uint8 trainIds,
    255 = void). Returns the written paths.

    frames: explicit 0-based frame indices; else every ``every``-th frame, at most
    ``max_frames``. alpha: weight of the class colours in the overlay, 0..1. ``progress``
    draws a bar over the frames; without it each finished frame is logged (INFO).
    """
    source, out = Path(source), Path(out)
    if not source.is_file():
        raise UsageError(f"no such image or video file: {source}")
    if not (0.0 <= alpha <= 1.0) or every < 1 or max_frames < 1:
        raise UsageError("--alpha must lie in 0..1, --every and --max-frames must be >= 1")
    segmenter = build_segmenter(cfg, locations=locations)  # fails before decoding anything
    user = load_ignore_mask(cfg.ignore_mask, cfg.size) if cfg.ignore_mask else None
    static = StaticPixelEstimator() if show_auto else None
    if segmenter.name == "none":
        raise UsageError("cornermine segment needs a segmentation model, not --segmenter none")
    out.mkdir(parents=True, exist_ok=True)
    written = []
    total = len(set(frames)) if frames else max_frames  # an upper bound without --frames
    with Progress(total, "frames", "frame", bar=progress, event="frame_segmented") as tracker:
        for idx, rgb, auto in _frames(source, frames, every, max_frames, static, cfg.size):
            labels = segmenter.segment(rgb[None], rgb.shape[:2])[0]
            base = out / f"{source.stem}_f{idx:06d}"
            shown = overlay(rgb, labels, alpha)
            ignored = [m for m in (user, auto) if m is not None]
            if ignored:
                shown = show_ignored(shown, np.logical_or.reduce(ignored))
            _write_png(base.with_name(base.name + ".png"), shown)
            _write_png(base.with_name(base.name + "_labels.png"), labels)
            written += [base.with_name(base.name + ".png"),
                        base.with_name(base.name + "_labels.png")]
            tracker.done(f"frame {idx}")
    if not written:
        raise InputError(f"{source}: none of the requested frames exist")
    return written


def _scan_default(name: str) -> str:
    return format_value(field_default(ScanConfig, name))


def _media_default(name: str):
    return arg_default(segment_media, name)


@handle_errors
def segment_cli(
    source: Path = typer.Argument(..., help="An image (.png/.jpg) or a video file."),
    dest: Optional[Path] = typer.Option(None, "--dest", "-d", metavar="DIR",
                                        help="Folder for the overlay and label PNGs."),
    old_out: Optional[Path] = deprecated_alias("--out", "-o", instead="--dest"),
    segmenter: str = typer.Option(_scan_default("segmenter"), metavar="SPEC",
                                  help=segmenter_specs(with_none=False)),
    seg_size: str = typer.Option(_scan_default("seg_size"), metavar="WxH",
                                 help="Segmentation input size."),
    seg_scales: str = typer.Option(_scan_default("seg_scales"), metavar="SCALES",
                                   help="Multi-scale inference, e.g. 0.75,1,1.25."),
    seg_weights: Optional[Path] = typer.Option(None, metavar="PATH",
                                               help="Segmentation weights file (skips model lookup)."),
    class_map: Optional[Path] = typer.Option(None, metavar="PATH",
                                             help="JSON file mapping model outputs to Cityscapes trainIds."),
    device: str = typer.Option(_scan_default("device"), metavar="DEVICE", help="auto | cpu | cuda"),
    frames: Optional[str] = typer.Option(None, metavar="LIST",
                                         help="Comma-separated 0-based frame indices, e.g. 0,20."),
    every: int = typer.Option(_media_default("every"), metavar="N",
                              help="Without --frames: every N-th frame."),
    max_frames: int = typer.Option(_media_default("max_frames"), metavar="N",
                                   help="At most this many frames."),
    alpha: float = typer.Option(_media_default("alpha"), metavar="ALPHA",
                                help="Colour weight in the overlay, 0..1."),
    ignore_mask: Optional[Path] = typer.Option(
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
                          alpha=alpha, locations=default_locations(os.environ),
                          progress=show_progress(quiet), show_auto=auto_mask)
    emit_summary("segment_summary", "\n".join(map(str, paths)),
                 {"source": str(source), "dest": str(dest), "files": [str(p) for p in paths]},
                 quiet=quiet)
