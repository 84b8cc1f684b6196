"""OutLock: exclusive, released on exit, describes its holder."""

from __future__ import annotations

import json
import os

import pytest

from cornermine.errors import EXIT_LOCKED, LockError, UsageError
from cornermine.store.lock import OutLock, describe, holder_alive, read_holder, refuse_if_locked


def test_second_lock_on_the_same_folder_fails_at_once(tmp_path):
    with OutLock(tmp_path, command="first"):
        holder = read_holder(tmp_path)
        assert holder["pid"] == os.getpid() and holder["command"] == "first"
        assert holder_alive(holder) is True
        with pytest.raises(LockError) as err:
            OutLock(tmp_path).acquire()
        assert err.value.exit_code == EXIT_LOCKED
        assert f"pid {os.getpid()}" in str(err.value) and "first" in str(err.value)
    assert read_holder(tmp_path) is None  # a clean release leaves no holder
    with OutLock(tmp_path) as lock:  # and the lock is free again
        assert lock.took_over is None


def test_waiting_gives_up_after_the_timeout(tmp_path):
    with OutLock(tmp_path):
        with pytest.raises(LockError, match="after waiting 0.3 s"):
            OutLock(tmp_path, wait=0.3).acquire()


def test_a_described_but_free_lock_is_taken_over_and_reported(tmp_path):
    dead = {"pid": 2**22 + 17, "host": "elsewhere", "time": 0, "command": "cornermine scan"}
    (tmp_path / ".lock").write_text(json.dumps(dead))
    with OutLock(tmp_path) as lock:
        assert lock.took_over == dead
    assert holder_alive(dead) is None  # another host: cannot tell
    assert "pid 4194321 on elsewhere" in describe(dead)


def test_a_missing_folder_is_a_usage_error_not_created(tmp_path):
    with pytest.raises(UsageError, match="is not a folder"):
        OutLock(tmp_path / "missing").acquire()
    assert not (tmp_path / "missing").exists()


def test_refuse_if_locked_says_what_the_lock_would_and_takes_nothing(tmp_path):
    """The check a scan makes before loading its models: the same one-line LockError as
    OutLock(wait=0) while the lock is held; otherwise it passes and leaves no file, no lock."""
    refuse_if_locked(tmp_path)  # a new OUT: no lock file, nothing created
    assert list(tmp_path.iterdir()) == []
    with OutLock(tmp_path, command="first"):
        with pytest.raises(LockError) as err:
            refuse_if_locked(tmp_path)
        assert err.value.exit_code == EXIT_LOCKED and "first" in str(err.value)
        with pytest.raises(LockError) as direct:
            OutLock(tmp_path).acquire()
        assert str(err.value) == str(direct.value)
    refuse_if_locked(tmp_path)  # free again: passes, and does not keep the lock
    with OutLock(tmp_path) as lock:
        assert lock.took_over is None
