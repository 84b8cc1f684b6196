"""Damaged state and bad places: one line with the documented exit code and the file named,
never a traceback; a damaged corpus is rebuilt as it was; ``status`` agrees with ``scan``;
what a killed or starved command left behind is swept by its next run."""

from __future__ import annotations

import json
import os
import shlex
import shutil
import signal
import subprocess
import sys
import time

import pandas as pd
import pyarrow.parquet as pq
import pytest

import cornermine.scanning.worker
from cornermine.corpus.read import read_corpus, stored_meta
from cornermine.store.tables import read_meta

from .ops_common import (
    FAST,
    REPO,
    assert_same_tables,
    cli_env,
    invoke,
    make_video,
    mount_tmpfs,
    scan_fast,
    tables,
    unmount,
)
from .test_ops_badinput import _fill, small_disk  # noqa: F401 - the fixture
from .test_ops_identity import _make_legacy

N = 24


def _one_line(r, code, *words):
    """The command failed with ``code`` and said so in one error line holding ``words``
    (the log lines before it are progress, one per video or event)."""
    assert r.exit_code == code, r.output
    assert "Traceback" not in r.output, r.output
    assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)
    errors = [ln for ln in r.stderr.strip().splitlines() if ln.startswith("cornermine: error:")]
    assert len(errors) == 1 and r.stderr.strip().splitlines()[-1] == errors[0], r.stderr
    for w in words:
        assert str(w) in errors[0], errors[0]
    return errors[0]


def _archive(tmp_path, n=2):
    vids = tmp_path / "vids"
    for k in range(n):
        make_video(vids / f"v{k}.mp4", N, seed=k + 1)
    return vids


def _damage_inside(path):
    """Garbage over the data pages, the footer intact (bit rot, a bad NAS sector)."""
    size = path.stat().st_size
    footer = int.from_bytes(path.read_bytes()[-8:-4], "little") + 8
    with open(path, "r+b") as fh:
        fh.seek(4)
        fh.write(b"\xa5" * (size - footer - 8))


@pytest.fixture
def read_only(tmp_path):
    """A tmpfs remounted read-only: writes fail with EROFS, for root too (needs mount)."""
    mnt = mount_tmpfs(tmp_path / "ro", "16m")

    def seal():
        subprocess.run(["mount", "-o", "remount,ro", str(mnt)], check=True)

    yield mnt, seal
    unmount(mnt)


# --- one line, never a traceback ---------------------------------------------------------

@pytest.mark.slow
def test_a_score_table_damaged_inside_is_one_line_naming_it(tmp_path):
    vids = _archive(tmp_path)
    out = tmp_path / "out"
    scan_fast(vids, "--out", out)
    table = sorted((out / "scores").glob("*.parquet"))[0]
    _damage_inside(table)
    read_meta(table)  # the footer still reads: only the data is gone
    _one_line(invoke(["normalize", out]), 1, table, "damaged", "delete it")
    make_video(vids / "v9.mp4", N, seed=9)
    _one_line(invoke(["scan", vids, "--out", out, *FAST]), 1, table, "damaged")
    table.unlink()  # as the message says; the next scan rescans its video
    scan_fast(vids, "--out", out)
    fresh = tmp_path / "fresh"
    scan_fast(vids, "--out", fresh)
    assert_same_tables(fresh, out)


@pytest.mark.slow
def test_a_corpus_damaged_inside_is_one_line_naming_the_rebuild(tmp_path):
    vids = _archive(tmp_path)
    out = tmp_path / "out"
    scan_fast(vids, "--out", out)
    _damage_inside(out / "corpus.parquet" / "_corpus.parquet")
    for cmd in (["export", out, "--top", 2, "--dest", tmp_path / "d"],
                ["report", out, "--dest", tmp_path / "r"]):
        _one_line(invoke(cmd), 1, "corpus.parquet", f"cornermine normalize {out}")
    assert invoke(["normalize", out]).exit_code == 0
    assert invoke(["export", out, "--top", 2, "--dest", tmp_path / "d"]).exit_code == 0


def test_a_config_file_that_is_not_utf8_is_one_line_exit_2(tmp_path):
    vids = _archive(tmp_path, 1)
    out = tmp_path / "out"
    out.mkdir()
    (out / "cornermine.toml").write_bytes(b'[scan]\nsize = "\xff\xfe"\n')
    _one_line(invoke(["scan", vids, "--out", out, *FAST]), 2, out / "cornermine.toml", "UTF-8")


@pytest.mark.slow
def test_a_dest_that_cannot_be_created_is_one_line_exit_2(tmp_path):
    vids = _archive(tmp_path, 1)
    out = tmp_path / "out"
    scan_fast(vids, "--out", out)
    afile = tmp_path / "afile"
    afile.write_text("x")
    for dest in ("/proc/x", afile / "sub"):
        for cmd in ("export", "report"):
            _one_line(invoke([cmd, out, "--dest", dest, "--top", 1]), 2, "cannot create --dest", dest)
    _one_line(invoke(["segment", vids / "v0.mp4", "--dest", "/proc/x", "--frames", "0",
                      "--seg-size", "256x128"]), 2, "cannot create --dest")


@pytest.mark.slow
def test_read_only_dest_and_out_are_one_line_exit_2(tmp_path, read_only):
    mnt, seal = read_only
    vids = _archive(tmp_path, 1)
    out = mnt / "out"
    scan_fast(vids, "--out", out)
    (mnt / "dest").mkdir()
    before = tables(out)
    seal()
    for cmd in (["export", out, "--top", 1, "--dest", mnt / "dest"],
                ["report", out, "--dest", mnt / "dest"],
                ["export", out, "--top", 1, "--dest", mnt / "new"]):
        _one_line(invoke(cmd), 2, "--dest")
    for cmd in (["normalize", out], ["migrate", out], ["scan", vids, "--out", out, *FAST]):
        _one_line(invoke(cmd), 2, out, "not writable")
    after = tables(out)
    assert sorted(after) == sorted(before)


# --- a damaged corpus is rebuilt as it was ----------------------------------------------

SETTINGS = ["--normalize", "video", "--group-by", "folder", "--smooth", "0.5",
            "--eps-source", "eps_prime"]


@pytest.mark.slow
def test_a_truncated_corpus_is_rebuilt_with_its_recorded_settings(tmp_path):
    vids = _archive(tmp_path, 3)
    out = tmp_path / "out"
    scan_fast(vids, "--out", out)
    assert invoke(["normalize", out, *SETTINGS]).exit_code == 0
    good = read_corpus(out)
    corpus = out / "corpus.parquet" / "_corpus.parquet"  # the side table: the corpus' metadata
    corpus.write_bytes(corpus.read_bytes()[: corpus.stat().st_size // 2])
    st = invoke(["status", out])
    assert st.exit_code == 0 and f"run `cornermine normalize {out}` to rebuild it" in st.stderr
    assert "--force" not in st.stderr and "--normalize video" in st.stderr
    r = scan_fast(vids, "--out", out)
    assert "rebuilt with its recorded settings" in r.stderr
    meta = read_meta(corpus)
    assert (meta["normalize"], meta["group_by"], meta["smooth"], meta["eps_source"]) == \
        ("video", "folder", 0.5, "eps_prime")
    pd.testing.assert_frame_equal(read_corpus(out), good)
    # An OUT that recorded no settings (an older version): refused, with the command.
    runs = out / "runs.jsonl"
    runs.write_text("".join(ln for ln in runs.read_text().splitlines(keepends=True)
                            if "corpus_settings" not in ln))
    corpus.write_bytes(b"PAR1 torn")
    line = _one_line(invoke(["scan", vids, "--out", out, *FAST]), 1, "records no settings",
                     f"cornermine normalize {out} --normalize robust")
    command = shlex.split(line[line.index("`") + 1:line.rindex("`")])
    r = invoke([*command[1:]])
    assert r.exit_code == 0, r.output
    assert read_meta(corpus)["normalize"] == "robust"


# --- status agrees with scan ---------------------------------------------------------------

@pytest.mark.slow
def test_status_after_copying_out_agrees_with_scan(tmp_path, monkeypatch):
    vids = _archive(tmp_path)
    out = tmp_path / "o"
    scan_fast(vids, "--out", out)
    copy = tmp_path / "o2"
    shutil.copytree(out, copy, copy_function=shutil.copy)  # as cp -r: new mtimes
    st = json.loads(invoke(["status", copy, "--json"]).stdout)
    assert st["pending"] == 0 and st["scanned"] == 2, st
    monkeypatch.setattr(cornermine.scanning.worker, "process_video",
                        lambda *a, **k: (_ for _ in ()).throw(AssertionError("no model work")))
    assert "scanned 0 video(s), skipped 2 unchanged" in scan_fast(vids, "--out", copy).stdout


@pytest.mark.slow
def test_status_on_an_out_of_0_1_asks_for_migrate(tmp_path):
    vids = _archive(tmp_path)
    out = tmp_path / "out"
    scan_fast(vids, "--out", out)
    _make_legacy(out)
    r = invoke(["status", out, "--json"])
    assert r.exit_code == 0 and f"cornermine migrate {out}" in r.stderr, r.output
    st = json.loads(r.stdout)
    assert st["pending"] is None and any("migrate" in w for w in st["warnings"])


@pytest.mark.slow
def test_tables_without_a_newer_column_warn_when_it_is_asked_for(tmp_path):
    vids = _archive(tmp_path)
    out = tmp_path / "out"
    scan_fast(vids, "--out", out)
    for p in (out / "scores").glob("*.parquet"):  # as cornermine 0.1 wrote them
        t = pq.read_table(p)
        pq.write_table(t.drop_columns(["eps_prime_exposure", "eps_prime_splat"]), p)
    _make_legacy(out)
    assert invoke(["migrate", out]).exit_code == 0  # rewrites them with null columns
    r = invoke(["normalize", out, "--eps-source", "eps_prime_exposure"])
    assert r.exit_code == 0, r.output
    assert "scanned before column eps_prime_exposure existed" in r.stderr
    assert stored_meta(out).to_dict()["eps_source"] == "eps_prime"


@pytest.mark.slow
def test_a_report_with_thumbs_linking_out_of_dest_is_refused(tmp_path):
    vids = _archive(tmp_path, 1)
    out, dest, elsewhere = tmp_path / "out", tmp_path / "rep", tmp_path / "elsewhere"
    scan_fast(vids, "--out", out)
    dest.mkdir()
    elsewhere.mkdir()
    (dest / "thumbs").symlink_to(elsewhere)
    _one_line(invoke(["report", out, "--dest", dest]), 2, "link out of --dest")
    assert not list(elsewhere.iterdir())


# --- left-overs are swept by the next run of the same command -----------------------------

@pytest.mark.slow
def test_files_of_a_killed_export_are_removed_by_the_next_export(tmp_path):
    vids = tmp_path / "vids"
    for k in range(3):
        make_video(vids / f"v{k}.mp4", 120, seed=k + 1)
    out, dest = tmp_path / "out", tmp_path / "dest"
    scan_fast(vids, "--out", out)
    p = subprocess.Popen([sys.executable, "-m", "cornermine", "export", str(out), "--top", "3",
                          "--dest", str(dest), "--frames", "all", "--overlay", "--before", "2",
                          "--after", "2"], cwd=REPO, env=cli_env(), stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL)
    while p.poll() is None and len(list(dest.glob("frames/*/*.png"))) < 5:
        time.sleep(0.01)
    os.kill(p.pid, signal.SIGKILL)
    assert p.wait() == -signal.SIGKILL, "the export finished before it could be killed"
    assert list(dest.glob("frames/*/*.png"))
    r = invoke(["export", out, "--top", 1, "--dest", dest])
    assert r.exit_code == 0, r.output
    listed = set()
    for row in pq.read_table(dest / "manifest.parquet").to_pylist():
        listed |= {row["clip_path"], *(row["frame_paths"] or [])}
    left = sorted(str(f.relative_to(dest)) for f in dest.rglob("*") if f.is_file()
                  and str(f.relative_to(dest)) not in listed
                  and f.name not in ("manifest.parquet", "manifest.csv", ".cornermine"))
    assert left == []


@pytest.mark.slow
def test_a_killed_normalize_leaves_nothing_after_the_next_normalize(tmp_path):
    vids = _archive(tmp_path, 1)
    out = tmp_path / "out"
    scan_fast(vids, "--out", out)
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()
    left = out / f".corpus.tmp-{dead}.parquet"
    left.write_bytes(b"half a corpus")
    assert invoke(["normalize", out]).exit_code == 0
    assert not left.exists()


@pytest.mark.slow
def test_a_full_disk_during_export_leaves_no_partial_clip(tmp_path, small_disk):  # noqa: F811
    vids = tmp_path / "vids"
    make_video(vids / "a.mp4", 120, seed=1, size=(320, 192))
    out, dest = tmp_path / "out", small_disk / "dest"
    scan_fast(vids, "--out", out)
    assert invoke(["export", out, "--top", 1, "--dest", dest, "--before", "0"]).exit_code == 0
    _fill(small_disk, 4 << 10)  # room for the journal, not for the clip
    r = invoke(["export", out, "--top", 1, "--dest", dest, "--before", "2", "--after", "2",
                "--codec", "h264"])
    _one_line(r, 6, "no space left on device", ".mp4")
    assert not [p for p in small_disk.rglob("*") if ".tmp-" in p.name]
    (small_disk / "filler").unlink()
    assert invoke(["export", out, "--top", 1, "--dest", dest]).exit_code == 0
