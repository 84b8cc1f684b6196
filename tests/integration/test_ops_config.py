"""Server configuration end to end: cornermine.toml + CORNERMINE_* + flags in a
real scan, ``config show``, ``status``, and JSON logs."""

from __future__ import annotations

import json

import pytest

from cornermine.store.tables import read_meta

from .ops_common import FAST, invoke, make_video


@pytest.mark.slow
def test_scan_layers_file_env_and_flags(tmp_path):
    make_video(tmp_path / "vids" / "a.mp4", 20)
    out = tmp_path / "out"
    out.mkdir()
    (out / "cornermine.toml").write_text(
        '[scan]\nsegmenter = "none"\npredictor = "last"\nsize = "96x64"\nblur = 5\nhistory = 6\n')
    env = {"CORNERMINE_HISTORY": "4", "CORNERMINE_BLUR": "3"}
    r = invoke(["scan", tmp_path / "vids", "--out", out, "--blur", "0"], env=env)
    assert r.exit_code == 0, r.output
    table = next((out / "scores").glob("*.parquet"))
    cfg = read_meta(table)["config"]
    assert cfg["size"] == [96, 64]       # file
    assert cfg["history"] == 4           # env over file
    assert cfg["blur"] == 0              # flag over env
    assert cfg["segmenter"] == "none" and cfg["predictor"] == "last"
    r = invoke(["config", "show", "--out", out, "--json"], env=env)
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["config_file"] == str(out / "cornermine.toml")
    s = doc["settings"]
    assert s["size"] == {"value": [96, 64], "source": f"file:{out / 'cornermine.toml'}"}
    assert s["history"] == {"value": 4, "source": "env:CORNERMINE_HISTORY"}
    assert s["batch"] == {"value": 16, "source": "default"}
    text = invoke(["config", "show", "--out", out], env=env).stdout
    assert "history" in text and "env:CORNERMINE_HISTORY" in text


@pytest.mark.slow
def test_a_config_file_can_hold_roots_and_out_for_cron(tmp_path):
    make_video(tmp_path / "drives" / "a.mp4", 16)
    cfg = tmp_path / "cm.toml"
    cfg.write_text('[scan]\nroots = ["drives"]\nout = "cm"\nsegmenter = "none"\n'
                   'size = "128x64"\n')
    r = invoke(["scan", "--config", cfg])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "cm" / "corpus.parquet").exists()


def test_bad_config_is_one_line_exit_2(tmp_path):
    make_video(tmp_path / "a.mp4", 12)
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[scan]\nbatch = 0\n")
    r = invoke(["scan", tmp_path / "a.mp4", "--out", tmp_path / "o", "--config", cfg, *FAST])
    assert r.exit_code == 2
    assert r.stderr.strip() == f"cornermine: error: --batch must lie in 1..4096, got 0 (from {cfg})"


@pytest.mark.slow
def test_status_reports_scanned_pending_failed_and_the_last_run(tmp_path):
    vids = tmp_path / "vids"
    make_video(vids / "a.mp4", 20)
    (vids / "b.mp4").write_text("not a video")
    out = tmp_path / "out"
    assert invoke(["scan", vids, "--out", out, *FAST]).exit_code == 3
    make_video(vids / "c.mp4", 20)  # discovered by the next run
    r = invoke(["status", out, "--json"])
    assert r.exit_code == 0, r.output
    st = json.loads(r.stdout)
    assert st["scanned"] == 1 and st["failed"] == 1 and st["pending"] == 1
    assert st["pending_videos"] == [str(vids / "c.mp4")]
    assert st["failed_videos"][0]["stage"] == "open"
    run = st["last_run"]
    assert run["status"] == "partial" and run["frames_scanned"] == 20 and run["fps"] > 0
    assert st["running"] is None and st["roots"] == [str(vids)]
    text = invoke(["status", out]).stdout
    assert "1 video(s) scanned, 1 pending, 1 failed" in text and "frames/s" in text
    assert invoke(["status", tmp_path / "nothing"]).exit_code == 2


@pytest.mark.slow
def test_json_logs_carry_the_scan_events(tmp_path):
    vids = tmp_path / "vids"
    make_video(vids / "a.mp4", 16)
    (vids / "b.mp4").write_bytes(b"")
    r = invoke(["--verbose", "--log-format", "json", "scan", vids, "--out", tmp_path / "o",
                *FAST])
    assert r.exit_code == 3
    docs = [json.loads(line) for line in r.stderr.splitlines() if line.strip()]
    messages = [d["message"] for d in docs]
    assert all({"time", "level", "logger", "message"} <= set(d) for d in docs)
    assert any(m.startswith("video started: ") for m in messages)
    assert any(m.startswith("video finished: ") and "frames/s" in m for m in messages)
    assert any(m.startswith("video failed: ") and "b.mp4" in m for m in messages)
    assert any(m.startswith("scan partial: 1 scanned") for m in messages)
    events = {d.get("event") for d in docs}  # extra= fields become JSON keys
    assert {"video_started", "video_finished", "video_failed"} <= events
    assert any(d.get("event") == "video_failed" and d.get("stage") for d in docs)
