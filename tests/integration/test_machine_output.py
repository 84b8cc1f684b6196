"""Cron-style runs: machine-readable output, --quiet, --json, per-video log lines.

Every command runs as a real subprocess (no terminal), as cron would run it.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import sudden_object_frames, write_video

FAST = ["--segmenter", "none", "--size", "128x64", "--predictor", "last", "--history", "2"]


def cm(*args, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cornermine", *map(str, args)],
                          capture_output=True, text=True, timeout=600, cwd=cwd)


def json_lines(text: str) -> list[dict]:
    """Every non-empty line parsed as JSON (fails on the first line that is not)."""
    return [json.loads(line) for line in text.splitlines() if line.strip()]


@pytest.fixture(scope="module")
def videos(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("videos")
    for i in range(2):
        write_video(root / f"drive{i}.mp4", sudden_object_frames(n=16, h=64, w=128, appear_at=8,
                                                                 seed=i))
    return root


@pytest.mark.slow
def test_json_logs_carry_only_json_lines_with_the_summary_as_an_event(videos, tmp_path):
    out = tmp_path / "out"
    scan = cm("--log-format", "json", "scan", videos, "--out", out, *FAST)
    assert scan.returncode == 0, scan.stderr
    logs, stdout = json_lines(scan.stderr), json_lines(scan.stdout)
    finished = [r for r in logs if r.get("event") == "video_finished"]
    assert len(finished) == 2 and all(r["level"] == "info" for r in finished)
    (summary,) = stdout
    assert summary["event"] == "scan_summary" and summary["videos_scanned"] == 2
    assert summary["corpus"]["n_videos"] == 2

    export = cm("--log-format", "json", "export", out, "--top", "5", "--dest", tmp_path / "x")
    assert export.returncode == 0, export.stderr
    logs, (summary,) = json_lines(export.stderr), json_lines(export.stdout)
    assert summary["event"] == "export_summary" and summary["events"] == len(summary["rows"])
    assert [r["event"] for r in logs if r.get("event") == "event_exported"] == \
        ["event_exported"] * summary["events"]

    report = cm("--log-format", "json", "report", out, "--dest", tmp_path / "r", "--top", "2")
    assert report.returncode == 0, report.stderr
    json_lines(report.stderr)
    (summary,) = json_lines(report.stdout)
    assert summary["event"] == "report_summary" and Path(summary["report"]).is_file()

    bad = cm("--log-format", "json", "export", tmp_path / "nowhere", "--top", "5",
             "--dest", tmp_path / "y")
    (error,) = json_lines(bad.stderr)
    assert bad.returncode == 2 and bad.stdout == ""
    assert error["level"] == "error" and error["exit_code"] == 2 and "nowhere" in error["message"]


@pytest.mark.slow
def test_quiet_prints_nothing_but_errors(videos, tmp_path):
    out = tmp_path / "out"
    for fmt in ("text", "json"):
        r = cm("--log-format", fmt, "scan", videos, "--out", out, *FAST, "--quiet")
        assert r.returncode == 0 and r.stdout == "" and r.stderr == "", (fmt, r.stdout, r.stderr)
    r = cm("export", out, "--top", "2", "--dest", tmp_path / "x", "--quiet")
    assert r.returncode == 0 and r.stdout == "" and r.stderr == ""
    r = cm("report", out, "--dest", tmp_path / "r", "--top", "2", "--quiet")
    assert r.returncode == 0 and r.stdout == "" and r.stderr == ""
    r = cm("export", tmp_path / "nowhere", "--top", "2", "--dest", tmp_path / "y", "--quiet")
    assert r.returncode == 2 and r.stdout == "" and len(r.stderr.splitlines()) == 1


@pytest.mark.slow
def test_json_flag_prints_one_summary_object(videos, tmp_path):
    out = tmp_path / "out"
    r = cm("scan", videos, "--out", out, *FAST, "--json")
    assert r.returncode == 0, r.stderr
    (doc,) = json_lines(r.stdout)
    assert doc["videos_scanned"] == 2 and doc["frames_scanned"] == 32 and doc["out"] == str(out)
    r = cm("export", out, "--top", "50", "--dest", tmp_path / "x", "--json")
    (doc,) = json_lines(r.stdout)
    assert doc["top"] == 50 and 1 <= doc["events"] < 50
    assert doc["written"] == doc["events"] and Path(doc["manifest"]).is_file()
    r = cm("report", out, "--dest", tmp_path / "r", "--top", "2", "--json")
    (doc,) = json_lines(r.stdout)
    assert Path(doc["report"]).name == "index.html"


@pytest.mark.slow
def test_without_a_terminal_each_video_and_event_is_logged_as_it_finishes(videos, tmp_path):
    out = tmp_path / "out"
    r = cm("scan", videos, "--out", out, *FAST)
    assert r.returncode == 0
    finished = [ln for ln in r.stderr.splitlines() if "video finished" in ln]
    assert len(finished) == 2 and all(ln.startswith("cornermine: INFO: ") for ln in finished)
    r = cm("export", out, "--top", "50", "--dest", tmp_path / "x")
    events = [ln for ln in r.stderr.splitlines() if "INFO: events " in ln]
    n = int(r.stdout.split("exported ")[1].split()[0])
    assert len(events) == n and events[-1].split("events ")[1].startswith(f"{n}/{n}:")
    # Fewer events exist than --top asks for: said, not silently fewer.
    assert f"only {n} event(s) exist, fewer than --top 50" in r.stdout


def test_json_logs_report_a_bad_flag_as_one_json_line(tmp_path):
    r = cm("--log-format", "json", "scan", tmp_path, "--out", tmp_path / "o", "--no-such-flag")
    (error,) = json_lines(r.stderr)
    assert r.returncode == 2 and r.stdout == ""
    assert error["event"] == "usage_error" and "--no-such-flag" in error["message"]
