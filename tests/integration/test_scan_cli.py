"""The real ``cornermine scan`` / ``normalize`` CLI on real and generated videos."""

import json
import shutil
import subprocess
import sys

import cv2
import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from cornermine.cli.main import app
from cornermine.corpus.read import read_corpus, stored_meta
from cornermine.score import row_weights
from cornermine.version import __version__
from tests.conftest import CLIPS, private_copy, sudden_object_frames, textured_background

runner = CliRunner()


def scan(*args):
    result = runner.invoke(app, ["scan", *map(str, args)])
    return result


@pytest.fixture(scope="module")
def shared_scan(tmp_path_factory):
    out = tmp_path_factory.mktemp("shared_scan")
    res = scan(CLIPS, "--out", out, "--segmenter", "none")
    assert res.exit_code == 0, res.output
    return out, res.output


def test_version():
    assert runner.invoke(app, ["--version"]).output.strip() == f"cornermine {__version__}"
    proc = subprocess.run([sys.executable, "-m", "cornermine", "--version"],
                          capture_output=True, text=True, check=True)
    assert proc.stdout.strip() == f"cornermine {__version__}"


@pytest.mark.slow
def test_scan_shipped_clips_writes_tables_and_corpus(shared_scan):
    out, output = shared_scan
    tables = sorted((out / "scores").glob("*.parquet"))
    assert len(tables) == 2
    corpus = read_corpus(out)
    assert corpus["eps"].min() == 0.0 and corpus["eps"].max() == 1.0
    for _vid, g in corpus.groupby("video_id"):
        assert g["frame"].tolist() == list(range(len(g)))  # complete, 0-based
        assert g["eps_prime"].iloc[:8].isna().all() and g["eps_prime"].iloc[8:].notna().all()
        assert g["time_s"].iloc[25] == pytest.approx(1.0)  # both clips are 25 fps
    assert set(corpus.groupby("video_id").size()) == {221, 38}
    meta = json.loads(pq.read_schema(tables[0]).metadata[b"cornermine"])
    assert meta["config"]["segmenter"] == "none"
    assert meta["source"]["fps"] == 25.0 and meta["patch_grid"] == [8, 16]
    fingerprints = dict(meta["config"]["model_fingerprints"])
    assert fingerprints.pop("detector").startswith("yolox_nano.coco-")  # the default detector
    assert fingerprints == {"predictor": "flow-dis-medium-v1", "segmenter": "none"}
    assert meta["cornermine_version"] == __version__
    grid = np.stack(corpus.dropna(subset=["eps"])["patch_eps"].to_numpy())
    assert grid.shape[1] == 8 * 16 and grid.min() == 0.0 and grid.max() == pytest.approx(1.0)
    assert "259 frames" in output


@pytest.mark.slow
def test_scan_summary_prints_the_range_it_names_and_the_exports_top_events(shared_scan):
    out, output = shared_scan
    corpus = read_corpus(out)
    meta = stored_meta(out).to_dict()
    # robust: the range is that of eps_prime_splat standardised per video, and it says so
    assert meta["normalize"] == "robust" and meta["eps_source"] == "eps_prime_splat"
    line = next(ln for ln in output.splitlines() if ln.startswith("corpus:"))
    label = "eps_prime_splat standardised by its video's median/MAD range ["
    assert label in line and "eps' range" not in line
    lo, hi = (float(x) for x in line.split(label)[1].split("]")[0].split(", "))
    assert lo == pytest.approx(meta["eps_prime_min"], rel=1e-3) and lo < 0  # standardised: can be < 0
    assert hi == pytest.approx(meta["eps_prime_max"], rel=1e-3)
    raw = corpus["eps_prime_splat"].dropna()
    assert raw.min() >= 0 and lo < raw.min()  # not the raw column's range
    # the listed peaks are the events `export --top 5` selects, in its order and column
    head = output.splitlines().index(next(ln for ln in output.splitlines() if ln.startswith("top events")))
    assert output.splitlines()[head].startswith("top events by eps_ego")
    listed = [int(ln.split()[2]) for ln in output.splitlines()[head + 2:head + 7]]
    res = runner.invoke(app, ["export", str(out), "--top", "5", "--dest", str(out.parent / "x"),
                              "--dry-run", "--json"])
    assert res.exit_code == 0, res.output
    rows = json.loads(res.stdout)["rows"]
    # (the two clips hold 4 events under the default ranking; export says so too)
    assert listed == [r["peak_frame"] for r in rows] and 4 <= len(listed) <= 5


@pytest.mark.slow
def test_rescan_skips_and_normalize_rebuilds_identically(shared_scan, tmp_path):
    out = private_copy(shared_scan[0], tmp_path / "out")  # rescanned and its corpus rebuilt
    before = read_corpus(out)
    res = scan(CLIPS, "--out", out, "--segmenter", "none")
    assert res.exit_code == 0 and "skipped 2 unchanged" in res.output
    shutil.rmtree(out / "corpus.parquet")
    res = runner.invoke(app, ["normalize", str(out)])
    assert res.exit_code == 0, res.output
    after = read_corpus(out)
    pd.testing.assert_frame_equal(before, after)


def _independent_eps_prime(path, size=(128, 64)):
    """eq. 6 for x_hat_t = x_{t-1}, no blur, all pixels relevant, from scratch."""
    cap = cv2.VideoCapture(str(path))
    grey = []
    while True:
        ok, bgr = cap.read()
        if not ok:
            break
        rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        small = cv2.resize(rgb, size, interpolation=cv2.INTER_AREA)
        grey.append(cv2.cvtColor(small, cv2.COLOR_RGB2GRAY).astype(np.float64))
    grey = np.stack(grey)
    h = grey.shape[1]
    w = 1 - (h - 1 - np.arange(h)) / (h - 1)  # 1 - h_i/(H-1), h_i from the bottom
    err = grey[1:] - grey[:-1]
    return ((err**2) * w[None, :, None]).sum(axis=(1, 2))


@pytest.mark.slow
def test_last_predictor_without_blur_matches_formula(tmp_path):
    clip = CLIPS / "vd_test_video.mp4"
    res = scan(clip, "--out", tmp_path, "--predictor", "last", "--blur", "0",
               "--segmenter", "none", "--size", "128x64", "--history", "1")
    assert res.exit_code == 0, res.output
    got = read_corpus(tmp_path)["eps_prime"].to_numpy()
    want = _independent_eps_prime(clip)
    assert np.isnan(got[0])
    np.testing.assert_allclose(got[1:], want, rtol=1e-9)
    assert row_weights(64)[-1] == 1.0


@pytest.mark.slow
def test_sudden_object_near_bottom_scores_higher_than_calm(video_from_frames, tmp_path):
    video = video_from_frames("drive/sudden.mp4", sudden_object_frames(n=28, appear_at=18, row=0.8))
    res = scan(video.parent, "--out", tmp_path / "out", "--segmenter", "none", "--size", "256x128")
    assert res.exit_code == 0, res.output
    df = read_corpus(tmp_path / "out").set_index("frame")
    calm = df.loc[8:17, "eps"]
    assert df.loc[18, "eps"] == 1.0
    assert df.loc[18, "eps"] > 10 * calm.max()


def _flat_scene_with_box(row):
    frames = []
    for t in range(14):
        f = np.full((128, 256, 3), 100, np.uint8)
        if t >= 10:  # the same box, differing only in its height in the frame
            cy = int(row * 128)
            f[cy - 8:cy + 8, 112:144] = 250
        frames.append(f)
    return frames


@pytest.mark.slow
def test_same_change_scores_higher_near_bottom_than_top(video_from_frames, tmp_path):
    video_from_frames("drive/bottom.mp4", _flat_scene_with_box(0.85))
    video_from_frames("drive/top.mp4", _flat_scene_with_box(0.15))
    res = scan(tmp_path / "drive", "--out", tmp_path / "out", "--segmenter", "none",
               "--predictor", "last", "--size", "256x128")
    assert res.exit_code == 0, res.output
    df = read_corpus(tmp_path / "out")
    at = df[df["frame"] == 10].copy()
    at.index = at["path"].str.extract(r"(\w+)\.mp4$")[0]
    assert at.loc["bottom", "eps_prime"] > 3 * at.loc["top", "eps_prime"]
    assert at.loc["bottom", "mse"] == pytest.approx(at.loc["top", "mse"], rel=0.05)


@pytest.mark.slow
def test_image_sequence_folder(tmp_path):
    seq = tmp_path / "cityscapes_demo" / "stuttgart_00"
    seq.mkdir(parents=True)
    for i, f in enumerate(sudden_object_frames(n=12, h=64, w=128, appear_at=9)):
        cv2.imwrite(str(seq / f"stuttgart_00_{i:06d}_leftImg8bit.png"), f)
    res = scan(tmp_path / "cityscapes_demo", "--out", tmp_path / "out", "--segmenter", "none",
               "--image-fps", "17", "--size", "128x64", "--history", "2")
    assert res.exit_code == 0, res.output
    df = read_corpus(tmp_path / "out")
    assert len(df) == 12 and df["time_s"].iloc[-1] == pytest.approx(11 / 17)
    assert df["eps"].idxmax() == 9


@pytest.mark.slow
def test_new_video_is_scanned_alone_and_corpus_renormalised(video_from_frames, tmp_path):
    video_from_frames("a/calm.mp4", [textured_background(64, 128, 1)] * 12)
    out = tmp_path / "out"
    assert scan(tmp_path / "a", "--out", out, "--segmenter", "none", "--size", "128x64").exit_code == 0
    video_from_frames("a/sudden.mp4", sudden_object_frames(n=12, h=64, w=128, appear_at=10))
    res = scan(tmp_path / "a", "--out", out, "--segmenter", "none", "--size", "128x64")
    assert res.exit_code == 0 and "scanned 1 video(s), skipped 1 unchanged" in res.output
    df = read_corpus(out)
    assert df["video_id"].nunique() == 2 and df["eps"].max() == 1.0


@pytest.mark.slow
def test_mixed_configurations_are_refused(video_from_frames, tmp_path):
    video_from_frames("a/one.mp4", [textured_background(64, 128, s) for s in range(10)])
    video_from_frames("b/two.mp4", [textured_background(64, 128, s) for s in range(10, 20)])
    out = tmp_path / "out"
    assert scan(tmp_path / "a", "--out", out, "--segmenter", "none", "--size", "128x64").exit_code == 0
    res = scan(tmp_path / "b", "--out", out, "--segmenter", "none", "--size", "128x64", "--blur", "0")
    assert res.exit_code != 0
    assert "another configuration (differs in blur)" in res.output


@pytest.mark.parametrize("flag,value,needle", [
    ("--size", "big", "WIDTHxHEIGHT"),
    ("--batch", "0", "--batch"),
    ("--history", "0", "--history"),
    ("--patch", "999", "--patch"),
    ("--predictor", "magic", "--predictor"),
    ("--relevant", "dragon", "dragon"),
])
def test_bad_flags_give_one_line_errors(tmp_path, flag, value, needle):
    res = scan(tmp_path, "--out", tmp_path / "out", "--segmenter", "none", flag, value)
    assert res.exit_code == 2
    lines = [ln for ln in res.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and needle in lines[0]


@pytest.mark.slow
def test_changing_smooth_needs_no_rescan(video_from_frames, tmp_path):
    video_from_frames("a/sudden.mp4", sudden_object_frames(n=20, h=64, w=128, appear_at=12))
    out = tmp_path / "out"
    common = ("--out", out, "--segmenter", "none", "--size", "128x64")
    assert scan(tmp_path / "a", *common).exit_code == 0
    res = scan(tmp_path / "a", *common, "--smooth", "0.2")
    assert res.exit_code == 0 and "skipped 1 unchanged" in res.output
    df = read_corpus(out)
    assert df["eps_smooth"].max() == 1.0
    # 0.2 s at 25 fps = 5 frames, causal: the first scored frame is its own mean
    first = df["eps_prime"].first_valid_index()
    assert df.loc[first, "eps_smooth"] == pytest.approx(df.loc[first, "eps"])
    res = runner.invoke(app, ["normalize", str(out), "--smooth", "0"])
    assert res.exit_code == 0, res.output
    assert "eps_smooth" not in read_corpus(out).columns
    # scan's --smooth means what normalize's does: a scan without it keeps the corpus' setting
    # (here: off), one with 0.2 sets it, and 0 turns it off again
    assert scan(tmp_path / "a", *common).exit_code == 0
    assert "eps_smooth" not in read_corpus(out).columns
    assert scan(tmp_path / "a", *common, "--smooth", "0.2").exit_code == 0
    assert scan(tmp_path / "a", *common).exit_code == 0
    assert "eps_smooth" in read_corpus(out).columns
    assert scan(tmp_path / "a", *common, "--smooth", "0").exit_code == 0
    assert "eps_smooth" not in read_corpus(out).columns


@pytest.mark.slow
def test_no_relevant_pixel_means_eps_prime_zero(video_from_frames, tmp_path):
    """A user model that calls every pixel road: the error is real, eps' is 0."""
    import torch

    class AllRoad(torch.nn.Module):
        def forward(self, x: torch.Tensor) -> torch.Tensor:
            logits = torch.zeros(x.shape[0], 19, x.shape[2], x.shape[3])
            logits[:, 0] = 1.0
            return logits

    model = tmp_path / "all_road.pt"
    torch.jit.script(AllRoad()).save(str(model))
    video = video_from_frames("a/sudden.mp4", sudden_object_frames(n=14, h=64, w=128, appear_at=10))
    res = scan(video, "--out", tmp_path / "out", "--segmenter", f"torchscript:{model}",
               "--seg-size", "128x64", "--size", "128x64")
    assert res.exit_code == 0, res.output
    df = read_corpus(tmp_path / "out").dropna(subset=["eps_prime"])
    assert (df["rel_frac"] == 0).all() and (df["eps_prime"] == 0).all()
    assert df["mse"].max() > 100  # the box's appearance is still a prediction error
    assert (df["eps"] == 0).all()  # max == min: nothing stands out


@pytest.mark.slow
def test_broken_files_leave_one_log_line_each_and_no_decoder_noise(tmp_path):
    src = tmp_path / "in"
    src.mkdir()
    (src / "broken.mp4").write_text("not a video")
    (src / "cut.mp4").write_bytes((CLIPS / "solidWhiteRight.mp4").read_bytes()[:300_000])
    proc = subprocess.run([sys.executable, "-m", "cornermine", "scan", str(src), "--out",
                           str(tmp_path / "out"), "--segmenter", "none", "--quiet"],
                          capture_output=True, text=True)
    assert proc.returncode == 3, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    # --quiet leaves errors only: one line per failed video, nothing else.
    assert len(lines) == 2 and all(ln.startswith("cornermine: ERROR: video failed") for ln in lines)


@pytest.mark.slow
def test_renormalising_reads_only_new_tables(video_from_frames, tmp_path, monkeypatch):
    import importlib

    norm = importlib.import_module("cornermine.corpus.build")  # the package exports a function of that name
    facts = importlib.import_module("cornermine.corpus.inventory")  # where the extremes are read
    for i in range(2):
        video_from_frames(f"a/v{i}.mp4", sudden_object_frames(n=12, h=64, w=128, appear_at=6 + i))
    out = tmp_path / "out"
    common = ("--out", out, "--segmenter", "none", "--size", "128x64")
    assert scan(tmp_path / "a", *common).exit_code == 0
    reference = read_corpus(out)
    calls = []
    real = facts.table_extremes
    monkeypatch.setattr(facts, "table_extremes", lambda p, *a: calls.append(p.name) or real(p, *a))
    video_from_frames("a/v2.mp4", sudden_object_frames(n=12, h=64, w=128, appear_at=9))
    assert scan(tmp_path / "a", *common).exit_code == 0
    assert len(calls) == 1  # only the new video's table was read for the extremes
    shutil.rmtree(out / "corpus.parquet")  # a cold rebuild agrees with the cached one
    cached = norm.build_corpus(out, force=True)
    cold = read_corpus(out)
    assert len(calls) == 4 and cached.n_videos == 3
    pd.testing.assert_frame_equal(cold[cold["path"].isin(reference["path"])].reset_index(drop=True)
                                  .drop(columns=["eps", "patch_eps", "eps_smooth"]),
                                  reference.drop(columns=["eps", "patch_eps", "eps_smooth"]))
