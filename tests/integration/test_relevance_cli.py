"""Soft / temporally consistent relevance and ignored pixels through the real ``scan`` CLI,
on a generated dashcam-like video (static hood band) and on the shipped real clips."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from cornermine.cli.main import app
from cornermine.corpus.read import read_corpus
from tests.conftest import CLIPS, write_video

runner = CliRunner()
NEW = ["eps_prime_soft", "eps_prime_consistent", "eps_prime_ignore", "eps_prime_auto_ignore",
       "eps_prime_combined", "ignore_frac"]
SMALL = ["--predictor", "flow", "--size", "128x64", "--patch", "32", "--history", "2", "--quiet"]


def hood_video(path, n=60, w=160, h=96, hood=24, seed=0):
    """A panning random texture (the scene moves) over a static dark band of ``hood`` rows
    with a static bright 'timestamp' inside it."""
    rng = np.random.default_rng(seed)
    base = cv2.GaussianBlur(rng.integers(0, 255, (h, w + 3 * n, 3), np.uint8), (5, 5), 0)
    frames = []
    for i in range(n):
        f = base[:, 3 * i:3 * i + w].copy()
        f[h - hood:] = 40
        f[h - hood + 8:h - hood + 14, 20:60] = 220
        frames.append(f)
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_video(path, frames)


def _meta(out):
    table = next((out / "scores").glob("*.parquet"))
    return json.loads(pq.read_schema(table).metadata[b"cornermine"])


@pytest.mark.slow
def test_ignore_mask_and_static_pixels_on_a_generated_hood(tmp_path):
    vid = hood_video(tmp_path / "v" / "hood.mp4")
    mask = np.zeros((96, 160), np.uint8)
    mask[72:] = 255  # the hood, as the user marks it (any size: resized to --size)
    cv2.imwrite(str(tmp_path / "hood.png"), mask)
    out = tmp_path / "out"
    res = runner.invoke(app, ["scan", str(vid.parent), "--out", str(out), "--segmenter", "none",
                              "--ignore-mask", str(tmp_path / "hood.png"), *SMALL])
    assert res.exit_code == 0, res.output
    d = read_corpus(out)
    s = d[d["eps_prime"].notna()]
    assert set(NEW) <= set(d.columns) and s[NEW].notna().all().all()
    # no segmenter: every pixel is relevant, so soft and consistent relevance are the paper's
    np.testing.assert_allclose(s["eps_prime_soft"], s["eps_prime"])
    np.testing.assert_allclose(s["eps_prime_consistent"], s["eps_prime"])
    assert (s["eps_prime_ignore"] < s["eps_prime"]).all()  # the flow warps the hood's edge
    assert (s["ignore_frac"] >= 0.25 - 1e-9).all()  # 16 of 64 rows at 128x64
    assert (s["eps_prime_auto_ignore"] <= s["eps_prime_ignore"] + 1e-9).all()
    meta = _meta(out)
    assert meta["config"]["model_fingerprints"]["ignore_mask"].startswith("sha256:")
    assert (s["eps_prime_combined"] < s["eps_prime_exposure"]).all()  # the PNG's region is out
    assert not meta["config"]["auto_mask"]
    # --auto-mask is another configuration (its hash differs): combined leaves out the estimate
    out2 = tmp_path / "out2"
    res = runner.invoke(app, ["scan", str(vid.parent), "--out", str(out2), "--segmenter", "none",
                              "--auto-mask", *SMALL])
    assert res.exit_code == 0, res.output
    assert _meta(out2)["config_hash"] != meta["config_hash"]
    d2 = read_corpus(out2)
    s2 = d2[d2["eps_prime"].notna()]
    np.testing.assert_allclose(s2["eps_prime_ignore"], s2["eps_prime"])  # no mask given
    none = s2["ignore_frac"] == 0
    np.testing.assert_allclose(s2["eps_prime_combined"][none], s2["eps_prime_exposure"][none])
    # the automatic estimate finds the hood by itself once the scene has moved ~32 frames
    early, late = s2[s2["frame"] < 30], s2[s2["frame"] >= 45]
    assert (early["ignore_frac"] == 0).all()
    assert late["ignore_frac"].between(0.15, 0.3).all()
    assert (late["eps_prime_auto_ignore"] < late["eps_prime"]).all()
    assert (late["eps_prime_combined"] < late["eps_prime_exposure"]).all()


@pytest.mark.parametrize("content", [None, b"not a png", "all"])
def test_a_bad_ignore_mask_is_one_line_exit_2(tmp_path, content):
    vid = hood_video(tmp_path / "v" / "hood.mp4", n=6)
    png = tmp_path / "m.png"
    if content == "all":
        cv2.imwrite(str(png), np.full((8, 8), 255, np.uint8))
    elif content is not None:
        png.write_bytes(content)
    res = runner.invoke(app, ["scan", str(vid), "--out", str(tmp_path / "o"), "--segmenter",
                              "none", "--ignore-mask", str(png), *SMALL])
    assert res.exit_code == 2 and "--ignore-mask" in res.output
    assert len(res.output.strip().splitlines()) == 1
    assert not (tmp_path / "o" / "scores").exists() or not list((tmp_path / "o" / "scores").glob("*.parquet"))


@pytest.mark.slow
def test_ignore_mask_from_the_config_file_is_relative_to_it(tmp_path):
    vid = hood_video(tmp_path / "v" / "hood.mp4", n=12)
    cv2.imwrite(str(tmp_path / "hood.png"), np.pad(np.full((4, 16), 255, np.uint8), ((12, 0), (0, 0))))
    (tmp_path / "cornermine.toml").write_text('[scan]\nignore_mask = "hood.png"\n')
    out = tmp_path / "out"
    res = runner.invoke(app, ["scan", str(vid), "--out", str(out), "--segmenter", "none",
                              "--config", str(tmp_path / "cornermine.toml"), *SMALL])
    assert res.exit_code == 0, res.output
    d = read_corpus(out)
    assert (d["ignore_frac"].dropna() >= 0.25 - 1e-9).all()


@pytest.mark.slow
@pytest.mark.parametrize("seg_every", [1, 2])
def test_soft_and_consistent_relevance_on_a_real_clip(tmp_path, monkeypatch, seg_every):
    monkeypatch.delenv("CORNERMINE_MODELS", raising=False)  # the packaged weights
    out = tmp_path / "out"
    res = runner.invoke(app, ["scan", str(CLIPS / "vd_test_video.mp4"), "--out", str(out),
                              "--size", "256x128", "--seg-size", "256x128", "--runtime", "torch",
                              "--seg-every", str(seg_every), "--quiet"])
    assert res.exit_code == 0, res.output
    d = read_corpus(out)
    s = d[d["eps_prime"].notna()]
    assert len(s) == 30 and s[NEW].notna().all().all()
    # the consistent mask is a subset of the hard mask, so its eps' is never larger
    assert (s["eps_prime_consistent"] <= s["eps_prime"] + 1e-6).all()
    # flicker is common (with --seg-every 2 only on keyframes: a carried map is consistent)
    assert (s["eps_prime_consistent"] < s["eps_prime"]).mean() > (0.5 if seg_every == 1 else 0.3)
    # soft relevance weighs the same errors differently, but tracks the hard mask
    assert not np.allclose(s["eps_prime_soft"], s["eps_prime"])
    assert np.corrcoef(s["eps_prime_soft"], s["eps_prime"])[0, 1] > 0.8
    assert ((s["eps_prime_combined"] >= 0) & (s["ignore_frac"] < 0.5)).all()


def test_segment_overlays_show_the_ignored_region(tmp_path, monkeypatch):
    monkeypatch.delenv("CORNERMINE_MODELS", raising=False)  # the packaged weights
    vid = hood_video(tmp_path / "v" / "hood.mp4", n=50)
    top = np.zeros((96, 160), np.uint8)
    top[:12] = 255  # the user ignores the top eighth; the estimate finds the hood
    cv2.imwrite(str(tmp_path / "top.png"), top)
    res = runner.invoke(app, ["segment", str(vid), "--dest", str(tmp_path / "seg"), "--frames",
                              "2,45", "--seg-size", "256x128", "--size", "128x64",
                              "--ignore-mask", str(tmp_path / "top.png"), "--auto-mask",
                              "--quiet"])
    assert res.exit_code == 0, res.output
    plain = runner.invoke(app, ["segment", str(vid), "--dest", str(tmp_path / "plain"),
                                "--frames", "45", "--seg-size", "256x128", "--quiet"])
    assert plain.exit_code == 0, plain.output
    early = cv2.imread(str(tmp_path / "seg" / "hood_f000002.png"))
    late = cv2.imread(str(tmp_path / "seg" / "hood_f000045.png"))
    ref = cv2.imread(str(tmp_path / "plain" / "hood_f000045.png")).astype(int)
    magenta = (early[..., 0] > 200) & (early[..., 1] < 60) & (early[..., 2] > 200)
    assert magenta[:16].any() and not magenta[40:].any()  # frame 2: the user's mask only
    assert late[80:, 80:].mean() < 0.6 * ref[80:, 80:].mean()  # frame 45: the hood is darkened
    assert np.abs(late[30:60].astype(int) - ref[30:60]).mean() < 1  # the scene is not
