"""PredNet end to end on generated videos: train, resume, scan, chunk-size invariance,
kill -9 and resume, eval-predictor. Tiny sizes (64x32, n = 2, the ``tiny`` preset)."""

from __future__ import annotations

import json
import subprocess
import sys

import pyarrow.parquet as pq
import pytest
import torch

from cornermine.errors import EXIT_MODEL
from cornermine.training.run import TrainConfig, train

from .ops_common import (
    REPO,
    assert_same_tables,
    cli_env,
    invoke,
    make_video,
    popen_scan,
)
from .test_ops_crash import _kill_when, _parts
from .test_train_cli import make_video as make_panning_video

SIZE = ["--size", "64x32", "--history", "2"]

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def videos(tmp_path_factory):
    root = tmp_path_factory.mktemp("videos")
    make_panning_video(root / "a.mp4", seed=0)
    make_panning_video(root / "b.mp4", frames=30, seed=1)
    return root


@pytest.fixture(scope="module")
def model(videos, tmp_path_factory):
    out = tmp_path_factory.mktemp("prednet") / "p.pt"
    res = invoke(["train", videos, "--arch", "prednet", "--model", out, "--preset", "tiny",
                  "--epochs", "1", *SIZE, "--device", "cpu"])
    assert res.exit_code == 0, res.output
    assert "prednet preset tiny: 11,498 parameters" in res.output
    return out


def _tiny(**kw) -> TrainConfig:
    base = dict(size=(64, 32), history=2, preset="tiny", arch="prednet", batch=4,
                val_fraction=0.2, shuffle_buffer=16, device="cpu")
    return TrainConfig(**{**base, **kw})


def test_a_tiny_prednet_trains_with_a_decreasing_loss(videos, tmp_path):
    res = train([videos], tmp_path / "p.pt", _tiny(epochs=3, lr=3e-3))
    loss = [h["train_loss"] for h in res.history]
    val = [h["val_mse"] for h in res.history]
    assert loss[0] > loss[1] > loss[2], loss
    assert val[-1] < val[0], val
    blob = torch.load(tmp_path / "p.pt", weights_only=True)
    assert blob["arch"]["preset"] == "tiny" and blob["preprocess"]["size"] == [64, 32]
    assert blob["train"]["config"]["arch"] == "prednet"


def test_resume_continues_exactly_like_an_unbroken_run(videos, tmp_path):
    whole, split = tmp_path / "whole.pt", tmp_path / "split.pt"
    train([videos], whole, _tiny(epochs=2, max_steps=3, seed=4))
    train([videos], split, _tiny(epochs=1, max_steps=3, seed=4))
    train([videos], split, _tiny(epochs=2, max_steps=3, seed=4), resume=True)
    a, b = torch.load(whole, weights_only=True), torch.load(split, weights_only=True)
    assert b["train"]["epoch"] == 2
    for key, t in a["model"].items():
        torch.testing.assert_close(b["model"][key], t, rtol=1e-5, atol=1e-6)


def _scan(videos, out, model, *extra):
    return invoke(["scan", videos, "--out", out, "--predictor", f"prednet:{model}",
                   "--segmenter", "none", "--patch", "8", "--quiet", *SIZE, *extra])


@pytest.mark.slow
def test_scan_eps_prime_does_not_depend_on_the_batch(videos, model, tmp_path):
    for batch in (4, 16):
        res = _scan(videos, tmp_path / f"b{batch}", model, "--batch", batch)
        assert res.exit_code == 0, res.output
    assert_same_tables(tmp_path / "b4", tmp_path / "b16")
    table = pq.read_table(next((tmp_path / "b4" / "scores").glob("*.parquet")))
    eps = table["eps_prime"].to_pylist()
    assert eps[:2] == [None, None] and all(e is not None for e in eps[2:])
    res = _scan(videos, tmp_path / "other", model, "--history", "3")
    assert res.exit_code == EXIT_MODEL and "--history" in res.output


@pytest.mark.slow
def test_kill_9_then_resume_replays_the_history_and_gives_identical_tables(model, tmp_path):
    vids = tmp_path / "vids"
    for k in range(2):
        make_video(vids / f"drive{k}.mp4", 60, seed=k)
    args = ["--segmenter", "none", "--predictor", f"prednet:{model}", *SIZE, "--patch", "8",
            "--checkpoint-frames", "8", "--batch", "4", "--quiet"]
    ref, out = tmp_path / "ref", tmp_path / "out"
    env = cli_env(OMP_NUM_THREADS=1)  # tiny convolutions stall on two threads of a busy machine
    done = subprocess.run([sys.executable, "-m", "cornermine", "scan", str(vids), "--out",
                           str(ref), *args], cwd=REPO, env=env, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    proc = popen_scan([vids, "--out", out, *args], env=env)
    # 3 parts of one video committed: the rerun must replay its 24 frames through PredNet
    assert _kill_when(proc, lambda: len(_parts(out)) >= 3), "the scan ended before the kill"
    final = subprocess.run([sys.executable, "-m", "cornermine", "-v", "scan", str(vids),
                            "--out", str(out), *args], cwd=REPO, env=env,
                           capture_output=True, text=True, timeout=300)
    assert final.returncode == 0, final.stderr
    assert "resuming" in final.stderr
    assert_same_tables(ref, out)


def test_eval_predictor_reports_prednet_next_to_the_baselines(videos, model):
    res = invoke(["eval-predictor", videos, "--predictor", f"prednet:{model}", *SIZE, "--json"])
    assert res.exit_code == 0, res.output
    report = json.loads(res.stdout)
    assert set(report["predictors"]) == {"prednet", "last", "flow"}
    p = report["predictors"]["prednet"]
    assert p["fingerprint"].startswith("prednet-") and 0 <= p["mse"] and -1 <= p["ssim"] <= 1
    video = report["videos"][0]
    frames = {n: q["videos"][video]["frames"] for n, q in report["predictors"].items()}
    assert len(set(frames.values())) == 1, frames  # every predictor scores the same frames
