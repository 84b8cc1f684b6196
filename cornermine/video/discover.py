"""Discovery: the videos and image-sequence folders below the roots of a run.

``discover_archive`` walks every root once, never enters a folder cornermine wrote
(:func:`cornermine.store.layout.is_tool_folder`), records unreadable entries as rejects
and returns each video once, with its path relative to its root.
"""

from __future__ import annotations

import logging
import os
import re
import stat
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from cornermine.errors import UsageError
from cornermine.store.layout import is_tool_folder

log = logging.getLogger(__name__)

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


def natural_key(name: str) -> list:
    """Sort key that puts ``frame2.png`` before ``frame10.png``."""
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", name)]


def _is_video(name: str) -> bool:
    return Path(name).suffix.lower() in VIDEO_EXTS


def image_files(folder: Path, names: Iterable[str]) -> list[Path]:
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


@dataclass
class Discovery:
    """What :func:`discover_archive` found.

    ``refs``: readable videos, sorted by ``rel_path`` then path, each path once.
    ``rejects``: unreadable videos and folders (recorded as ``discover`` failures).
    ``healthy_roots``: roots that could be listed and hold at least one entry;
    only below those may ``--prune`` conclude that a video is gone, and never
    below ``protected`` folders: sub-folders that could not be listed or are empty
    (an unmounted share below a root looks like an empty folder).
    ``skipped_roots``: (root, why) for the others. ``tool_folders``: folders cornermine
    wrote that the walk did not enter (their contents are never videos).
    """

    refs: list[VideoRef] = field(default_factory=list)
    rejects: list[Rejected] = field(default_factory=list)
    healthy_roots: list[Path] = field(default_factory=list)
    skipped_roots: list[tuple[Path, str]] = field(default_factory=list)
    empty_folders: list[Path] = field(default_factory=list)
    tool_folders: list[Path] = field(default_factory=list)

    @property
    def unlisted(self) -> list[Path]:
        return [r.ref.path for r in self.rejects if r.unlisted_folder]

    @property
    def protected(self) -> list[Path]:
        """Folders below a root under which nothing is taken for gone."""
        return self.unlisted + self.empty_folders


def root_labels(roots: list[Path]) -> dict[Path, str]:
    """The name each (resolved) root gives the ``rel_path`` of what lies below it: its
    own name, or as many of its last path components as keep it apart from the run's
    other roots (``/a/data`` and ``/b/data`` become ``a/data`` and ``b/data``)."""
    labels: dict[Path, str] = {}
    for root in roots:
        parts = root.parts[1:] or (root.anchor,)
        for n in range(1, len(parts) + 1):
            label = "/".join(parts[-n:])
            clash = [r for r in roots if r != root and "/".join((r.parts[1:] or (r.anchor,))[-n:]) == label]
            if not clash:
                break
        labels[root] = label
    return labels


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

    ``rel_path`` starts with the root's label (:func:`root_labels`); a video below two
    roots of the run takes the longest (deepest) of them.
    """
    found = Discovery()
    refs: dict[str, VideoRef] = {}
    bad: dict[str, Rejected] = {}
    skip = {os.path.realpath(e) for e in exclude}
    resolved: list[Path] = []
    for root_arg in roots:
        root = Path(root_arg)
        if not root.exists():
            raise UsageError(f"no such file or folder: {root}")
        if root.resolve() not in resolved:
            resolved.append(root.resolve())
    labels = root_labels(resolved)
    # Deepest roots first: a video below two roots keeps the longest one's rel_path.
    for root in sorted(resolved, key=lambda r: -len(r.parts)):
        if not root.is_dir():
            why = not_regular_reason(root)
            target = bad if why else refs
            ref = VideoRef(root, "file", labels[root])
            target.setdefault(str(root), Rejected(ref, why) if why else ref)
            found.healthy_roots.append(root)
            continue
        try:
            names = os.listdir(root)
        except OSError:
            names = None
        if names is not None and (str(root) in skip or is_tool_folder(root, names)):
            found.skipped_roots.append((root, "is a folder cornermine wrote (an OUT or a DEST)"))
            continue
        entries = _walk_root(root, labels[root], skip, refs, bad, found)
        if entries is None:
            found.skipped_roots.append((root, "cannot be listed"))
        elif entries == 0:
            found.skipped_roots.append((root, "is empty (not mounted?)"))
        else:
            found.healthy_roots.append(root)
    found.rejects = sorted(bad.values(), key=lambda r: natural_key(r.ref.rel_path))
    found.refs = sorted(refs.values(), key=lambda r: (natural_key(r.rel_path), str(r.path)))
    return found


def _walk_root(root: Path, label: str, skip: set[str], refs: dict, bad: dict,
               found: Discovery) -> int | None:
    """Add the videos below one root folder; returns how many entries its top
    level holds, or None if it cannot be listed."""
    listed_root: list[int] = []

    def unreadable(exc: OSError) -> None:
        folder = Path(exc.filename or root)
        if folder == root:
            return
        rel = f"{label}/{folder.relative_to(root).as_posix()}"
        reason = f"cannot list folder: {exc.strerror or exc}"
        bad.setdefault(str(folder), Rejected(VideoRef(folder, "images", rel), reason, True))

    seen: set[tuple[int, int]] = set()
    for dirpath, dirnames, filenames in os.walk(root, followlinks=True, onerror=unreadable):
        folder = Path(dirpath)
        if folder == root:
            listed_root.append(len(dirnames) + len(filenames))
        elif not dirnames and not filenames:
            found.empty_folders.append(folder)
        st = os.stat(dirpath)
        if (st.st_dev, st.st_ino) in seen:
            dirnames[:] = []
            continue
        if os.path.realpath(dirpath) in skip or is_tool_folder(folder, dirnames + filenames):
            found.tool_folders.append(folder)
            dirnames[:] = []
            continue
        seen.add((st.st_dev, st.st_ino))
        dirnames.sort(key=natural_key)
        rel_dir = folder.relative_to(root).as_posix()
        prefix = label if rel_dir == "." else f"{label}/{rel_dir}"
        if len(image_files(folder, filenames)) >= 2:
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
