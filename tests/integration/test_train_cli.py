"""Training, evaluating and scanning with the learned predictor, on generated videos.

Tiny sizes throughout (64x32 analysis frames, n = 2, the ``tiny`` preset) so
that the whole file runs in well under a minute on two cores.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from cornermine.cli.main import app
from cornermine.config import ScanConfig
from cornermine.errors import EXIT_MODEL
from cornermine.predict import predae
from cornermine.store.tables import read_meta
from cornermine.training.run import TrainConfig, train

from ..conftest import CLIPS, write_video

SIZE = ["--size", "64x32", "--history", "2"]


def make_video(path: Path, frames: int = 40, seed: int = 0, size=(128, 64), fps: int = 10) -> Path:
    """A smooth random texture panning 2 px per frame with a square crossing it (mp4v)."""
    rng = np.random.default_rng(seed)
    w, h = size
    base = cv2.GaussianBlur(rng.integers(0, 255, (h, w + 2 * frames), dtype=np.uint8), (9, 9), 0)

    def frame(i: int) -> np.ndarray:
        grey = base[:, 2 * i:2 * i + w].copy()
        x = (3 * i) % (w - 16)
        grey[20:36, x:x + 16] = 230
        return grey

    return write_video(path, (frame(i) for i in range(frames)), fps)


# Small tensors: one thread avoids oversubscription stalls on a busy machine.
pytestmark = pytest.mark.usefixtures("one_torch_thread")


def invoke(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def videos(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("videos")
    make_video(root / "a.mp4", seed=0)
    make_video(root / "b.mp4", frames=30, seed=1)
    return root


@pytest.fixture(scope="module")
def model(videos, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("model") / "m.pt"
    res = invoke("train", videos, "--model", out, "--preset", "tiny", "--epochs", "1", *SIZE,
                 "--quiet")
    assert res.exit_code == 0, res.output
    return out


def _tiny(**kw) -> TrainConfig:
    base = dict(size=(64, 32), history=2, preset="tiny", schedule="fast", batch=4,
                val_fraction=0.2, shuffle_buffer=16, device="cpu")
    return TrainConfig(**{**base, **kw})


def test_training_lowers_the_loss_and_the_checkpoint_reloads_identically(videos, tmp_path):
    out = tmp_path / "m.pt"
    res = train([videos], out, _tiny(epochs=3, lr=3e-3))
    mse = [h["train_mse"] for h in res.history]
    val = [h["val_mse"] for h in res.history]
    assert len(mse) == 3 and mse[-1] < 0.85 * mse[0], mse
    assert val[-1] < val[0] and val[-1] < res.history[-1]["val_mse_last"], res.history
    cfg = ScanConfig(size=(64, 32), history=2, device="cpu", patch=8)
    windows = np.random.default_rng(0).integers(0, 256, (3, 2, 32, 64), dtype=np.uint8)
    first = predae.load_predictor(out, cfg).predict(windows)
    again = predae.load_predictor(out, cfg).predict(windows)
    np.testing.assert_array_equal(first, again)
    blob = torch.load(out, weights_only=True)
    assert blob["preprocess"]["size"] == [64, 32] and blob["preprocess"]["history"] == 2
    assert blob["preprocess"]["greyscale"] is True and blob["arch"]["preset"] == "tiny"
    assert blob["train"]["epoch"] == 3


def test_resume_continues_exactly_like_an_unbroken_run(videos, tmp_path):
    whole, split = tmp_path / "whole.pt", tmp_path / "split.pt"
    args = [videos, "--preset", "tiny", *SIZE, "--batch-size", "4", "--seed", "3", "--quiet",
            "--device", "cpu"]
    assert invoke("train", "--model", whole, "--epochs", "2", *args).exit_code == 0
    assert invoke("train", "--model", split, "--epochs", "1", *args).exit_code == 0
    res = invoke("train", "--model", split, "--epochs", "2", "--resume", *args)
    assert res.exit_code == 0, res.output
    a, b = torch.load(whole, weights_only=True), torch.load(split, weights_only=True)
    assert b["train"]["epoch"] == 2 and len(b["train"]["history"]) == 2
    for key, t in a["generator"].items():
        torch.testing.assert_close(b["generator"][key], t, rtol=1e-5, atol=1e-6)


def test_resume_with_other_settings_is_refused(videos, model, tmp_path):
    copy = tmp_path / "m.pt"
    copy.write_bytes(model.read_bytes())
    res = invoke("train", videos, "--model", copy, "--preset", "small", "--epochs", "2",
                 *SIZE, "--resume", "--quiet")
    assert res.exit_code != 0 and "other settings" in res.output


def test_eval_predictor_json_has_every_metric_for_ae_and_the_baselines(videos, model):
    res = invoke("eval-predictor", videos, "--predictor", f"ae:{model}", *SIZE, "--json")
    assert res.exit_code == 0, res.output
    report = json.loads(res.stdout)
    assert set(report["predictors"]) == {"ae", "last", "flow"}
    for name, p in report["predictors"].items():
        assert {"mse", "psnr", "ssim"} <= set(p), name
        assert p["mse"] >= 0 and -1 <= p["ssim"] <= 1 and set(p["videos"]) == set(report["videos"])
    assert report["predictors"]["ae"]["fingerprint"].startswith("ae-")


def test_leave_one_out_trains_one_model_per_video(videos, tmp_path):
    res = invoke("eval-predictor", videos, "--leave-one-out", "--preset", "tiny", "--epochs", "1",
                 *SIZE, "--work-dir", tmp_path)
    assert res.exit_code == 0, res.output
    assert "mean (leave-one-out)" in res.stdout and "ae" in res.stdout
    assert "prednet" in res.stdout and "flowres" in res.stdout  # --arch ae,prednet,flowres
    assert sorted(p.name for p in tmp_path.glob("loo_*.pt")) == [
        "loo_ae_0.pt", "loo_ae_1.pt", "loo_flowres_0.pt", "loo_flowres_1.pt",
        "loo_prednet_0.pt", "loo_prednet_1.pt"]


@pytest.mark.slow
def test_a_scan_uses_the_model_and_refuses_other_settings(videos, model, tmp_path):
    out = tmp_path / "out"
    scan = ["scan", videos, "--out", out, "--predictor", f"ae:{model}", "--segmenter", "none",
            "--patch", "8", "--quiet"]
    res = invoke(*scan, *SIZE)
    assert res.exit_code == 0, res.output
    tables = sorted((out / "scores").glob("*.parquet"))
    assert len(tables) == 2
    fp = read_meta(tables[0])["config"]["model_fingerprints"]["predictor"]
    assert fp == "ae-" + predae.file_sha256(model)[:16]
    res = invoke(*scan, "--size", "64x32", "--history", "3")
    assert res.exit_code == EXIT_MODEL
    assert "--history" in res.output and "\n" not in res.output.strip()


def test_no_videos_is_a_usage_error(tmp_path):
    res = invoke("train", tmp_path, "--model", tmp_path / "m.pt", "--preset", "tiny", *SIZE)
    assert res.exit_code == 2 and "no videos" in res.output


def test_a_model_trains_on_the_shipped_dashcam_clips(tmp_path):
    res = train([CLIPS], tmp_path / "m.pt", _tiny(epochs=1, max_steps=3))
    assert res.history[0]["steps"] == 3 and res.history[0]["val_frames"] > 0
