"""Streaming decode: probe a video and yield its frames in chunks at source resolution.

Decoding uses OpenCV's FFmpeg backend. ``time_s`` is ``frame / fps`` where the
container's timestamp of the frame agrees with it (within :data:`SNAP_S`: a constant
frame rate, as dashcam recordings have), else the container's timestamp (a variable
frame rate, as phones record), so that seconds in the corpus are seconds of the video.
``to_analysis_grey`` brings a chunk to the analysis size in greyscale (BT.601, area
averaging).
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from cornermine.errors import InputError
from cornermine.store.names import is_text, one_line
from cornermine.video.discover import VideoRef, image_files, not_regular_reason

# FFmpeg and OpenCV print decoder complaints straight to stderr (one line per bad
# packet), which floods cron and JSON logs. A broken file is reported once instead:
# a row in errors.parquet and one log line. Set OPENCV_FFMPEG_LOGLEVEL to see them.
os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
if "OPENCV_LOG_LEVEL" not in os.environ:
    # cv2.utils.logging is missing from some builds (4.12); cv2.setLogLevel is in all 4.x.
    _cv_log = getattr(getattr(cv2, "utils", None), "logging", None)
    if _cv_log is not None:
        _cv_log.setLogLevel(_cv_log.LOG_LEVEL_ERROR)
    else:
        cv2.setLogLevel(2)  # LOG_LEVEL_ERROR


@dataclass(frozen=True)
class VideoInfo:
    """Source properties: fps in frames/s, size in pixels. ``frame_count`` is the
    container's claim and may be approximate for some codecs."""

    fps: float
    frame_count: int
    width: int
    height: int


@dataclass(frozen=True)
class Chunk:
    """A run of consecutive decoded frames.

    rgb: (N, H, W, 3) uint8 RGB at source resolution.
    frame: (N,) int64 0-based frame indices in the source.
    time_s: (N,) float64 timestamps in seconds.
    """

    rgb: np.ndarray
    frame: np.ndarray
    time_s: np.ndarray


PROC_FD = Path("/proc/self/fd")


@contextlib.contextmanager
def decoder_name(path: Path) -> Iterator[str]:
    """A name of ``path`` that any decoder can take, valid while the context is open.

    A name that is UTF-8 text without control characters is passed as it is. Any other
    (bytes that are not UTF-8, line breaks: names the OS allows) would reach OpenCV or
    FFmpeg as a string they cannot encode (OpenCV crashes on it), so the file is opened
    here and the decoder gets ``/proc/self/fd/N``, or, without ``/proc``, an ASCII
    symbolic link in a private temporary folder.
    """
    name = str(path)
    if is_text(name) and name.isprintable():
        yield name
        return
    if PROC_FD.is_dir():
        fd = os.open(path, os.O_RDONLY)
        try:
            yield str(PROC_FD / str(fd))
        finally:
            os.close(fd)
        return
    folder = tempfile.mkdtemp(prefix="cornermine-open-")
    try:
        link = os.path.join(folder, "source" + "".join(c for c in path.suffix if c.isalnum() or c == "."))
        os.symlink(os.path.abspath(path), link)
        yield link
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def _open_capture(path: Path) -> cv2.VideoCapture:
    why = not_regular_reason(path)
    if why:
        raise InputError(f"{one_line(str(path))}: {why}")
    if not os.access(path, os.R_OK):
        raise InputError(f"cannot read {one_line(str(path))}: permission denied")
    if path.stat().st_size == 0:
        raise InputError(f"{one_line(str(path))} is empty (0 bytes)")
    try:
        with open(path, "rb") as fh:
            fh.read(1)
    except OSError as exc:
        raise InputError(f"cannot read {one_line(str(path))}: {exc.strerror}") from None
    # FFmpeg opens its own descriptor of the file, so the name may go once it is open.
    with decoder_name(path) as name:
        cap = cv2.VideoCapture(name, cv2.CAP_FFMPEG)
    if not cap.isOpened():
        raise InputError(f"{one_line(str(path))} is not a readable video (the decoder could not open it)")
    return cap


def probe(ref: VideoRef, image_fps: float = 10.0) -> VideoInfo:
    """Read the source properties and check that the first frame decodes."""
    if ref.kind == "images":
        files = image_files(ref.path, os.listdir(ref.path))
        first = read_image(files[0])
        return VideoInfo(float(image_fps), len(files), first.shape[1], first.shape[0])
    cap = _open_capture(ref.path)
    try:
        fps = cap.get(cv2.CAP_PROP_FPS)
        count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        ok, frame = cap.read()
        if not ok or frame is None:
            raise InputError(f"{one_line(str(ref.path))} has no decodable frame")
        if not (fps and np.isfinite(fps) and 0 < fps <= 1000):
            raise InputError(f"{one_line(str(ref.path))} reports no usable frame rate ({fps})")
        return VideoInfo(float(fps), max(count, 0), frame.shape[1], frame.shape[0])
    finally:
        cap.release()


def read_image(path: Path) -> np.ndarray:
    """(H, W, 3) uint8 BGR, as OpenCV decodes; InputError if it is not an image."""
    with decoder_name(path) as name:
        img = cv2.imread(name, cv2.IMREAD_COLOR)
    if img is None:
        raise InputError(f"{one_line(str(path))} is not a readable image")
    return img


SNAP_S = 1e-3  # a container timestamp this close to frame / fps is taken to be it


class FrameClock:
    """``time_s`` of each decoded frame from its index and the container's timestamp.

    ``frame / fps`` where the two agree within :data:`SNAP_S` (so that constant-rate
    videos get exact multiples of 1/fps), else the container's timestamp. Timestamps
    that do not increase (a stream without them reads 0 throughout) are not used for
    the rest of the video. ``max_offset`` (s): how far ``frame / fps`` was from the
    timestamps used.
    """

    def __init__(self, fps: float) -> None:
        self.fps, self.last, self.usable, self.max_offset = fps, -math.inf, True, 0.0

    def __call__(self, index: int, stamp: float | None) -> float:
        nominal = index / self.fps
        if stamp is None or not self.usable:
            return nominal
        if not math.isfinite(stamp) or stamp <= self.last:
            self.usable = False
            return nominal
        self.last = stamp
        offset = abs(stamp - nominal)
        if offset <= SNAP_S:
            return nominal
        self.max_offset = max(self.max_offset, offset)
        return stamp


def keep_frame(index: int, src_fps: float, out_fps: float | None) -> bool:
    """Whether source frame ``index`` survives resampling to ``out_fps``.

    A frame is kept when it is the first to fall into a new output slot of
    length 1/out_fps seconds; out_fps >= src_fps keeps every frame.
    """
    if out_fps is None or out_fps >= src_fps:
        return True
    slot = int(np.floor(index * out_fps / src_fps + 1e-9))
    prev = int(np.floor((index - 1) * out_fps / src_fps + 1e-9)) if index > 0 else -1
    return slot != prev


def iter_chunks(ref: VideoRef, batch: int = 16, fps: float | None = None,
                image_fps: float = 10.0) -> Iterator[Chunk]:
    """Decode ``ref`` in chunks of at most ``batch`` kept frames.

    Frames are RGB at source resolution; ``fps`` resamples by dropping frames
    (never duplicating). Frame indices and times refer to the source.
    """
    info = probe(ref, image_fps)
    src_fps = info.fps
    clock = FrameClock(src_fps)
    buf: list[np.ndarray] = []
    idx: list[int] = []
    times: list[float] = []

    def flush() -> Chunk:
        chunk = Chunk(
            rgb=np.stack(buf),
            frame=np.asarray(idx, dtype=np.int64),
            time_s=np.asarray(times, dtype=np.float64),
        )
        buf.clear()
        idx.clear()
        times.clear()
        return chunk

    shape: tuple[int, ...] | None = None
    for i, bgr, stamp in _decode(ref, src_fps, fps):
        if shape is None:
            shape = bgr.shape
        elif bgr.shape != shape:
            # Image folders may mix sizes; bring every frame to the first one's.
            bgr = cv2.resize(bgr, (shape[1], shape[0]), interpolation=cv2.INTER_AREA)
        buf.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
        idx.append(i)
        times.append(clock(i, stamp))
        if len(buf) == batch:
            yield flush()
    if buf:
        yield flush()


def _decode(ref: VideoRef, src_fps: float, out_fps: float | None
            ) -> Iterator[tuple[int, np.ndarray, float | None]]:
    """(source index, BGR frame, container timestamp in s or None) for every kept frame."""
    if ref.kind == "images":
        for i, f in enumerate(image_files(ref.path, os.listdir(ref.path))):
            if keep_frame(i, src_fps, out_fps):
                yield i, read_image(f), None
        return
    cap = _open_capture(ref.path)
    try:
        i = 0
        while True:
            if keep_frame(i, src_fps, out_fps):
                ok, frame = cap.read()
                if not ok:
                    break
                # the presentation time of this frame, from its container (start at 0)
                yield i, frame, cap.get(cv2.CAP_PROP_POS_MSEC) / 1000.0
            elif not cap.grab():  # skipped frames are demuxed but not converted
                break
            i += 1
    finally:
        cap.release()


def to_analysis_grey(rgb: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """(N, H, W, 3) uint8 RGB -> (N, h, w) uint8 greyscale at ``size`` = (w, h).

    Resizes with area averaging (the right filter for down-scaling), then
    converts with OpenCV's BT.601 luma weights.
    """
    w, h = size
    out = np.empty((rgb.shape[0], h, w), dtype=np.uint8)
    for k, frame in enumerate(rgb):
        small = cv2.resize(frame, (w, h), interpolation=cv2.INTER_AREA)
        out[k] = cv2.cvtColor(small, cv2.COLOR_RGB2GRAY)
    return out
