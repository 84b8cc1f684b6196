"""``cornermine segment``: colour-coded Cityscapes overlays of an image or a video's frames,
to see what the segmentation model sees (and which pixels are ignored)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from cornermine.errors import InputError, UsageError
from cornermine.store.files import atomic_file
from cornermine.store.layout import prepare_dest, refuse_out_inside, segment_frame_paths
from cornermine.video.discover import IMAGE_EXTS, discover

# OpenCV, the models and the decoder are imported where used: `cornermine segment --help`
# reads segment_media's defaults from this module.
if TYPE_CHECKING:
    from cornermine.config import ScanConfig
    from cornermine.models.registry import ModelLocations
    from cornermine.relevance.ignore import StaticPixelEstimator

IGNORED_COLOUR = (255, 0, 255)  # magenta outline of ignored pixels in overlays


def show_ignored(frame_rgb: np.ndarray, ignored: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 RGB with the ignored pixels ((h, w) bool, nearest-resized to H, W)
    darkened to 40 % and outlined in magenta (``--ignore-mask`` and the automatic estimate)."""
    import cv2

    h, w = frame_rgb.shape[:2]
    mask = ignored.astype(np.uint8)
    if mask.shape != (h, w):
        mask = cv2.resize(mask, (w, h), interpolation=cv2.INTER_NEAREST)
    out = frame_rgb.copy()
    out[mask > 0] = (out[mask > 0] * 0.4).astype(np.uint8)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    cv2.drawContours(out, contours, -1, IGNORED_COLOUR, max(1, h // 240))
    return out


def write_png(path: Path, rgb_or_labels: np.ndarray) -> None:
    import cv2

    img = rgb_or_labels if rgb_or_labels.ndim == 2 else cv2.cvtColor(rgb_or_labels, cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".png", img)
    if not ok:
        raise InputError(f"cannot encode {path.name} as PNG")
    with atomic_file(path) as tmp:
        tmp.write_bytes(buf.tobytes())


def preview_frames(source: Path, frames: list[int] | None, every: int, max_frames: int,
            static: StaticPixelEstimator | None = None, size: tuple[int, int] = (512, 256)):
    """(frame index, (H, W, 3) uint8 RGB, (h, w) bool automatically ignored pixels or None)
    of the selected frames; every decoded frame feeds ``static`` (at the analysis ``size``)."""
    import cv2

    from cornermine.video.decode import iter_chunks, read_image, to_analysis_grey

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
    from cornermine.progress import Progress
    from cornermine.relevance.ignore import StaticPixelEstimator, load_ignore_mask
    from cornermine.segment.base import overlay
    from cornermine.segment.build import build_segmenter

    source, out = Path(source), Path(out)
    refuse_out_inside(out)
    if not source.is_file():
        raise UsageError(f"no such image or video file: {source}")
    if not (0.0 <= alpha <= 1.0) or every < 1 or max_frames < 1:
        raise UsageError("--alpha must lie in 0..1, --every and --max-frames must be >= 1")
    segmenter = build_segmenter(cfg, locations=locations, features=False)  # fails before decoding
    user = load_ignore_mask(cfg.ignore_mask, cfg.size) if cfg.ignore_mask else None
    static = StaticPixelEstimator() if show_auto else None
    if segmenter.name == "none":
        raise UsageError("cornermine segment needs a segmentation model, not --segmenter none")
    prepare_dest(out, "segment")  # marked, so that a scan never takes the PNGs for a video
    written = []
    total = len(set(frames)) if frames else max_frames  # an upper bound without --frames
    with Progress(total, "frames", "frame", bar=progress, event="frame_segmented") as tracker:
        for idx, rgb, auto in preview_frames(source, frames, every, max_frames, static, cfg.size):
            labels = segmenter.segment(rgb[None], rgb.shape[:2])[0]
            # named as the layout check knows them: a DEST whose marker is gone is still not mined
            overlay_path, labels_path = segment_frame_paths(out, source.stem, idx)
            shown = overlay(rgb, labels, alpha)
            ignored = [m for m in (user, auto) if m is not None]
            if ignored:
                shown = show_ignored(shown, np.logical_or.reduce(ignored))
            write_png(overlay_path, shown)
            write_png(labels_path, labels)
            written += [overlay_path, labels_path]
            tracker.done(f"frame {idx}")
    if not written:
        raise InputError(f"{source}: none of the requested frames exist")
    return written
