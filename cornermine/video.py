"""Discovery and streaming decode of videos and image-sequence folders.

``discover`` walks the archive; ``iter_chunks`` decodes one video in chunks of
frames at source resolution, so that memory stays flat however long it is.
Decoding uses OpenCV's FFmpeg backend; timestamps assume a constant frame rate
(``time_s = frame / fps``), as dashcam recordings have.
"""

from __future__ import annotations

import errno
import hashlib
import logging
import os
import re
import stat
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator

import cv2
import numpy as np

from .errors import InputError, UsageError

log = logging.getLogger(__name__)

# FFmpeg and OpenCV print decoder complaints straight to stderr (one line per bad
# packet), which floods cron and JSON logs. A broken file is reported once instead:
# a row in errors.parquet and one log line. Set OPENCV_FFMPEG_LOGLEVEL to see them.
os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
if "OPENCV_LOG_LEVEL" not in os.environ and hasattr(cv2, "utils") and hasattr(cv2.utils, "logging"):
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)

VIDEO_EXTS = frozenset({".mp4", ".mov", ".avi", ".mkv", ".webm", ".m4v", ".ts"})
IMAGE_EXTS = frozenset({".png", ".jpg", ".jpeg"})


@dataclass(frozen=True)
class VideoRef:
    """One video of the archive.

    ``rel_path`` is the path below the scan root, prefixed with the root's own
    name; ``video_id`` hashes it, so it survives moving the archive to another
    mount point. ``kind`` is ``"file"`` or ``"images"`` (a folder of frames).
    """

    path: Path
    kind: str
    rel_path: str
    video_id: str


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


def natural_key(name: str) -> list:
    """Sort key that puts ``frame2.png`` before ``frame10.png``."""
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", name)]


def make_video_id(rel_path: str) -> str:
    """16 hex chars of sha256 over the root-relative path (posix separators)."""
    return hashlib.sha256(rel_path.encode("utf-8")).hexdigest()[:16]


def _is_video(name: str) -> bool:
    return Path(name).suffix.lower() in VIDEO_EXTS


def _image_files(folder: Path, names: Iterable[str]) -> list[Path]:
    imgs = [n for n in names if Path(n).suffix.lower() in IMAGE_EXTS and (folder / n).is_file()]
    return [folder / n for n in sorted(imgs, key=natural_key)]


def _ref(path: Path, kind: str, rel: str) -> VideoRef:
    return VideoRef(path=path, kind=kind, rel_path=rel, video_id=make_video_id(rel))


def not_regular_reason(path: Path) -> str | None:
    """Why ``path`` cannot be read as a video file, or None if it is a regular file.

    Never opens the file, so a FIFO named ``x.mp4`` cannot hang the scan.
    """
    try:
        st = os.stat(path)
    except FileNotFoundError:
        if os.path.islink(path):
            return f"broken symbolic link (points to {os.readlink(path)}, which does not exist)"
        return "file disappeared during the scan"
    except OSError as exc:
        return f"cannot stat: {exc.strerror}"
    if stat.S_ISREG(st.st_mode):
        return None
    kind = ("a FIFO" if stat.S_ISFIFO(st.st_mode) else "a socket" if stat.S_ISSOCK(st.st_mode)
            else "a device" if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode)
            else "a folder" if stat.S_ISDIR(st.st_mode) else "not a file")
    return f"not a regular file ({kind})"


@dataclass(frozen=True)
class Rejected:
    """A path that looks like a video but is not a readable regular file."""

    ref: VideoRef
    reason: str


def discover(roots: Iterable[str | os.PathLike],
             rejects: list[Rejected] | None = None) -> list[VideoRef]:
    """Every video below ``roots``, in a stable sorted order, without duplicates.

    Video files are matched by extension, case-insensitively. A folder holding
    two or more ``.png/.jpg/.jpeg`` frames is one video of kind ``images``.
    Symlinked folders are followed once; loops are cut by (device, inode).
    Names with a video extension that are not regular files (broken symlinks,
    FIFOs, sockets) are not returned; if ``rejects`` is a list they are
    appended to it, so that the caller can record them.
    """
    refs: dict[str, VideoRef] = {}
    bad: dict[str, Rejected] = {}
    for root_arg in roots:
        root = Path(root_arg)
        if not root.exists():
            raise UsageError(f"no such file or folder: {root}")
        root = root.resolve()
        if not root.is_dir():
            why = not_regular_reason(root)
            if why:
                bad.setdefault(str(root), Rejected(_ref(root, "file", root.name), why))
            else:
                refs.setdefault(str(root), _ref(root, "file", root.name))
            continue
        seen: set[tuple[int, int]] = set()
        for dirpath, dirnames, filenames in os.walk(root, followlinks=True):
            st = os.stat(dirpath)
            if (st.st_dev, st.st_ino) in seen:
                dirnames[:] = []
                continue
            seen.add((st.st_dev, st.st_ino))
            dirnames.sort(key=natural_key)
            folder = Path(dirpath)
            rel_dir = folder.relative_to(root).as_posix()
            prefix = root.name if rel_dir == "." else f"{root.name}/{rel_dir}"
            if len(_image_files(folder, filenames)) >= 2:
                refs.setdefault(str(folder), _ref(folder, "images", prefix))
            for name in sorted(filenames, key=natural_key):
                if not _is_video(name):
                    continue
                p = folder / name
                why = not_regular_reason(p)
                if why:
                    bad.setdefault(str(p), Rejected(_ref(p, "file", f"{prefix}/{name}"), why))
                else:
                    refs.setdefault(str(p), _ref(p, "file", f"{prefix}/{name}"))
    if rejects is not None:
        rejects.extend(sorted(bad.values(), key=lambda r: natural_key(r.ref.rel_path)))
    return sorted(refs.values(), key=lambda r: natural_key(r.rel_path))


def _open_capture(path: Path) -> cv2.VideoCapture:
    why = not_regular_reason(path)
    if why:
        raise InputError(f"{path}: {why}")
    if not os.access(path, os.R_OK):
        raise InputError(f"cannot read {path}: permission denied")
    if path.stat().st_size == 0:
        raise InputError(f"{path} is empty (0 bytes)")
    try:
        with open(path, "rb") as fh:
            fh.read(1)
    except OSError as exc:
        raise InputError(f"cannot read {path}: {exc.strerror}") from None
    cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
    if not cap.isOpened():
        raise InputError(f"{path} is not a readable video (the decoder could not open it)")
    return cap


def probe(ref: VideoRef, image_fps: float = 10.0) -> VideoInfo:
    """Read the source properties and check that the first frame decodes."""
    if ref.kind == "images":
        files = _image_files(ref.path, os.listdir(ref.path))
        first = read_image(files[0])
        return VideoInfo(float(image_fps), len(files), first.shape[1], first.shape[0])
    cap = _open_capture(ref.path)
    try:
        fps = cap.get(cv2.CAP_PROP_FPS)
        count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        ok, frame = cap.read()
        if not ok or frame is None:
            raise InputError(f"{ref.path} has no decodable frame")
        if not (fps and np.isfinite(fps) and 0 < fps < 1000):
            raise InputError(f"{ref.path} reports no usable frame rate ({fps})")
        return VideoInfo(float(fps), max(count, 0), frame.shape[1], frame.shape[0])
    finally:
        cap.release()


def read_image(path: Path) -> np.ndarray:
    """(H, W, 3) uint8 BGR, as OpenCV decodes; InputError if it is not an image."""
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise InputError(f"{path} is not a readable image")
    return img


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
    buf: list[np.ndarray] = []
    idx: list[int] = []

    def flush() -> Chunk:
        chunk = Chunk(
            rgb=np.stack(buf),
            frame=np.asarray(idx, dtype=np.int64),
            time_s=np.asarray(idx, dtype=np.float64) / src_fps,
        )
        buf.clear()
        idx.clear()
        return chunk

    shape: tuple[int, ...] | None = None
    for i, bgr in _decode(ref, src_fps, fps):
        if shape is None:
            shape = bgr.shape
        elif bgr.shape != shape:
            # Image folders may mix sizes; bring every frame to the first one's.
            bgr = cv2.resize(bgr, (shape[1], shape[0]), interpolation=cv2.INTER_AREA)
        buf.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
        idx.append(i)
        if len(buf) == batch:
            yield flush()
    if buf:
        yield flush()


def _decode(ref: VideoRef, src_fps: float, out_fps: float | None) -> Iterator[tuple[int, np.ndarray]]:
    """(source index, BGR frame) for every kept frame."""
    if ref.kind == "images":
        for i, f in enumerate(_image_files(ref.path, os.listdir(ref.path))):
            if keep_frame(i, src_fps, out_fps):
                yield i, read_image(f)
        return
    cap = _open_capture(ref.path)
    try:
        i = 0
        while True:
            if keep_frame(i, src_fps, out_fps):
                ok, frame = cap.read()
                if not ok:
                    break
                yield i, frame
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


def file_fingerprint(path: Path, block: int = 1 << 20) -> dict:
    """Size, mtime (ns) and sha256 of the first and last ``block`` bytes.

    For an image folder: the same over the sorted list of frame names, sizes
    and mtimes. Cheap enough to run on 10,000 files every cron run.
    """
    if path.is_dir():
        files = _image_files(path, os.listdir(path))
        h = hashlib.sha256()
        size = 0
        mtime = 0
        for f in files:
            st = f.stat()
            size += st.st_size
            mtime = max(mtime, st.st_mtime_ns)
            h.update(f"{f.name}:{st.st_size}:{st.st_mtime_ns}\n".encode())
        return {"size": size, "mtime_ns": mtime, "content": h.hexdigest()[:32]}
    why = not_regular_reason(path)
    if why:  # never open a FIFO: it would block
        raise OSError(errno.EINVAL, why)
    st = path.stat()
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        h.update(fh.read(block))
        if st.st_size > block:
            fh.seek(max(st.st_size - block, block))
            h.update(fh.read(block))
    return {"size": st.st_size, "mtime_ns": st.st_mtime_ns, "content": h.hexdigest()[:32]}


def same_content(a: dict | None, b: dict | None) -> bool:
    """Whether two :func:`file_fingerprint` results describe the same bytes.

    Size and content hash decide; the mtime is only a cache key (a copy or a
    ``touch`` changes it without changing the video).
    """
    if not a or not b:
        return False
    return a.get("size") == b.get("size") and a.get("content") == b.get("content")
