"""The flow-residual predictor end to end on generated videos: train -> scan ->
eval-predictor (with and without --leave-one-out), resume, and a case that flow
cannot predict but the residual learns. Tiny sizes (128x64, n = 2, ``tiny``)."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import torch

from cornermine.predict import predae
from cornermine.store.tables import read_meta
from cornermine.training.run import TrainConfig, train

from .ops_common import invoke
from .test_train_cli import videos  # noqa: F401  (two panning 128x64 clips, 40 and 30 frames)

SIZE = ["--size", "128x64", "--history", "2"]

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def model(videos, tmp_path_factory):
    path = tmp_path_factory.mktemp("flowres") / "f.pt"
    res = invoke(["train", videos, "--model", path, "--arch", "flowres", "--preset", "tiny",
                  "--epochs", "1", "--device", "cpu", *SIZE])
    assert res.exit_code == 0 and "flowres preset tiny: generator" in res.output, res.output
    return path


def _tiny(**kw) -> TrainConfig:
    base = dict(size=(128, 64), history=2, preset="tiny", arch="flowres", batch=4,
                val_fraction=0.25, shuffle_buffer=8, device="cpu")
    return TrainConfig(**{**base, **kw})


@pytest.mark.slow
def test_train_scan_and_eval_predictor(videos, model, tmp_path):
    blob = torch.load(model, weights_only=True)
    assert blob["format"] == "cornermine.flowres/1" and blob["preprocess"]["size"] == [128, 64]
    assert "val_mse_flow" in blob["train"]["history"][0]
    out = tmp_path / "out"
    res = invoke(["scan", videos, "--out", out, "--predictor", f"flowres:{model}",
                  "--segmenter", "none", "--patch", "8", "--quiet", *SIZE])
    assert res.exit_code == 0, res.output
    table = sorted((out / "scores").glob("*.parquet"))[0]
    fp = read_meta(table)["config"]["model_fingerprints"]["predictor"]
    assert fp == "flowres-" + predae.file_sha256(model)[:16]
    res = invoke(["eval-predictor", videos, "--predictor", f"flowres:{model}", *SIZE, "--json"])
    assert res.exit_code == 0, res.output
    report = json.loads(res.stdout)
    assert set(report["predictors"]) == {"flowres", "last", "flow"}
    video = report["videos"][0]
    frames = {n: p["videos"][video]["frames"] for n, p in report["predictors"].items()}
    assert len(set(frames.values())) == 1, frames  # every predictor scores the same frames


def test_leave_one_out_reports_flowres_next_to_the_ae(videos, tmp_path):
    res = invoke(["eval-predictor", videos, "--leave-one-out", "--arch", "ae,flowres",
                  "--preset", "tiny", "--epochs", "1", *SIZE, "--work-dir", tmp_path, "--json"])
    assert res.exit_code == 0, res.output
    assert set(json.loads(res.stdout)["predictors"]) == {"last", "flow", "ae", "flowres"}
    assert sorted(p.name for p in tmp_path.glob("loo_*.pt")) == [
        "loo_ae_0.pt", "loo_ae_1.pt", "loo_flowres_0.pt", "loo_flowres_1.pt"]


def test_resume_continues_exactly_like_an_unbroken_run(videos, tmp_path):
    weights = {}
    for name, plan in (("whole", [2]), ("split", [1, 2])):  # epochs per call
        for k, epochs in enumerate(plan):
            train([videos], tmp_path / name, _tiny(epochs=epochs, max_steps=2, seed=5),
                  resume=k > 0)
        weights[name] = torch.load(tmp_path / name, weights_only=True)["generator"]
    for key, t in weights["whole"].items():
        torch.testing.assert_close(weights["split"][key], t, rtol=1e-5, atol=1e-6)


def brightening_video(path, frames: int = 30, seed: int = 0):
    """A texture panning 2 px per frame that also brightens by 4 grey levels per frame:
    the warp cannot predict the brightening, a residual can."""
    rng = np.random.default_rng(seed)
    w, h = 128, 64
    base = cv2.GaussianBlur(rng.integers(40, 140, (h, w + 2 * frames), dtype=np.uint8), (9, 9), 0)
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 10, (w, h))
    for i in range(frames):
        grey = np.clip(base[:, 2 * i:2 * i + w].astype(np.int32) + 4 * i, 0, 255).astype(np.uint8)
        vw.write(cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR))
    vw.release()
    return path


def test_the_residual_learns_what_the_flow_cannot(tmp_path):
    video = brightening_video(tmp_path / "bright.mp4")
    res = train([video], tmp_path / "f.pt", _tiny(epochs=4, lr=3e-3, val_fraction=0.2))
    first, last = res.history[0], res.history[-1]
    assert first["val_mse_flow"] > 10  # the flow misses the 4-level step (16 per pixel)
    assert last["val_mse"] < 0.6 * last["val_mse_flow"], res.history
