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
from dataclasses import dataclass, field, replace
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
if "OPENCV_LOG_LEVEL" not in os.environ:
    # cv2.utils.logging is missing from some builds (4.12); cv2.setLogLevel is in all 4.x.
    _cv_log = getattr(getattr(cv2, "utils", None), "logging", None)
    if _cv_log is not None:
        _cv_log.setLogLevel(_cv_log.LOG_LEVEL_ERROR)
    else:
        cv2.setLogLevel(2)  # LOG_LEVEL_ERROR

VIDEO_EXTS = frozenset({".mp4", ".mov", ".avi", ".mkv", ".webm", ".m4v", ".ts"})
IMAGE_EXTS = frozenset({".png", ".jpg", ".jpeg"})


@dataclass(frozen=True)
class VideoRef:
    """One video of the archive, where discovery found it.

    ``path`` is absolute; ``rel_path`` is the path below the scan root,
    prefixed with the root's own name (for display and sort order).
    ``kind`` is ``"file"`` or ``"images"`` (a folder of frames).
    ``video_id`` is the video's identity: :func:`content_id` of its bytes, so
    the same video keeps its id when it is moved, re-mounted or reached
    through another root. Discovery does not read content, so it leaves the
    id empty; the scan planner fills it in (:func:`identify`).
    """

    path: Path
    kind: str
    rel_path: str
    video_id: str = ""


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


def content_id(kind: str, fingerprint: dict) -> str:
    """A video's identity: 16 hex chars of sha256 over its kind and
    :func:`file_fingerprint` (size and content hash, never path or mtime).

    Two paths holding the same bytes (a copy, a second mount) get one id;
    different bytes get different ids whatever their names.
    """
    key = f"{kind}:{fingerprint['size']}:{fingerprint['content']}"
    return hashlib.sha256(key.encode("utf-8")).hexdigest()[:16]


def identify(ref: VideoRef, fingerprint: dict) -> VideoRef:
    """``ref`` with its content :attr:`VideoRef.video_id` filled in."""
    return replace(ref, video_id=content_id(ref.kind, fingerprint))


def _is_video(name: str) -> bool:
    return Path(name).suffix.lower() in VIDEO_EXTS


def _image_files(folder: Path, names: Iterable[str]) -> list[Path]:
    imgs = [n for n in names if Path(n).suffix.lower() in IMAGE_EXTS and (folder / n).is_file()]
    return [folder / n for n in sorted(imgs, key=natural_key)]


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
    """A path that looks like a video (or a folder to search) but cannot be read."""

    ref: VideoRef
    reason: str
    unlisted_folder: bool = False  # a folder that could not be listed, not a video


# A file that marks a folder cornermine wrote (an OUT or an export DEST):
# discovery never descends into such a folder, so a scan never eats its own output.
TOOL_MARKER = ".cornermine"
# Folders from versions that wrote no marker, recognised by what they hold.
_OUT_SIGNS = ("runs.jsonl", "scores")
_DEST_SIGNS = ("manifest.parquet", "clips")


def is_tool_folder(folder: Path, names: Iterable[str]) -> bool:
    """Whether ``folder`` (whose entries are ``names``) is an OUT or export DEST."""
    names = set(names)
    if TOOL_MARKER in names:
        return True
    return any(all(n in names for n in signs) and (folder / signs[1]).is_dir()
               for signs in (_OUT_SIGNS, _DEST_SIGNS))


@dataclass
class Discovery:
    """What :func:`discover_archive` found.

    ``refs``: readable videos, sorted by ``rel_path`` then path, each path once.
    ``rejects``: unreadable videos and folders (recorded as ``discover`` failures).
    ``healthy_roots``: roots that could be listed and hold at least one entry;
    only below those may ``--prune`` conclude that a video is gone, and never
    below ``unlisted`` folders (sub-folders that could not be listed).
    ``skipped_roots``: (root, why) for the others.
    """

    refs: list[VideoRef] = field(default_factory=list)
    rejects: list[Rejected] = field(default_factory=list)
    healthy_roots: list[Path] = field(default_factory=list)
    skipped_roots: list[tuple[Path, str]] = field(default_factory=list)

    @property
    def unlisted(self) -> list[Path]:
        return [r.ref.path for r in self.rejects if r.unlisted_folder]


def discover_archive(roots: Iterable[str | os.PathLike],
                     exclude: Iterable[str | os.PathLike] = ()) -> Discovery:
    """Every video below ``roots``, in a stable sorted order, each path once.

    Video files are matched by extension, case-insensitively. A folder holding
    two or more ``.png/.jpg/.jpeg`` frames is one video of kind ``images``.
    Symlinked folders are followed once; loops are cut by (device, inode).
    Folders in ``exclude`` (the scan's OUT) and folders cornermine wrote (see
    :func:`is_tool_folder`) are never entered. Names with a video extension
    that are not regular files (broken symlinks, FIFOs, sockets) and folders
    that cannot be listed are returned as ``rejects``.
    """
    found = Discovery()
    refs: dict[str, VideoRef] = {}
    bad: dict[str, Rejected] = {}
    skip = {os.path.realpath(e) for e in exclude}
    for root_arg in roots:
        root = Path(root_arg)
        if not root.exists():
            raise UsageError(f"no such file or folder: {root}")
        root = root.resolve()
        if not root.is_dir():
            why = not_regular_reason(root)
            target = bad if why else refs
            ref = VideoRef(root, "file", root.name)
            target.setdefault(str(root), Rejected(ref, why) if why else ref)
            found.healthy_roots.append(root)
            continue
        entries = _walk_root(root, skip, refs, bad)
        if entries is None:
            found.skipped_roots.append((root, "cannot be listed"))
        elif entries == 0:
            found.skipped_roots.append((root, "is empty (not mounted?)"))
        else:
            found.healthy_roots.append(root)
    found.rejects = sorted(bad.values(), key=lambda r: natural_key(r.ref.rel_path))
    found.refs = sorted(refs.values(), key=lambda r: (natural_key(r.rel_path), str(r.path)))
    return found


def _walk_root(root: Path, skip: set[str], refs: dict, bad: dict) -> int | None:
    """Add the videos below one root folder; returns how many entries its top
    level holds, or None if it cannot be listed."""
    listed_root: list[int] = []

    def unreadable(exc: OSError) -> None:
        folder = Path(exc.filename or root)
        if folder == root:
            return
        rel = f"{root.name}/{folder.relative_to(root).as_posix()}"
        reason = f"cannot list folder: {exc.strerror or exc}"
        bad.setdefault(str(folder), Rejected(VideoRef(folder, "images", rel), reason, True))

    seen: set[tuple[int, int]] = set()
    for dirpath, dirnames, filenames in os.walk(root, followlinks=True, onerror=unreadable):
        folder = Path(dirpath)
        if folder == root:
            listed_root.append(len(dirnames) + len(filenames))
        st = os.stat(dirpath)
        if ((st.st_dev, st.st_ino) in seen or os.path.realpath(dirpath) in skip
                or is_tool_folder(folder, dirnames + filenames)):
            dirnames[:] = []
            continue
        seen.add((st.st_dev, st.st_ino))
        dirnames.sort(key=natural_key)
        rel_dir = folder.relative_to(root).as_posix()
        prefix = root.name if rel_dir == "." else f"{root.name}/{rel_dir}"
        if len(_image_files(folder, filenames)) >= 2:
            refs.setdefault(str(folder), VideoRef(folder, "images", prefix))
        for name in sorted(filenames, key=natural_key):
            if not _is_video(name):
                continue
            p = folder / name
            ref = VideoRef(p, "file", f"{prefix}/{name}")
            why = not_regular_reason(p)
            if why:
                bad.setdefault(str(p), Rejected(ref, why))
            else:
                refs.setdefault(str(p), ref)
    return listed_root[0] if listed_root else None


def discover(roots: Iterable[str | os.PathLike],
             rejects: list[Rejected] | None = None) -> list[VideoRef]:
    """The readable videos of :func:`discover_archive` (rejects appended to
    ``rejects`` when it is a list)."""
    found = discover_archive(roots)
    if rejects is not None:
        rejects.extend(found.rejects)
    return found.refs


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
        if not (fps and np.isfinite(fps) and 0 < fps <= 1000):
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
    """Size (bytes), mtime (ns) and ``content``: sha256 of the first and last
    ``block`` bytes, the video's identity (see :func:`content_id`).

    For an image folder: total size, newest mtime, and a hash over the sorted
    frame names, their sizes and the first 64 KiB of each frame, so a copy or
    a bare ``touch`` keeps its identity. Cheap enough to run on 10,000 files
    every cron run; the mtime is only a cache key.
    """
    if path.is_dir():
        h = hashlib.sha256()
        size = mtime = 0
        for f in _image_files(path, os.listdir(path)):
            st = f.stat()
            size += st.st_size
            mtime = max(mtime, st.st_mtime_ns)
            with open(f, "rb") as fh:
                head = hashlib.sha256(fh.read(1 << 16)).hexdigest()
            h.update(f"{f.name}:{st.st_size}:{head}\n".encode())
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


def source_stat(ref: VideoRef) -> tuple[int, int] | None:
    """(size in bytes, mtime in ns) of a video without reading it, or None if it
    is gone. For an image folder: total size and newest mtime of its frames,
    the same pair :func:`file_fingerprint` records."""
    try:
        if ref.kind != "images":
            st = os.stat(ref.path)
            return st.st_size, st.st_mtime_ns
        size = mtime = 0
        for f in _image_files(ref.path, os.listdir(ref.path)):
            st = f.stat()
            size, mtime = size + st.st_size, max(mtime, st.st_mtime_ns)
        return size, mtime
    except OSError:
        return None


def same_content(a: dict | None, b: dict | None) -> bool:
    """Whether two :func:`file_fingerprint` results describe the same bytes.

    Size and content hash decide; the mtime is only a cache key (a copy or a
    ``touch`` changes it without changing the video).
    """
    if not a or not b:
        return False
    return a.get("size") == b.get("size") and a.get("content") == b.get("content")
