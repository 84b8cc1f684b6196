"""Named exceptions. Library code raises these; only ``cli/main.py`` turns them
into one stderr line and the exit code carried by the class."""

from __future__ import annotations

import errno
from pathlib import Path

# Exit codes, documented in docs/operations.md.
EXIT_OK = 0
EXIT_FATAL = 1  # unexpected or unrecoverable error
EXIT_USAGE = 2  # bad flag or value (Typer/click use 2 as well)
EXIT_PARTIAL = 3  # finished, but some videos failed (see OUT/errors.parquet)
EXIT_LOCKED = 4  # another cornermine process holds the lock on OUT
EXIT_MODEL = 5  # a model could not be found, downloaded or verified
EXIT_DISK_FULL = 6  # no space left on the output device


class CornermineError(Exception):
    """Base class: a message meant for a person, and an exit code."""

    exit_code = EXIT_FATAL


class UsageError(CornermineError):
    """A flag or configuration value is invalid."""

    exit_code = EXIT_USAGE


class InputError(CornermineError):
    """An input video or file cannot be read or is not what it claims to be."""

    exit_code = EXIT_FATAL


class ModelError(CornermineError):
    """A model is missing, corrupt, or does not match the scan configuration."""

    exit_code = EXIT_MODEL


class StoreError(CornermineError):
    """The output folder holds tables that cannot be combined or read."""

    exit_code = EXIT_FATAL


class MetadataError(StoreError):
    """A file's cornermine metadata holds a value of the wrong type; the message names the
    file and the key."""


class LegacyLayoutError(StoreError):
    """OUT was written by an older cornermine; ``cornermine migrate OUT`` converts it."""

    exit_code = EXIT_USAGE


class EmptyCorpus(CornermineError):
    """The corpus holds no scored frame (every video failed, or none was found):
    nothing to export, report or evaluate. Not a failure: exit code 0."""

    exit_code = EXIT_OK


class ClusterError(CornermineError):
    """The Ray cluster has no worker left to run the scan's remaining videos (nodes lost,
    or no free CPU); the videos already done are kept."""

    exit_code = EXIT_FATAL


class LockError(CornermineError):
    """Another process is writing to the same output folder."""

    exit_code = EXIT_LOCKED


class DiskFullError(CornermineError):
    """The output device ran out of space; nothing already written was touched."""

    exit_code = EXIT_DISK_FULL


class VideoFailure(CornermineError):
    """One video could not be processed; ``stage`` says where (open, decode,
    segment, predict, score, store). The scan records it and goes on."""

    exit_code = EXIT_PARTIAL

    def __init__(self, stage: str, reason: str) -> None:
        super().__init__(reason)
        self.stage = stage
        self.reason = reason


class LabelError(InputError):
    """A labels file is unreadable, malformed, or names videos that were not scanned."""

    exit_code = EXIT_USAGE


def is_disk_full(exc: OSError) -> bool:
    """Whether an OSError means the output device is full (or over quota)."""
    return exc.errno in (errno.ENOSPC, errno.EDQUOT) or "No space left on device" in str(exc)


def disk_full_error(path: Path | str) -> DiskFullError:
    """The one-line DiskFullError for a write to ``path`` that ran out of space."""
    return DiskFullError(f"no space left on device while writing {path}; "
                         "everything written before is intact, the run can be repeated "
                         "once space is freed")


def first_line(exc: BaseException) -> str:
    """The first line of an exception's message (library errors can span pages)."""
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


class SourceMissing(Exception):
    """A table without the ``--eps-source`` column (scanned before it existed) or with nulls
    in it (its predictor does not compute it; ``computed`` False). Internal, never shown:
    the corpus then falls back to the next source (``corpus.build.build_corpus``)."""

    def __init__(self, path, computed: bool = True) -> None:
        super().__init__(path)
        self.path, self.computed = path, computed
