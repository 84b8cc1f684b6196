"""Content identity: a video is named by what it holds, not by where it lies.

``file_fingerprint`` hashes a file's size, head and tail (an image sequence: its frame
names and sizes), and with ``full`` every byte; ``content_id`` turns size, head and tail
into the ``video_id``; ``source_stat`` and ``same_content`` tell whether a file still is
what was scanned.

What the rule sees: any change of size, of the first or last MiB, and (with ``full``) of
any byte. What it cannot see without ``full``: an edit in the middle of a file larger
than 2 MiB that keeps its size. The stats (:class:`SourceStat`) only decide whether to
hash again: size, mtime, ctime and inode, so that an edit whose mtime was put back (the
ctime cannot be) or a modified copy moved over the file (a new inode) is hashed again.
"""

from __future__ import annotations

import errno
import hashlib
import os
from dataclasses import replace
from pathlib import Path
from typing import NamedTuple

from cornermine.video.discover import VideoRef, image_files, not_regular_reason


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


class SourceStat(NamedTuple):
    """What ``stat`` says of a video, without reading it: size (bytes), mtime and ctime
    (ns) and inode. For an image folder: total size, newest mtime and ctime of its
    frames, and the number of frames in place of an inode. A cache key only: equal
    stats mean "not written since", never "same content"."""

    size: int
    mtime_ns: int
    ctime_ns: int
    ino: int


HASH_BLOCK = 1 << 20  # bytes hashed at each end of a file


def _stat_of(st: os.stat_result) -> SourceStat:
    return SourceStat(st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino)


def _frames_stat(folder: Path, frames: list[Path]) -> tuple[SourceStat, list[os.stat_result]]:
    stats = [f.stat() for f in frames]
    return SourceStat(sum(st.st_size for st in stats), max((st.st_mtime_ns for st in stats), default=0),
                      max((st.st_ctime_ns for st in stats), default=0), len(stats)), stats


def file_fingerprint(path: Path, block: int = HASH_BLOCK, full: bool = False) -> dict:
    """Size (bytes), mtime (ns), ctime (ns), inode and ``content``: sha256 of the first
    and last ``block`` bytes, the video's identity (see :func:`content_id`); with ``full``
    also ``full``: sha256 of every byte (``scan --verify full``).

    For an image folder: total size, newest mtime, and a hash over the sorted
    frame names, their sizes and the first 64 KiB of each frame, so a copy or
    a bare ``touch`` keeps its identity (``full``: every byte of every frame).
    Cheap enough to run on 10,000 files every cron run; the stats are only a cache key.
    """
    if path.is_dir():
        h = hashlib.sha256()
        whole = hashlib.sha256() if full else None
        frames = image_files(path, os.listdir(path))
        key, stats = _frames_stat(path, frames)
        for f, st in zip(frames, stats):
            with open(f, "rb") as fh:
                head = hashlib.sha256(fh.read(1 << 16)).hexdigest()
                if whole is not None:
                    whole.update(f"{f.name}:{st.st_size}\n".encode())
                    fh.seek(0)
                    _hash_rest(fh, whole)
            h.update(f"{f.name}:{st.st_size}:{head}\n".encode())
        return _fingerprint(key, h, whole)
    why = not_regular_reason(path)
    if why:  # never open a FIFO: it would block
        raise OSError(errno.EINVAL, why)
    with open(path, "rb") as fh:
        key = _stat_of(os.fstat(fh.fileno()))
        h = hashlib.sha256()
        h.update(fh.read(block))
        if key.size > block:
            fh.seek(max(key.size - block, block))
            h.update(fh.read(block))
        whole = None
        if full:
            whole = hashlib.sha256()
            fh.seek(0)
            _hash_rest(fh, whole)
    return _fingerprint(key, h, whole)


def _hash_rest(fh, h, chunk: int = 8 << 20) -> None:
    while True:
        buf = fh.read(chunk)
        if not buf:
            return
        h.update(buf)


def _fingerprint(key: SourceStat, h, whole) -> dict:
    fp = {"size": key.size, "mtime_ns": key.mtime_ns, "ctime_ns": key.ctime_ns, "ino": key.ino,
          "content": h.hexdigest()[:32]}
    if whole is not None:
        fp["full"] = whole.hexdigest()
    return fp


def fingerprint_stat(fp: dict) -> SourceStat | None:
    """The stats a fingerprint was taken with; None for one recorded before ctime and
    inode were (it then matches no current stats, and the file is hashed again)."""
    try:
        return SourceStat(int(fp["size"]), int(fp["mtime_ns"]), int(fp["ctime_ns"]), int(fp["ino"]))
    except (KeyError, TypeError, ValueError):
        return None


def source_stat(ref: VideoRef) -> SourceStat | None:
    """The :class:`SourceStat` of a video without reading it, or None if it is gone.
    For an image folder: over its frames, as :func:`file_fingerprint` records them."""
    try:
        if ref.kind != "images":
            return _stat_of(os.stat(ref.path))
        return _frames_stat(ref.path, image_files(ref.path, os.listdir(ref.path)))[0]
    except OSError:
        return None


def same_content(a: dict | None, b: dict | None) -> bool:
    """Whether two :func:`file_fingerprint` results describe the same bytes.

    Size and content hash decide, and the whole-file hash where both have one; the
    stats are only a cache key (a copy or a ``touch`` changes them without changing
    the video).
    """
    if not a or not b:
        return False
    if a.get("full") and b.get("full") and a["full"] != b["full"]:
        return False
    return a.get("size") == b.get("size") and a.get("content") == b.get("content")
