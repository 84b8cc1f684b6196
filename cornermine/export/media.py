"""Media output of an export: MP4 clip writers, PNG/JPEG frames, the review overlay.

Codecs (``--codec``): ``auto`` picks the first H.264 encoder that PyAV's FFmpeg
build offers (``libx264``, ``libopenh264``, ``h264``) and writes yuv420p MP4 with
``+faststart``, which browsers and common players play. Without one (or with
``--codec mp4v``) clips are written by OpenCV as MPEG-4 Part 2 (``mp4v``); VLC
and ffmpeg play those, most browsers do not. yuv420p needs even sides, so an
odd width or height is padded by one replicated pixel column/row. Two fresh
encodes of one clip show the same frames but need not be byte-identical
(x264 is not bit-reproducible here); an export re-run into the same DEST keeps
its unchanged clips untouched instead of re-encoding them.

Every file is written under a temporary name in its final folder and renamed
into place, so a killed export never leaves a half-written clip under a final name.
"""

from __future__ import annotations

import logging
import os
from fractions import Fraction
from pathlib import Path

import cv2
import numpy as np

from ..errors import UsageError
from ..store import atomic_file

log = logging.getLogger(__name__)

H264_ENCODERS = ("libx264", "libopenh264", "h264")
CODECS = ("auto", "h264", "mp4v")
MASK_COLOUR = (0, 255, 255)  # RGB cyan outline of the relevant-class mask
BOX_COLOUR = (80, 255, 80)


def tmp_path(path: Path) -> Path:
    """A temporary sibling of ``path`` that keeps its extension (encoders pick formats by it)."""
    return path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix}")


def h264_encoder() -> str | None:
    """The first usable H.264 encoder of PyAV's FFmpeg build, or None."""
    try:
        import av
    except ImportError:
        return None
    for name in H264_ENCODERS:
        try:
            av.codec.Codec(name, "w")
        except Exception:  # noqa: BLE001 - PyAV raises several types for a missing codec
            continue
        return name
    return None


def resolve_codec(codec: str) -> str:
    """``auto`` | ``h264`` | ``mp4v`` -> an encoder name (``libx264`` ... or ``mp4v``)."""
    if codec not in CODECS:
        raise UsageError(f"--codec must be one of {', '.join(CODECS)}, got {codec!r}")
    if codec == "mp4v":
        return "mp4v"
    enc = h264_encoder()
    if enc is None and codec == "h264":
        raise UsageError("--codec h264: this PyAV/FFmpeg build has no H.264 encoder "
                         "(libx264/libopenh264); use --codec mp4v or install PyAV wheels")
    if enc is None:
        log.warning("no H.264 encoder found; writing MPEG-4 Part 2 (mp4v) clips, "
                    "which most browsers cannot play")
        return "mp4v"
    return enc


def even_pad(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) -> (H + H%2, W + W%2, 3), padding by edge replication."""
    h, w = rgb.shape[:2]
    if h % 2 == 0 and w % 2 == 0:
        return rgb
    return np.pad(rgb, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")


class ClipWriter:
    """Write RGB frames of one size to an MP4 at ``fps`` frames/s, atomically.

    Call :meth:`write` per (H, W, 3) uint8 RGB frame, then :meth:`close` (renames
    into place) or :meth:`abort` (removes the temporary file).
    """

    def __init__(self, path: Path, fps: float, encoder: str) -> None:
        self.path, self.fps, self.encoder = Path(path), fps, encoder
        self.tmp = tmp_path(self.path)
        self.frames = 0
        self._av = self._cv = self._stream = None

    def _open(self, h: int, w: int) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if self.encoder == "mp4v":
            self._cv = cv2.VideoWriter(str(self.tmp), cv2.VideoWriter_fourcc(*"mp4v"),
                                       self.fps, (w, h))
            if not self._cv.isOpened():
                raise OSError(f"OpenCV cannot open an mp4v writer for {self.tmp}")
            return
        import av

        self._av = av.open(str(self.tmp), mode="w", format="mp4",
                           options={"movflags": "+faststart"})
        s = self._av.add_stream(self.encoder, rate=Fraction(self.fps).limit_denominator(1001))
        s.width, s.height, s.pix_fmt = w, h, "yuv420p"
        if self.encoder == "libx264":
            s.options = {"crf": "20", "preset": "veryfast"}
        self._stream = s

    def write(self, rgb: np.ndarray) -> None:
        frame = even_pad(np.ascontiguousarray(rgb))
        if self._av is None and self._cv is None:
            self._open(*frame.shape[:2])
        if self._cv is not None:
            self._cv.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
        else:
            import av

            # RGB -> I420 (BT.601) by OpenCV into a fresh array: swscale's result
            # depends on the input's memory alignment, which would make clips
            # differ between runs, and the encoder may keep the frame for look-ahead.
            yuv = cv2.cvtColor(frame, cv2.COLOR_RGB2YUV_I420)
            vf = av.VideoFrame.from_ndarray(yuv, format="yuv420p")
            for packet in self._stream.encode(vf):
                self._av.mux(packet)
        self.frames += 1

    def close(self) -> None:
        if self._cv is not None:
            self._cv.release()
        elif self._av is not None:
            for packet in self._stream.encode(None):
                self._av.mux(packet)
            self._av.close()
        if self.frames == 0:
            self.abort()
            raise OSError(f"no frames were decoded for {self.path.name}")
        os.replace(self.tmp, self.path)

    def abort(self) -> None:
        try:
            if self._cv is not None:
                self._cv.release()
            elif self._av is not None:
                self._av.close()
        except Exception:  # noqa: BLE001 - the file is being thrown away anyway
            pass
        self.tmp.unlink(missing_ok=True)


def write_image(path: Path, rgb: np.ndarray, quality: int = 90) -> None:
    """Write (H, W, 3) uint8 RGB as PNG or JPEG (by suffix), atomically."""
    params = [cv2.IMWRITE_JPEG_QUALITY, quality] if path.suffix.lower() in (".jpg", ".jpeg") else []
    with atomic_file(path) as tmp:
        if not cv2.imwrite(str(tmp), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), params):
            raise OSError(f"cannot write {path}")


def heat_image(patch_scores: np.ndarray, grid: tuple[int, int], patch: int,
               analysis_wh: tuple[int, int], source_wh: tuple[int, int]) -> np.ndarray:
    """(rows*cols,) patch values -> (H, W) float32 at source size, one flat block per patch."""
    rows, cols = grid
    aw, ah = analysis_wh
    cells = np.nan_to_num(np.asarray(patch_scores, np.float32).reshape(rows, cols), nan=0.0)
    full = np.repeat(np.repeat(cells, patch, axis=0), patch, axis=1)[:ah, :aw]
    return cv2.resize(full, source_wh, interpolation=cv2.INTER_NEAREST)


def draw_overlay(rgb: np.ndarray, heat: np.ndarray | None, vmax: float, mask: np.ndarray | None,
                 box: tuple[int, int, int, int] | None, label: str) -> np.ndarray:
    """The review picture of one frame.

    rgb: (H, W, 3) uint8 RGB. heat: (H, W) patch eps at source size or None;
    it is shown with the inferno colour map, opacity rising with heat / vmax.
    mask: (h, w) bool relevant-class mask at any size (outlined in cyan) or
    None. box: (x0, y0, x1, y1) source pixels of the peak patch or None.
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
    (tw, th), base = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
    cv2.rectangle(out, (0, 0), (tw + 12, th + base + 12), (0, 0, 0), -1)
    cv2.putText(out, label, (6, th + 6), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 1,
                cv2.LINE_AA)
    return out


def thumbnail(rgb: np.ndarray, width: int = 480) -> np.ndarray:
    """(H, W, 3) resized to exactly ``width`` pixels wide, keeping the aspect ratio.

    Larger frames are area-filtered down; smaller ones are enlarged (bilinear)
    so that a review page never shows a postage stamp.
    """
    h, w = rgb.shape[:2]
    if w == width:
        return rgb
    interp = cv2.INTER_AREA if w > width else cv2.INTER_LINEAR
    return cv2.resize(rgb, (width, max(2, round(h * width / w))), interpolation=interp)
