"""`cornermine export` end to end: real scans of the shipped clips, generated videos and an
image-sequence folder; clips are decoded back and compared with their sources."""

from __future__ import annotations

import hashlib
import importlib.util
from pathlib import Path

import av
import cv2
import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from cornermine.cli.main import app
from cornermine.corpus.events import Selection
from cornermine.corpus.read import find_events, read_corpus, stored_meta
from cornermine.store.tables import read_meta
from tests.conftest import CLIPS, REPO

runner = CliRunner()


def cli(*args: str, ok: bool = True):
    res = runner.invoke(app, [str(a) for a in args])
    if ok:
        assert res.exit_code == 0, res.output
    return res


def scan(root: Path, out: Path, *extra: str) -> Path:
    cli("scan", root, "--out", out, "--segmenter", "none", "--size", "128x64", "--quiet", *extra)
    return out


def make_video(path: Path, n: int = 40, size=(160, 96), fps: float = 10.0, jump: int = 25) -> Path:
    """A drifting gradient; a bright square appears at frame ``jump`` (the corner case)."""
    w, h = size
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
    x = np.linspace(0, 255, w, dtype=np.float32)
    for i in range(n):
        img = np.tile(((x + 3 * i) % 256).astype(np.uint8), (h, 1))
        frame = cv2.merge([img, np.full_like(img, 80), 255 - img])
        if jump <= i < jump + 4:
            cv2.rectangle(frame, (w // 3, h // 2), (w // 3 + 30, h // 2 + 30), (255, 255, 255), -1)
        vw.write(frame)
    vw.release()
    return path


def two_videos(src: Path, first: str = "a.mp4", second: str = "b.mp4") -> Path:
    """Folder ``src`` with two generated videos: 40 frames (event at 25) and 30 (event at 12)."""
    src.mkdir(parents=True)
    make_video(src / first, n=40, jump=25)
    make_video(src / second, n=30, jump=12)
    return src


def decode(path: Path) -> list[np.ndarray]:
    with av.open(str(path)) as c:
        return [f.to_ndarray(format="rgb24") for f in c.decode(video=0)]


def source_frames(path: Path, lo: int, hi: int) -> list[np.ndarray]:
    cap = cv2.VideoCapture(str(path))
    out = []
    for i in range(hi + 1):
        ok, f = cap.read()
        if not ok:
            break
        if i >= lo:
            out.append(cv2.cvtColor(f, cv2.COLOR_BGR2RGB))
    cap.release()
    return out


def tree_hashes(root: Path) -> dict[str, tuple[str, int]]:
    return {p.relative_to(root).as_posix(): (hashlib.sha256(p.read_bytes()).hexdigest(),
                                             p.stat().st_mtime_ns)
            for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def shared_out(tmp_path_factory) -> Path:
    """A scan of the two shipped real clips (``examples/data``)."""
    return scan(CLIPS, tmp_path_factory.mktemp("clips") / "out")


@pytest.fixture(scope="module")
def gen_out(tmp_path_factory) -> tuple[Path, Path]:
    d = tmp_path_factory.mktemp("gen")
    src = d / "videos"
    src.mkdir()
    make_video(src / "drive a.mp4")
    return scan(src, d / "out", "--history", "2"), src


@pytest.mark.slow
def test_top5_on_shared_clips(shared_out, tmp_path):
    dest = tmp_path / "x"
    res = cli("export", shared_out, "--top", "5", "--dest", dest)
    assert "exported" in res.output
    m = pd.read_parquet(dest / "manifest.parquet")
    csv = pd.read_csv(dest / "manifest.csv")
    assert 1 <= len(m) <= 5 and len(csv) == len(m)
    assert list(csv["clip_path"]) == list(m["clip_path"])
    assert sorted(p.name for p in (dest / "clips").iterdir()) == sorted(Path(p).name for p in m["clip_path"])
    assert list(m["eps_peak"]) == sorted(m["eps_peak"], reverse=True)
    # the K highest: a prefix of the unbounded greedy selection
    everything = find_events(shared_out, Selection(top=10_000))
    assert [(e.video_id, e.peak_frame) for e in everything[:len(m)]] == \
        list(zip(m["video_id"], m["peak_frame"]))
    assert m["sample_weight"].mean() == pytest.approx(1.0)
    for r in m.itertuples():
        frames = decode(dest / r.clip_path)
        assert len(frames) == r.clip_frames == r.clip_end_frame - r.clip_start_frame + 1
        assert frames[0].shape == (r.source_height, r.source_width, 3)
        assert r.clip_codec in ("libx264", "libopenh264", "h264")
        with av.open(str(dest / r.clip_path)) as c:
            assert c.streams.video[0].codec_context.name == "h264"
            assert c.streams.video[0].codec_context.pix_fmt == "yuv420p"
        src = source_frames(Path(r.path), r.clip_start_frame, r.clip_end_frame)
        k = r.peak_frame - r.clip_start_frame
        assert cv2.PSNR(frames[k], src[k]) > 30  # the clip really is the source, at the peak
        assert 0 <= r.box_x0 < r.box_x1 <= r.source_width and 0 <= r.box_y0 < r.box_y1 <= r.source_height


@pytest.mark.slow
def test_threshold_is_strict_at_the_boundary(shared_out):
    eps = read_corpus(shared_out, columns=["video_id", "frame", "eps"]).dropna()
    theta = float(np.sort(eps["eps"].unique())[len(eps) // 2])
    assert 0 < theta < 1

    def covered(th: float) -> set:
        evs = find_events(shared_out, Selection(threshold=th, min_gap=0.0, score="eps"))
        return {(e.video_id, f) for e in evs for f in range(e.start_frame, e.end_frame + 1)}

    above = set(map(tuple, eps.loc[eps["eps"] > theta, ["video_id", "frame"]].to_numpy().tolist()))
    at = set(map(tuple, eps.loc[eps["eps"] == theta, ["video_id", "frame"]].to_numpy().tolist()))
    assert covered(theta) == above  # eps == theta is not selected
    assert covered(float(np.nextafter(theta, 0))) == above | at


@pytest.mark.slow
def test_dry_run_writes_nothing(shared_out, tmp_path):
    dest = tmp_path / "never"
    res = cli("export", shared_out, "--threshold", "0.3", "--dest", dest, "--dry-run")
    assert "eps_peak" in res.output and "would be exported" in res.output
    assert not dest.exists()


@pytest.mark.slow
@pytest.mark.parametrize("args, msg", [
    (["--threshold", "1"], "strictly between 0 and 1"),
    (["--threshold", "0"], "strictly between 0 and 1"),
    (["--top", "3", "--threshold", "0.5"], "exactly one"),
    ([], "exactly one"),
    (["--top", "3", "--frames", "every"], "--frames"),
    (["--top", "3", "--score", "eps_prime"], "--score must be one of"),
])
def test_bad_flags_are_one_line_errors(gen_out, tmp_path, args, msg):
    out, _ = gen_out
    res = cli("export", out, "--dest", tmp_path / "d", *args, ok=False)
    assert res.exit_code == 2
    assert msg in res.output and res.output.count("\n") == 1
    assert not (tmp_path / "d").exists()


@pytest.mark.slow
def test_refuses_dest_in_out_or_scores(gen_out):
    out, _ = gen_out
    before = tree_hashes(out)
    for dest in (out, out / "scores", out / "scores" / "x"):
        res = cli("export", out, "--top", "2", "--dest", dest, ok=False)
        assert res.exit_code == 2 and "--dest must not" in res.output
    assert tree_hashes(out) == before


@pytest.mark.slow
def test_idempotent_and_stale_clips_removed_only_inside_dest(gen_out, tmp_path):
    out, _ = gen_out
    dest = tmp_path / "exp"
    dest.mkdir()
    (dest / "notes.txt").write_text("mine")
    outside = tmp_path / "outside.mp4"
    outside.write_bytes(b"keep")
    cli("export", out, "--top", "3", "--min-gap", "0.5", "--dest", dest, "--frames", "all")
    first = tree_hashes(dest)
    res = cli("export", out, "--top", "3", "--min-gap", "0.5", "--dest", dest, "--frames", "all")
    assert "0 written" in res.output
    second = tree_hashes(dest)
    assert second.keys() == first.keys()
    for name, (digest, mtime) in first.items():  # same content; media files not even rewritten
        assert second[name][0] == digest
        assert second[name][1] == mtime or name.startswith("manifest.")
    m = pd.read_parquet(dest / "manifest.parquet")
    assert len(m) == len(set(m["clip_path"])) and len(m) >= 2
    cli("export", out, "--top", "1", "--dest", dest)
    m1 = pd.read_parquet(dest / "manifest.parquet")
    files = {p.relative_to(dest).as_posix() for p in dest.rglob("*") if p.is_file()}
    assert files == {"notes.txt", "manifest.parquet", "manifest.csv", ".cornermine", *m1["clip_path"]}
    assert outside.read_bytes() == b"keep" and (dest / "notes.txt").read_text() == "mine"
    assert read_meta(dest / "manifest.parquet")["export"]["top"] == 1


@pytest.mark.slow
def test_generated_video_clip_matches_source(gen_out, tmp_path):
    out, src = gen_out
    dest = tmp_path / "g"
    cli("export", out, "--top", "1", "--before", "1", "--after", "0.5", "--dest", dest,
        "--overlay", "--frames", "peak")
    r = pd.read_parquet(dest / "manifest.parquet").iloc[0]
    assert r["peak_frame"] in range(25, 30)  # the square appears at frame 25
    assert r["clip_start_frame"] == max(0, r["start_frame"] - 10)
    assert r["clip_end_frame"] == min(39, r["end_frame"] + 5)
    frames = decode(dest / r["clip_path"])
    assert len(frames) == r["clip_frames"] and frames[0].shape == (96, 160, 3)
    overlay = decode(dest / r["overlay_path"])
    assert len(overlay) == len(frames)
    assert (dest / r["overlay_peak_path"]).is_file()
    peak = cv2.imread(str(dest / r["peak_frame_path"]))
    assert peak.shape == (96, 160, 3)
    assert list(r["frame_paths"]) == [r["peak_frame_path"]]


@pytest.mark.slow
def test_mp4v_fallback_codec(gen_out, tmp_path):
    out, _ = gen_out
    dest = tmp_path / "m"
    cli("export", out, "--top", "1", "--dest", dest, "--codec", "mp4v")
    r = pd.read_parquet(dest / "manifest.parquet").iloc[0]
    assert r["clip_codec"] == "mp4v"
    cap = cv2.VideoCapture(str(dest / r["clip_path"]))
    n = 0
    while cap.read()[0]:
        n += 1
    assert n == r["clip_frames"]


@pytest.mark.slow
def test_image_sequence_folder_with_odd_name(tmp_path):
    folder = tmp_path / "src" / "drive #1 (ü);rm -rf"
    folder.mkdir(parents=True)
    rng = np.random.default_rng(1)
    base = rng.integers(0, 255, (64, 96, 3), dtype=np.uint8)
    for i in range(24):
        img = np.roll(base, i, axis=1)
        if i == 15:
            img = 255 - img
        cv2.imwrite(str(folder / f"frame{i}.png"), img)
    out = scan(tmp_path / "src", tmp_path / "out", "--history", "2", "--image-fps", "8")
    dest = tmp_path / "dest"
    cli("export", out, "--top", "1", "--before", "0.5", "--after", "0.5", "--frames", "all",
        "--dest", dest)
    r = pd.read_parquet(dest / "manifest.parquet").iloc[0]
    name = Path(r["clip_path"]).name
    assert name.startswith("drive_1_u_rm_-rf_") and name.endswith(f"_f{r['peak_frame']:06d}.mp4")
    assert r["kind"] == "images" and r["fps"] == 8.0
    frames = decode(dest / r["clip_path"])
    assert len(frames) == r["clip_frames"] == len(r["frame_paths"])
    assert frames[0].shape == (64, 96, 3)
    k = r["peak_frame"] - r["clip_start_frame"]
    src = cv2.cvtColor(cv2.imread(str(folder / f"frame{r['peak_frame']}.png")), cv2.COLOR_BGR2RGB)
    png = cv2.cvtColor(cv2.imread(str(dest / r["frame_paths"][k])), cv2.COLOR_BGR2RGB)
    assert np.array_equal(png, src)  # PNG frames are lossless copies of the source


@pytest.mark.slow
def test_missing_or_changed_source_is_reported_not_fatal(tmp_path):
    src = tmp_path / "v"
    src.mkdir()
    make_video(src / "a.mp4")
    make_video(src / "b.mp4", jump=12)
    out = scan(src, tmp_path / "out", "--history", "2")
    (src / "a.mp4").unlink()
    with open(src / "b.mp4", "ab") as fh:
        fh.write(b"\0")
    res = cli("export", out, "--top", "2", "--min-gap", "100", "--dest", tmp_path / "d", ok=False)
    assert res.exit_code == 3
    assert "no longer exists" in res.output and "changed since it was scanned" in res.output
    assert len(pd.read_parquet(tmp_path / "d" / "manifest.parquet")) == 0


@pytest.mark.slow
def test_manifest_dataset_example(gen_out, tmp_path):
    out, _ = gen_out
    dest = tmp_path / "ds"
    cli("export", out, "--top", "2", "--min-gap", "0.5", "--dest", dest, "--weighting", "rank")
    spec = importlib.util.spec_from_file_location("manifest_dataset", REPO / "examples" / "manifest_dataset.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    ds = mod.ManifestClipDataset(dest, clip_len=3, size=(32, 16))
    video, target = ds[0]
    assert tuple(video.shape) == (3, 3, 16, 32) and float(video.max()) <= 1.0
    assert float(target["sample_weight"]) == pytest.approx(2 * 2 / 3)  # rank 1 of 2
    assert len(list(mod.weighted_sampler(ds, 5))) == 5


@pytest.mark.slow
def test_overlay_reruns_the_scan_segmenter(tmp_path, monkeypatch):
    monkeypatch.delenv("CORNERMINE_MODELS", raising=False)  # the packaged weights
    src = tmp_path / "v"
    src.mkdir()
    make_video(src / "a.mp4", n=12, size=(256, 128), jump=8)
    out = tmp_path / "out"
    cli("scan", src, "--out", out, "--seg-size", "512x256", "--size", "128x64", "--history", "2",
        "--quiet")
    dest = tmp_path / "d"
    cli("export", out, "--top", "1", "--before", "0.2", "--after", "0.2", "--overlay", "--dest", dest)
    r = pd.read_parquet(dest / "manifest.parquet").iloc[0]
    assert len(decode(dest / r["overlay_path"])) == r["clip_frames"]
    assert stored_meta(out).to_dict()["config"]["segmenter"] == "espnetv2"


def test_export_of_a_folder_never_scanned_is_a_bad_path(tmp_path):
    (tmp_path / "never").mkdir()
    res = cli("export", tmp_path / "never", "--top", "5", "--dest", tmp_path / "d", ok=False)
    lines = res.output.strip().splitlines()
    assert res.exit_code == 2 and len(lines) == 1  # exit 2: a bad path, as the exit-code table says
    assert "is not the output of a scan" in lines[0] and not (tmp_path / "d").exists()


@pytest.mark.slow
def test_export_of_an_empty_corpus_names_no_missing_errors_file(tmp_path):
    (tmp_path / "none").mkdir()
    scan(tmp_path / "none", tmp_path / "out")  # no video at all: nothing failed
    assert not (tmp_path / "out" / "errors.parquet").exists()
    res = cli("export", tmp_path / "out", "--top", "5", "--dest", tmp_path / "d")
    assert "holds no scored frame" in res.output and "none failed: the scan found no video" in res.output
    assert "errors.parquet" not in res.output and not (tmp_path / "d").exists()
