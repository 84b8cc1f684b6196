"""The examples run: mixing mined events into a base set at a ratio, and the sample labels
CSV evaluates against a scan of the shipped clips."""

from __future__ import annotations

import importlib.util
import json
import shutil
from pathlib import Path

import pytest

from tests.conftest import CLIPS

from .test_export_cli import cli, scan, two_videos

pytestmark = pytest.mark.slow  # every test here scans video end to end

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def _load(name: str):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_train_with_mined_draws_the_asked_share(tmp_path):
    src = two_videos(tmp_path / "videos")
    out = scan(src, tmp_path / "out", "--history", "2")
    cli("export", out, "--top", "3", "--min-gap", "0.5", "--dest", tmp_path / "mined")
    share = _load("train_with_mined").main(
        ["--base", str(src), "--mined", str(tmp_path / "mined"), "--oversample", "0.3",
         "--steps", "25", "--batch", "8", "--clip-len", "2"])
    assert abs(share - 0.3) < 0.1  # 200 draws: binomial sd 0.032


def test_sample_labels_csv_evaluates_on_the_shipped_clips(tmp_path):
    src = tmp_path / "videos"
    shutil.copytree(CLIPS, src)
    out = scan(src, tmp_path / "out")
    res = cli("evaluate", out, "--labels", EXAMPLES / "labels_example.csv", "--json")
    rep = json.loads(res.stdout)
    assert rep["n_events"] == 2 and rep["n_positive"] > 0
