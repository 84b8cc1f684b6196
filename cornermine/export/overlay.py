"""The review overlay of ``export --overlay`` and the report's stills: patch-eps heat map,
relevant-class mask outline, peak-patch box, the stored objects (flow-cue objects and the
detector's tracks) and a label, drawn on a source frame."""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

import cv2
import numpy as np

if TYPE_CHECKING:
    from cornermine.corpus.meta import CorpusMeta
    from cornermine.store.tables import FrameObject

log = logging.getLogger(__name__)

MASK_COLOUR = (0, 255, 255)  # RGB cyan outline of the relevant-class mask
BOX_COLOUR = (80, 255, 80)
OBJECT_COLOUR = (255, 64, 255)  # RGB magenta boxes of the tracked objects (cornermine.cues)
# RGB colours of the detector's tracks, one per track id in turn, none like the others above,
# so that neighbouring tracks stand apart and a track keeps its colour through the clip
TRACK_COLOURS = ((255, 160, 0), (255, 255, 0), (64, 160, 255), (255, 64, 64), (255, 255, 255),
                 (0, 200, 160))


def overlay_segmenter(meta: CorpusMeta):
    """The scan's segmenter (from the corpus metadata ``meta``) and its fingerprint, for
    overlay masks; ``(None, "none")`` for a scan made with ``--segmenter none``."""
    if (meta.config or {}).get("segmenter", "none") == "none":  # as stored: absent is none
        return None, "none"
    from cornermine.segment.build import build_segmenter

    scfg = meta.scan_config()
    seg = build_segmenter(scfg, features=False)  # masks only: no feature-output export
    used = dict(scfg.model_fingerprints).get("segmenter")
    if used and used != seg.fingerprint:
        log.warning("segmenter %s differs from the scan's (%s); overlay masks may not match "
                    "the scores", seg.fingerprint, used)
    return seg, seg.fingerprint


def heat_image(patch_scores: np.ndarray, grid: tuple[int, int], patch: int,
               analysis_wh: tuple[int, int], source_wh: tuple[int, int]) -> np.ndarray:
    """(rows*cols,) patch values -> (H, W) float32 at source size, one flat block per patch."""
    rows, cols = grid
    aw, ah = analysis_wh
    cells = np.nan_to_num(np.asarray(patch_scores, np.float32).reshape(rows, cols), nan=0.0)
    full = np.repeat(np.repeat(cells, patch, axis=0), patch, axis=1)[:ah, :aw]
    return cv2.resize(full, source_wh, interpolation=cv2.INTER_NEAREST)


def object_caption(o: FrameObject) -> tuple[str, tuple[int, int, int]]:
    """(text, RGB colour) drawn beside a stored object: a detector track's class and id
    (``car #12``), in its track's colour; a flow-cue object's event and score, in magenta."""
    if o.track is None:
        return f"{o.event} {o.score:.2f}", OBJECT_COLOUR
    return f"{o.label} #{o.track}", TRACK_COLOURS[int(o.track) % len(TRACK_COLOURS)]


def draw_overlay(rgb: np.ndarray, heat: np.ndarray | None, vmax: float, mask: np.ndarray | None,
                 box: tuple[int, int, int, int] | None, label: str,
                 objects: list[FrameObject] | None = None) -> np.ndarray:
    """The review picture of one frame.

    rgb: (H, W, 3) uint8 RGB. heat: (H, W) patch eps at source size or None;
    it is shown with the inferno colour map, opacity rising with heat / vmax.
    mask: (h, w) bool relevant-class mask at any size (outlined in cyan) or
    None. box: (x0, y0, x1, y1) source pixels of the peak patch or None.
    objects: the frame's stored objects (:class:`cornermine.store.tables.FrameObject`, the
    box as fractions of the frame) or None: flow-cue objects boxed in magenta with their
    event and score, detector tracks in their track's colour with class and track id.
    """
    h, w = rgb.shape[:2]
    out = np.ascontiguousarray(rgb).copy()
    if heat is not None and vmax > 0:
        v = np.clip(heat.astype(np.float32) / np.float32(vmax), 0.0, 1.0)
        colour = cv2.applyColorMap((v * 255).astype(np.uint8), cv2.COLORMAP_INFERNO)
        colour = np.ascontiguousarray(colour[..., ::-1])
        alpha = 0.65 * v
        out = cv2.blendLinear(colour, out, alpha, 1.0 - alpha)
    if mask is not None:
        m = cv2.resize(mask.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST)
        contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        cv2.drawContours(out, contours, -1, MASK_COLOUR, max(1, h // 270))
    if box is not None:
        cv2.rectangle(out, box[:2], (box[2] - 1, box[3] - 1), BOX_COLOUR, max(1, h // 180))
    scale = max(0.4, h / 900)
    for o in objects or ():
        text, colour = object_caption(o)
        p0 = (int(round(o.x0 * w)), int(round(o.y0 * h)))
        p1 = (max(p0[0], int(round(o.x1 * w)) - 1), max(p0[1], int(round(o.y1 * h)) - 1))
        cv2.rectangle(out, p0, p1, colour, max(1, h // 270))
        cv2.putText(out, text, (p0[0], max(p0[1] - 4, 12)),
                    cv2.FONT_HERSHEY_SIMPLEX, scale * 0.8, colour, 1, cv2.LINE_AA)
    (tw, th), base = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
    cv2.rectangle(out, (0, 0), (tw + 12, th + base + 12), (0, 0, 0), -1)
    cv2.putText(out, label, (6, th + 6), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 1,
                cv2.LINE_AA)
    return out
