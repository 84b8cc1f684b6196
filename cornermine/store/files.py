"""Atomic writes: a temporary name, fsync, ``os.replace`` into place.

A killed process never leaves a half-written file under a final name; what it leaves
(``.NAME.tmp-PID``) is swept by the next run under the lock
(:func:`cornermine.store.layout.sweep_temporaries`) or, for DEST folders written without
a lock, once its writer is gone (:func:`sweep_dead_temporaries`).
"""

from __future__ import annotations

import logging
import os
import re
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from cornermine.errors import disk_full_error, is_disk_full
from cornermine.store.lock import pid_alive

log = logging.getLogger(__name__)


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def temporary_path(path: Path) -> Path:
    """The temporary sibling that ``path`` is written to before :func:`commit_file`.

    It keeps the extension (encoders pick formats by it) and matches ``.*.tmp-*``,
    which :func:`sweep_temporaries` removes after a kill.
    """
    path = Path(path)
    return path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix}")


def commit_file(tmp: Path, path: Path) -> None:
    """fsync ``tmp``, rename it to ``path`` and fsync the folder: after a crash the
    file is either the old one or the complete new one."""
    with open(tmp, "rb+") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    _fsync_dir(Path(path).parent)


@contextmanager
def atomic_file(path: Path) -> Iterator[Path]:
    """Write ``path`` all or nothing: yields a temporary sibling to write to.

    The temporary name keeps the extension (encoders pick formats by it) and
    matches ``.*.tmp-*``, which :func:`sweep_temporaries` removes after a kill.
    On success the file is fsynced and renamed into place; on any error it is
    deleted, and a full disk becomes a DiskFullError.
    """
    path = Path(path)
    tmp = temporary_path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        yield tmp
        commit_file(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        if is_disk_full(exc):
            raise disk_full_error(path) from None
        raise
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


# --- crash leftovers ----------------------------------------------------------

def sweep_dead_temporaries(root: Path, trees: list[Path]) -> int:
    """Delete ``.*.tmp-<pid>*`` files in ``root`` and below ``trees`` whose
    writer process is gone (a killed export); a live writer's are kept, so two
    exports into one DEST never delete each other's work."""
    n = 0
    candidates = list(Path(root).glob(".*.tmp-*"))
    for t in trees:
        if t.is_dir() and not t.is_symlink():
            candidates += t.rglob(".*.tmp-*")
    for p in candidates:
        m = re.search(r"\.tmp-(\d+)", p.name)
        if m and not pid_alive(int(m.group(1))) and p.is_file() and not p.is_symlink():
            p.unlink(missing_ok=True)
            n += 1
    if n:
        log.info("removed %d temporary file(s) left by an interrupted export in %s", n, root)
    return n
