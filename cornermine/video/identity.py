"""Content identity: a video is named by what it holds, not by where it lies.

``file_fingerprint`` hashes a file's size, head and tail (an image sequence: its frame
names and sizes); ``content_id`` turns that into the ``video_id``; ``source_stat`` and
``same_content`` tell whether a file still is what was scanned.
"""

from __future__ import annotations

import errno
import hashlib
import os
from dataclasses import replace
from pathlib import Path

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
        for f in image_files(path, os.listdir(path)):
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
        for f in image_files(ref.path, os.listdir(ref.path)):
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
