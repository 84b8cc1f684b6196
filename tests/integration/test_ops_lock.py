"""One writer at a time: an overlapping scan or normalize exits at once with
code 4 naming the holder, waits with --wait, and takes over a dead holder's lock."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from .ops_common import FAST, REPO, invoke, make_video

pytestmark = pytest.mark.slow  # every test here scans video end to end

HOLD = ("import sys, time; from cornermine.store.lock import OutLock; "
        "l = OutLock(sys.argv[1], command='test holder').acquire(); "
        "print('locked', flush=True); time.sleep(float(sys.argv[2]))")


@pytest.fixture
def archive(tmp_path):
    make_video(tmp_path / "vids" / "a.mp4", 16)
    return tmp_path / "vids"


def _hold(out, seconds=60.0):
    out.mkdir(parents=True, exist_ok=True)
    p = subprocess.Popen([sys.executable, "-c", HOLD, str(out), str(seconds)], cwd=REPO,
                         stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "locked"
    return p


def test_overlapping_scan_and_normalize_exit_4_naming_the_holder(archive, tmp_path):
    out = tmp_path / "out"
    assert invoke(["scan", archive, "--out", out, *FAST]).exit_code == 0
    holder = _hold(out)
    try:
        t0 = time.monotonic()
        r = invoke(["scan", archive, "--out", out, *FAST])
        assert r.exit_code == 4
        assert time.monotonic() - t0 < 10  # at once, not after a scan
        line = r.stderr.strip()
        assert "\n" not in line and f"pid {holder.pid}" in line and "test holder" in line
        r = invoke(["normalize", out])
        assert r.exit_code == 4 and f"pid {holder.pid}" in r.stderr
        r = invoke(["scan", archive, "--out", out, *FAST, "--wait", "--wait-timeout", "0.5"])
        assert r.exit_code == 4 and "after waiting 0.5 s" in r.stderr
    finally:
        holder.kill()
        holder.wait()


def test_wait_queues_behind_a_running_holder(archive, tmp_path):
    out = tmp_path / "out"
    holder = _hold(out, seconds=1.5)
    t0 = time.monotonic()
    r = invoke(["scan", archive, "--out", out, *FAST, "--wait"])
    assert r.exit_code == 0, r.output
    assert time.monotonic() - t0 >= 1.0
    assert "waiting for the lock" in r.stderr
    holder.wait()


def test_a_dead_holders_lock_is_taken_over(archive, tmp_path):
    out = tmp_path / "out"
    holder = _hold(out)
    os.kill(holder.pid, signal.SIGKILL)
    holder.wait()
    assert "test holder" in (out / ".lock").read_text()  # the dead holder's description stays
    r = invoke(["scan", archive, "--out", out, *FAST])
    assert r.exit_code == 0, r.output
    assert f"took over the lock on {out} left by pid {holder.pid}" in r.stderr
    assert (out / ".lock").read_text() == ""  # released cleanly


def test_env_can_make_every_cron_run_wait(archive, tmp_path):
    out = tmp_path / "out"
    holder = _hold(out, seconds=1.0)
    r = invoke(["scan", archive, "--out", out, *FAST],
               env={"CORNERMINE_WAIT": "1", "CORNERMINE_WAIT_TIMEOUT": "30"})
    assert r.exit_code == 0, r.output
    holder.wait()
