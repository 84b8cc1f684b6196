"""One writer at a time: an exclusive lock on the output folder.

The lock is ``fcntl.flock`` on ``OUT/.lock``. The kernel releases it when its
holder exits in any way (``kill -9`` included), so a lock left by a dead
process is free and the next run simply takes it over; the file itself stays
behind and only describes the last holder (pid, host, start time, command),
which is what an overlapping run reports. Every command that writes OUT
(scan, normalize) holds it for its whole run; readers (status, export's
reading of the corpus) need no lock because every file is replaced
atomically.

flock works on local filesystems and on NFSv4 (Linux emulates it with POSIX
byte-range locks there); on filesystems without working locks a second
writer is not detected.
"""

from __future__ import annotations

import errno
import fcntl
import json
import logging
import os
import socket
import sys
import time
from pathlib import Path

from cornermine.errors import LockError, UsageError

log = logging.getLogger(__name__)

LOCK_FILE = ".lock"
POLL_S = 0.2  # seconds between attempts while waiting


def lock_path(out: Path) -> Path:
    return Path(out) / LOCK_FILE


def read_holder(out: Path) -> dict | None:
    """The description written by the last holder of the lock, or None."""
    try:
        text = lock_path(out).read_text()
    except OSError:
        return None
    try:
        holder = json.loads(text)
    except ValueError:
        return None
    return holder if isinstance(holder, dict) else None


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` runs on this host."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def holder_alive(holder: dict) -> bool | None:
    """Whether the holder's pid still runs: True/False on this host, None elsewhere."""
    if holder.get("host") != socket.gethostname():
        return None
    try:
        return pid_alive(int(holder["pid"]))
    except (KeyError, ValueError):
        return False


def describe(holder: dict | None) -> str:
    if not holder:
        return "another process"
    since = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(holder.get("time", 0)))
    return (f"pid {holder.get('pid')} on {holder.get('host')} "
            f"({holder.get('command', 'cornermine')}, since {since})")


def busy_message(out: Path, holder: dict | None, waited: float = 0.0) -> str:
    """What a run that finds ``out`` locked by ``holder`` says (after ``waited`` seconds)."""
    after = f" after waiting {waited:g} s" if waited > 0 else ""
    return (f"{out} is locked by {describe(holder)}{after}; "
            "another run is writing there (use --wait to queue behind it)")


def refuse_if_locked(out: Path) -> None:
    """Raise the :class:`LockError` that ``OutLock(out, wait=0)`` would, without taking the
    lock or creating anything: a run that would be refused says so before its slow set-up
    (a scan loads its models before it takes the lock). A free or missing lock passes; the
    run's own :class:`OutLock` still decides."""
    try:
        fd = os.open(lock_path(out), os.O_RDWR)
    except OSError:
        return  # no lock file yet (a new OUT), or none that can be opened: OutLock will say
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as exc:
        if exc.errno in (errno.EAGAIN, errno.EACCES):
            raise LockError(busy_message(out, read_holder(out))) from None
    finally:
        os.close(fd)  # closing also drops the lock if it was free and taken here


class OutLock:
    """Context manager holding the exclusive lock on ``out``.

    wait: seconds to wait for a busy lock; 0 fails at once, ``float('inf')``
    waits for ever. Raises :class:`LockError` (exit code 4) when the lock
    stays busy. ``command`` is recorded for whoever finds the lock busy.
    """

    def __init__(self, out: Path, wait: float = 0.0, command: str = "cornermine") -> None:
        self.out = Path(out)
        self.wait = wait
        self.command = command
        self._fd: int | None = None
        self.took_over: dict | None = None  # the dead holder whose lock was taken over

    def acquire(self) -> OutLock:
        if not self.out.is_dir():
            raise UsageError(f"{self.out} is not a folder (no output of a scan to lock)")
        try:
            fd = os.open(lock_path(self.out), os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise UsageError(f"{self.out} is not writable: cannot open {lock_path(self.out)} "
                             f"({exc.strerror or exc})") from None
        deadline = time.monotonic() + self.wait
        announced = False
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except OSError as exc:
                if exc.errno not in (errno.EAGAIN, errno.EACCES):
                    os.close(fd)
                    raise LockError(f"cannot lock {lock_path(self.out)}: {exc.strerror}") from None
            holder = read_holder(self.out)
            if time.monotonic() >= deadline:
                os.close(fd)
                raise LockError(busy_message(self.out, holder, self.wait))
            if not announced:
                log.warning("waiting for the lock on %s held by %s", self.out, describe(holder))
                announced = True
            time.sleep(min(POLL_S, max(0.0, deadline - time.monotonic())))
        self._fd = fd
        previous = read_holder(self.out)
        if previous and previous.get("pid") is not None:
            self.took_over = previous  # released without clean-up: its holder died
            log.warning("took over the lock on %s left by %s, which is no longer running",
                        self.out, describe(previous))
        self._write_holder()
        return self

    def _write_holder(self) -> None:
        doc = {"pid": os.getpid(), "host": socket.gethostname(), "time": time.time(),
               "command": self.command, "argv": sys.argv[:8]}
        if self._fd is None:  # not held: nothing to describe
            return
        try:
            os.ftruncate(self._fd, 0)
            os.pwrite(self._fd, json.dumps(doc).encode(), 0)
        except OSError as exc:  # e.g. a full disk: the lock itself still holds
            log.warning("could not describe the lock holder in %s: %s", lock_path(self.out),
                        exc.strerror)

    def release(self) -> None:
        if self._fd is None:
            return
        try:
            os.ftruncate(self._fd, 0)  # a clean release leaves no holder behind
        except OSError:
            pass
        fcntl.flock(self._fd, fcntl.LOCK_UN)
        os.close(self._fd)
        self._fd = None

    def __enter__(self) -> OutLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()
