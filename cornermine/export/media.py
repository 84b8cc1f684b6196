"""Media output of an export: MP4 clip writers, PNG/JPEG frames, thumbnails.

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
from fractions import Fraction
from pathlib import Path

import cv2
import numpy as np

from cornermine.errors import UsageError
from cornermine.store.files import atomic_file, commit_file, temporary_path

log = logging.getLogger(__name__)

H264_ENCODERS = ("libx264", "libopenh264", "h264")
CODECS = ("auto", "h264", "mp4v")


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
        self.tmp = temporary_path(self.path)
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
        commit_file(self.tmp, self.path)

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
