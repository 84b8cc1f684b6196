"""Video identity on real archive layouts: a video is its content, its path an
attribute. Each test is the reproduction of a data-loss or duplication case."""

from __future__ import annotations

import hashlib
import json
import os
import shutil

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

import cornermine.scanning.plan
import cornermine.scanning.worker
from cornermine.corpus.read import read_corpus
from cornermine.store.tables import META_KEY, read_meta

from .ops_common import FAST, forbid, invoke, make_video, scan_fast, tables

N = 24


def _corpus(out) -> pd.DataFrame:
    return read_corpus(out, columns=["video_id", "path", "frame"])


@pytest.mark.slow
def test_same_folder_names_under_two_roots_are_two_videos(tmp_path):
    r1, r2 = tmp_path / "a/r1/videos", tmp_path / "a/r2/videos"
    make_video(r1 / "a.mp4", N, seed=1)
    make_video(r2 / "a.mp4", N, seed=2)
    out = tmp_path / "out"
    assert "scanned 2 video(s)" in scan_fast(r1, r2, "--out", out).stdout
    assert _corpus(out)["video_id"].nunique() == 2
    assert "scanned 0 video(s), skipped 2 unchanged" in scan_fast(r1, r2, "--out", out).stdout
    st = json.loads(invoke(["status", out, "--json"]).stdout)
    assert st["pending"] == 0 and st["scanned"] == 2


@pytest.mark.slow
def test_one_file_through_two_roots_or_a_root_and_a_file_is_one_video(tmp_path):
    data = tmp_path / "data"
    make_video(data / "sub/x.mp4", N, seed=1)
    make_video(data / "y.mp4", N, seed=2)
    out = tmp_path / "out"
    scan_fast(data / "sub", "--out", out)
    assert "scanned 1 video(s), skipped 1 unchanged" in scan_fast(data, "--out", out).stdout
    assert _corpus(out)["video_id"].nunique() == 2
    r = invoke(["export", out, "--top", "2", "--dest", tmp_path / "dest"])
    assert r.exit_code == 0, r.output
    rows = pd.read_parquet(tmp_path / "dest/manifest.parquet")
    assert not rows.duplicated(["path", "peak_frame"]).any()
    out2 = tmp_path / "out2"
    assert "scanned 2 video(s)" in scan_fast(data, data / "sub/x.mp4", "--out", out2).stdout
    assert _corpus(out2)["video_id"].nunique() == 2


@pytest.mark.slow
def test_a_copy_is_one_video_scanned_once_and_later_runs_do_not_hash_it(tmp_path, monkeypatch):
    data = tmp_path / "data"
    make_video(data / "x.mp4", N, seed=1)
    (data / "backup").mkdir()
    shutil.copy(data / "x.mp4", data / "backup/x-copy.mp4")
    out = tmp_path / "out"
    r = scan_fast(data, "--out", out)
    assert "scanned 1 video(s)" in r.stdout and "1 path(s) hold a copy" in r.stdout
    corpus = _corpus(out)
    assert corpus["video_id"].nunique() == 1 and len(corpus) == N
    assert corpus["path"].iloc[0].endswith("backup/x-copy.mp4")  # first in natural order
    forbid(monkeypatch, cornermine.scanning.plan, "file_fingerprint")
    forbid(monkeypatch, cornermine.scanning.worker, "process_video")
    assert "scanned 0 video(s), skipped 1 unchanged" in scan_fast(data, "--out", out).stdout


@pytest.mark.slow
def test_prune_only_removes_videos_whose_file_is_gone(tmp_path):
    a, b, empty = tmp_path / "A", tmp_path / "B", tmp_path / "mnt"
    make_video(a / "a1.mp4", N, seed=1)
    make_video(a / "a2.mp4", N, seed=2)
    make_video(b / "b1.mp4", N, seed=3)
    empty.mkdir()
    out = tmp_path / "out"
    scan_fast(a, b, "--out", out)
    r = scan_fast(a, "--out", out, "--prune")
    assert "pruned" not in r.stdout and _corpus(out)["video_id"].nunique() == 3  # B is kept
    r = scan_fast(empty, "--out", out, "--prune")  # an unmounted archive: a warning, no loss
    assert "is empty" in r.stderr and _corpus(out)["video_id"].nunique() == 3
    (a / "a1.mp4").unlink()
    r = scan_fast(a, "--out", out, "--prune")
    assert "pruned 1 table(s)" in r.stdout
    assert sorted(os.path.basename(p) for p in _corpus(out)["path"].unique()) == ["a2.mp4", "b1.mp4"]


@pytest.mark.slow
def test_a_moved_archive_is_recognised_without_model_work(tmp_path, monkeypatch):
    src = tmp_path / "x/a/root"
    make_video(src / "day1/d1.mp4", N, seed=1)
    make_video(src / "day2/d2.mp4", N, seed=2)
    out = tmp_path / "out"
    scan_fast(src, "--out", out)
    before = tables(out)
    dst = tmp_path / "x/b/root"
    dst.parent.mkdir(parents=True)
    shutil.move(src, dst)
    with monkeypatch.context() as m:
        forbid(m, cornermine.scanning.worker, "process_video")
        r = scan_fast(dst, "--out", out)
    assert "scanned 0 video(s), skipped 2 unchanged" in r.stdout
    assert "2 video(s) moved" in r.stdout
    after = tables(out)
    assert sorted(before) == sorted(after)  # same ids
    for name in before:
        if name.startswith("scores/"):
            assert after[name]["path"].str.startswith(str(dst)).all()
            assert after[name]["eps_prime"].equals(before[name]["eps_prime"])
            assert read_meta(out / name)["path"].startswith(str(dst))
    assert _corpus(out)["path"].str.startswith(str(dst)).all()
    r = invoke(["export", out, "--top", "2", "--dest", tmp_path / "dest"])
    assert r.exit_code == 0, r.output


@pytest.mark.slow
def test_out_and_exports_inside_the_root_are_never_scanned(tmp_path):
    root = tmp_path / "R"
    make_video(root / "v1.mp4", N, seed=1)
    make_video(root / "v2.mp4", N, seed=2)
    out = root / "out"
    scan_fast(root, "--out", out)
    for dest in (out / "exp", root / "exp2"):
        r = invoke(["export", out, "--top", "2", "--dest", dest])
        assert r.exit_code == 0 and list((dest / "clips").glob("*.mp4")), r.output
    r = scan_fast(root, "--out", out)
    assert "scanned 0 video(s), skipped 2 unchanged" in r.stdout
    assert _corpus(out)["video_id"].nunique() == 2


def test_an_out_folder_of_an_older_version_is_not_scanned_either(tmp_path):
    from cornermine.video.discover import discover

    root = tmp_path / "R"
    make_video(root / "v1.mp4", 8, seed=1)
    old = root / "old_out"
    (old / "scores").mkdir(parents=True)
    (old / "runs.jsonl").write_text("")
    make_video(old / "scores/not-a-video-of-yours.mp4", 8, seed=2)
    assert [r.path.name for r in discover([root])] == ["v1.mp4"]


@pytest.mark.slow
def test_export_report_evaluate_on_a_corpus_where_every_video_failed(tmp_path):
    vids = tmp_path / "vids"
    vids.mkdir()
    (vids / "broken.mp4").write_bytes(b"\x00\x00\x00\x18ftypmp42" + os.urandom(2000))
    out = tmp_path / "out"
    scan_fast(vids, "--out", out, code=(3,))
    labels = tmp_path / "labels.csv"
    labels.write_text("path,start,end,unit\nbroken.mp4,0,1,frames\n")
    for cmd in (["export", out, "--top", "2", "--dest", tmp_path / "d1"],
                ["report", out, "--dest", tmp_path / "d2"],
                ["evaluate", out, "--labels", labels]):
        r = invoke(cmd)
        assert r.exit_code == 0, r.output
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and "no scored frame" in lines[0] and "Traceback" not in r.output
    assert not (tmp_path / "d1").exists() and not (tmp_path / "d2").exists()


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["cornermine footer, other columns", "plain parquet", "garbage"])
def test_foreign_tables_in_scores_are_refused_before_any_model_runs(tmp_path, monkeypatch, kind):
    vids = tmp_path / "vids"
    make_video(vids / "a.mp4", N, seed=1)
    out = tmp_path / "out"
    scan_fast(vids, "--out", out)
    foreign = out / "scores" / "zz-foreign.parquet"
    if kind == "garbage":
        foreign.write_bytes(b"not parquet")
    else:
        t = pa.table({"x": [1, 2]})
        if kind.startswith("cornermine"):
            t = t.replace_schema_metadata({META_KEY: json.dumps({"video_id": "zz"}).encode()})
        pq.write_table(t, foreign)
    make_video(vids / "b.mp4", N, seed=2)
    forbid(monkeypatch, cornermine.scanning.worker, "process_video")
    for cmd in (["scan", vids, "--out", out, *FAST], ["normalize", out]):
        r = invoke(cmd)
        assert r.exit_code == 1, r.output
        msg = r.stderr.strip().splitlines()
        assert len(msg) == 1 and "zz-foreign.parquet" in msg[0] and "move it out" in msg[0]
    assert foreign.exists()  # never deleted


@pytest.mark.slow
def test_a_configuration_change_that_would_mix_configs_is_refused_first(tmp_path, monkeypatch):
    a, b = tmp_path / "A", tmp_path / "B"
    make_video(a / "a.mp4", N, seed=1)
    make_video(b / "b.mp4", N, seed=2)
    out = tmp_path / "out"
    scan_fast(a, b, "--out", out)
    with monkeypatch.context() as m:
        forbid(m, cornermine.scanning.worker, "process_video")
        r = invoke(["scan", a, "--out", out, *FAST, "--blur", "0"])
    assert r.exit_code == 1 and "another configuration" in r.stderr and "blur" in r.stderr
    assert "scanned 2 video(s)" in scan_fast(a, b, "--out", out, "--blur", "0").stdout


def _make_legacy(out):
    """Rewrite OUT as cornermine 0.1 left it: tables named sha256(rel_path)."""
    for p in sorted((out / "scores").glob("*.parquet")):
        meta = read_meta(p)
        vid = hashlib.sha256(meta["rel_path"].encode()).hexdigest()[:16]
        t = pq.read_table(p)
        t = t.set_column(0, "video_id", pa.array([vid] * t.num_rows, pa.string()))
        meta["video_id"] = vid
        t = t.replace_schema_metadata({META_KEY: json.dumps(meta).encode()})
        pq.write_table(t, p.with_name(f"{vid}.parquet"))
        p.unlink()
    (out / "index.parquet").unlink()


@pytest.mark.slow
def test_an_out_of_cornermine_0_1_is_migrated_without_losing_a_row(tmp_path, monkeypatch):
    vids = tmp_path / "vids"
    make_video(vids / "a.mp4", N, seed=1)
    make_video(vids / "sub/b.mp4", N, seed=2)
    out = tmp_path / "out"
    scan_fast(vids, "--out", out)
    current = tables(out)
    _make_legacy(out)
    forbid(monkeypatch, cornermine.scanning.worker, "process_video")
    r = invoke(["scan", vids, "--out", out, *FAST])
    assert r.exit_code == 2 and f"cornermine migrate {out}" in r.stderr, r.output
    r = invoke(["migrate", out])
    assert r.exit_code == 0 and "2 table(s) renamed" in r.stdout, r.output
    migrated = tables(out)
    assert sorted(migrated) == sorted(current)
    for name in current:
        if name.startswith("scores/"):
            pd.testing.assert_frame_equal(migrated[name], current[name])
    assert "scanned 0 video(s), skipped 2 unchanged" in scan_fast(vids, "--out", out).stdout
    assert "0 table(s) renamed by content, 2 already current" in invoke(["migrate", out]).stdout


@pytest.mark.slow
def test_migrating_one_file_stored_twice_by_0_1_merges_it_and_says_so(tmp_path):
    data = tmp_path / "data"
    make_video(data / "sub/x.mp4", N, seed=1)
    out = tmp_path / "out"
    scan_fast(data / "sub", "--out", out)
    _make_legacy(out)
    # 0.1 gave the same file a second id when it was reached through its parent folder.
    only = next((out / "scores").glob("*.parquet"))
    meta = read_meta(only)
    meta["rel_path"] = "data/sub/x.mp4"
    vid2 = hashlib.sha256(meta["rel_path"].encode()).hexdigest()[:16]
    meta["video_id"] = vid2
    t = pq.read_table(only).replace_schema_metadata({META_KEY: json.dumps(meta).encode()})
    pq.write_table(t, only.with_name(f"{vid2}.parquet"))
    r = invoke(["migrate", out])
    assert r.exit_code == 0 and "1 duplicate(s) of one video merged" in r.stdout, r.output
    assert "merged: " in r.stdout and len(list((out / "scores").glob("*.parquet"))) == 1
    assert len(_corpus(out)) == N


@pytest.mark.slow
def test_a_killed_export_leaves_no_temporaries_after_the_next_export(tmp_path):
    import subprocess
    import sys

    vids = tmp_path / "vids"
    make_video(vids / "a.mp4", N, seed=1)
    out, dest = tmp_path / "out", tmp_path / "dest"
    scan_fast(vids, "--out", out)
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()
    leftovers = [dest / "clips" / f".a_clip.tmp-{dead}.mp4", dest / f".manifest.tmp-{dead}.parquet",
                 dest / "frames/a_clip" / f".f000001.tmp-{dead}.png"]
    for p in leftovers:
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(b"half written")
    r = invoke(["export", out, "--top", "1", "--dest", dest])
    assert r.exit_code == 0, r.output
    assert not [p for p in dest.rglob("*") if ".tmp-" in p.name]


@pytest.mark.slow
@pytest.mark.parametrize("bad", ["/etc/passwd", "../outside.mp4", "clips/../../outside.mp4"])
def test_a_manifest_path_that_leaves_dest_is_refused(tmp_path, bad):
    vids = tmp_path / "vids"
    make_video(vids / "a.mp4", N, seed=1)
    out, dest = tmp_path / "out", tmp_path / "dest"
    scan_fast(vids, "--out", out)
    assert invoke(["export", out, "--top", "1", "--dest", dest]).exit_code == 0
    m = pq.read_table(dest / "manifest.parquet")
    m = m.set_column(m.schema.get_field_index("clip_path"), "clip_path",
                     pa.array([bad] * m.num_rows, pa.string()))
    pq.write_table(m, dest / "manifest.parquet")
    (tmp_path / "outside.mp4").write_bytes(b"keep me")
    r = invoke(["export", out, "--top", "2", "--dest", dest])
    assert r.exit_code == 1 and len(r.stderr.strip().splitlines()) == 1, r.output
    assert "not a path inside DEST" in r.stderr
    assert (tmp_path / "outside.mp4").read_bytes() == b"keep me"


@pytest.mark.slow
def test_a_clips_folder_linking_out_of_dest_is_refused(tmp_path):
    vids = tmp_path / "vids"
    make_video(vids / "a.mp4", N, seed=1)
    out, dest, elsewhere = tmp_path / "out", tmp_path / "dest", tmp_path / "elsewhere"
    scan_fast(vids, "--out", out)
    dest.mkdir()
    elsewhere.mkdir()
    (dest / "clips").symlink_to(elsewhere)
    r = invoke(["export", out, "--top", "1", "--dest", dest])
    assert r.exit_code == 2 and "link out of --dest" in r.stderr, r.output
    assert not list(elsewhere.iterdir())


@pytest.mark.slow
def test_labels_past_the_end_of_a_video_and_other_label_errors_exit_2(tmp_path):
    vids = tmp_path / "vids"
    make_video(vids / "a.mp4", N, seed=1)
    out = tmp_path / "out"
    scan_fast(vids, "--out", out)
    past = tmp_path / "past.csv"
    past.write_text(f"path,start,end,unit\na.mp4,10,{N},frames\n")  # frames 0..N-1 exist
    r = invoke(["evaluate", out, "--labels", past])
    assert r.exit_code == 2 and f"ends at {N} frames, after the video's last frame" in r.stderr, r.output
    ok = tmp_path / "ok.csv"
    ok.write_text(f"path,start,end,unit\na.mp4,10,{N - 1},frames\n")
    assert invoke(["evaluate", out, "--labels", ok]).exit_code == 0
    unknown = tmp_path / "unknown.csv"
    unknown.write_text("path,start,end,unit\nnope.mp4,1,2,frames\n")
    assert invoke(["evaluate", out, "--labels", unknown]).exit_code == 2


@pytest.mark.slow
def test_status_warns_about_an_unreadable_corpus_and_forgets_deleted_failures(tmp_path):
    vids = tmp_path / "vids"
    make_video(vids / "a.mp4", N, seed=1)
    bad = vids / "broken.mp4"
    bad.write_bytes(b"\x00\x00\x00\x18ftypmp42" + os.urandom(2000))
    out = tmp_path / "out"
    scan_fast(vids, "--out", out, code=(3,))
    assert json.loads(invoke(["status", out, "--json"]).stdout)["failed"] == 1
    bad.unlink()
    st = json.loads(invoke(["status", out, "--json"]).stdout)
    assert st["failed"] == 0 and st["failed_videos"] == []
    (out / "corpus.parquet" / "_corpus.parquet").write_bytes(b"garbage")  # the side table
    r = invoke(["status", out])
    assert r.exit_code == 0 and "warning" in r.stderr and "corpus.parquet" in r.stderr


def test_a_missing_root_leaves_no_out_behind_and_normalize_wants_an_out(tmp_path):
    out = tmp_path / "out"
    r = invoke(["scan", tmp_path / "nope", "--out", out, *FAST])
    assert r.exit_code == 2 and not out.exists()
    plain = tmp_path / "plain"
    plain.mkdir()
    r = invoke(["normalize", plain])
    assert r.exit_code == 2 and "not an output folder" in r.stderr
    assert list(plain.iterdir()) == []


@pytest.mark.slow
def test_image_folders_follow_min_age_and_a_touch_is_not_a_change(tmp_path, monkeypatch):
    import cv2
    import numpy as np

    seq = tmp_path / "vids/seq"
    seq.mkdir(parents=True)
    rng = np.random.default_rng(0)
    for i in range(6):
        cv2.imwrite(str(seq / f"f{i}.png"), rng.integers(0, 255, (64, 96, 3), dtype=np.uint8))
    out = tmp_path / "out"
    r = scan_fast(tmp_path / "vids", "--out", out, "--min-age", "3600")
    assert "scanned 0 video(s)" in r.stdout and "1 video(s) modified less than" in r.stdout
    assert "scanned 1 video(s)" in scan_fast(tmp_path / "vids", "--out", out).stdout
    for f in seq.iterdir():
        st = f.stat()
        os.utime(f, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    forbid(monkeypatch, cornermine.scanning.worker, "process_video")
    assert "skipped 1 unchanged" in scan_fast(tmp_path / "vids", "--out", out).stdout


@pytest.mark.slow
def test_an_unreadable_subfolder_is_a_discover_failure_and_is_never_pruned(tmp_path, monkeypatch):
    vids = tmp_path / "vids"
    make_video(vids / "a.mp4", N, seed=1)
    make_video(vids / "locked/b.mp4", N, seed=2)
    out = tmp_path / "out"
    scan_fast(vids, "--out", out)
    real_scandir, real_lexists = os.scandir, os.path.lexists

    def locked(path) -> bool:
        return isinstance(path, (str, os.PathLike)) and "locked" in os.fspath(path)

    def scandir(path="."):
        if locked(path) and os.fspath(path).endswith("locked"):
            raise PermissionError(13, "Permission denied", os.fspath(path))
        return real_scandir(path)

    # As root, chmod 000 does not stop us; simulate what a user without rights sees:
    # os.walk cannot list the folder and lstat fails below it.
    monkeypatch.setattr(os, "scandir", scandir)
    monkeypatch.setattr(os.path, "lexists", lambda p: not locked(p) and real_lexists(p))
    r = scan_fast(vids, "--out", out, "--prune", code=(3,))
    assert "skipped 1 unchanged" in r.stdout and "pruned" not in r.stdout
    err = pq.read_table(out / "errors.parquet").to_pylist()
    assert [(e["stage"], os.path.basename(e["path"])) for e in err] == [("discover", "locked")]
    assert "Permission denied" in err[0]["reason"]
    assert _corpus(out)["video_id"].nunique() == 2  # b.mp4 is not taken for gone


def test_a_file_declaring_1000_fps_is_accepted(tmp_path):
    from cornermine.video.decode import probe
    from cornermine.video.discover import VideoRef

    path = make_video(tmp_path / "fast.mp4", 10, seed=1, fps=1000)
    info = probe(VideoRef(path, "file", "fast.mp4"))
    if info.fps != 1000:
        pytest.skip(f"the encoder stored {info.fps} fps, not 1000")
    assert info.fps == 1000


@pytest.mark.slow
def test_tables_without_a_later_ablation_column_stay_valid(tmp_path):
    """A table from before eps_prime_exposure existed (e.g. migrated from 0.1) is read
    with nulls there; evaluate --ablate leaves that row out and says why."""
    vids = tmp_path / "vids"
    make_video(vids / "a.mp4", N, seed=1)
    make_video(vids / "b.mp4", N, seed=2)
    out = tmp_path / "out"
    scan_fast(vids, "--out", out)
    table = sorted((out / "scores").glob("*.parquet"))[0]
    t = pq.read_table(table)
    pq.write_table(t.drop_columns(["eps_prime_exposure"]), table)
    r = invoke(["normalize", out])
    assert r.exit_code == 0, r.output
    corpus = read_corpus(out)
    old = corpus["video_id"] == table.stem
    assert corpus.loc[old, "eps_prime_exposure"].isna().all()
    assert corpus.loc[~old & corpus["eps_prime"].notna(), "eps_prime_exposure"].notna().all()
    labels = tmp_path / "labels.csv"
    labels.write_text("path,start,end,unit\na.mp4,10,14,frames\n")
    r = invoke(["evaluate", out, "--labels", labels, "--ablate"])
    assert r.exit_code == 0, r.output
    assert "[eps_prime_exposure]" not in r.stdout and "rescan them to add it" in r.stderr
    assert "[eps_prime_noblur]" in r.stdout
