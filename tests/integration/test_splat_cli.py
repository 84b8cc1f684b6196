"""The occlusion-aware flow prediction through the real ``scan`` and ``normalize`` CLIs:
``eps_prime_splat`` is stored by the flow predictors, lower than the plain flow's score on
an object moving at constant velocity, and missing (null) for the other predictors."""

from __future__ import annotations

import cv2
import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from cornermine.cli.main import app
from cornermine.corpus.read import read_corpus
from tests.conftest import write_video

pytestmark = pytest.mark.slow  # every test here scans video end to end

runner = CliRunner()
SMALL = ["--segmenter", "none", "--size", "128x64", "--patch", "32", "--history", "2", "--quiet"]


@pytest.fixture(scope="module")
def crossing(tmp_path_factory):
    """A static texture and a large textured block crossing it at 4 px per frame."""
    rng = np.random.default_rng(0)
    smooth = lambda shape: cv2.GaussianBlur(rng.integers(0, 255, shape, np.uint8), (5, 5), 0)  # noqa: E731
    background, block = smooth((64, 128, 3)), smooth((40, 48, 3))
    frames = []
    for t in range(24):
        f = background.copy()
        x = 4 * t
        f[12:52, x:x + 48] = block[:, :max(0, min(48, 128 - x))]
        frames.append(f)
    return write_video(tmp_path_factory.mktemp("splat") / "crossing.mp4", frames)


def _scan(video, out, predictor):
    res = runner.invoke(app, ["scan", str(video.parent), "--out", str(out), "--predictor", predictor, *SMALL])
    assert res.exit_code == 0, res.output
    return pq.read_table(next((out / "scores").glob("*.parquet"))).to_pandas()


def test_flow_stores_a_lower_splat_score_on_constant_velocity_motion(crossing, tmp_path):
    s = _scan(crossing, tmp_path / "flow", "flow")
    scored = s["eps_prime"].notna()
    assert s.loc[scored, "eps_prime_splat"].notna().all()
    moving = scored & (s["frame"] >= 4) & (s["frame"] <= 16)  # the block in view, its velocity known
    ratio = s.loc[moving, "eps_prime_splat"] / s.loc[moving, "eps_prime_exposure"]
    # the leading edge's error is gone; the uncovered band behind the block (no frame shows it) stays
    assert (ratio < 1).all() and ratio.median() < 0.9
    same = _scan(crossing, tmp_path / "splat", "flow-splat")
    np.testing.assert_allclose(same.loc[scored, "eps_prime_splat"], same.loc[scored, "eps_prime_exposure"])
    np.testing.assert_allclose(same.loc[scored, "eps_prime_splat"], s.loc[scored, "eps_prime_splat"])


def test_other_predictors_store_null_and_normalize_falls_back(crossing, tmp_path):
    out = tmp_path / "last"
    s = _scan(crossing, out, "last")
    assert s["eps_prime_splat"].isna().all() and s["eps_prime_exposure"].notna().sum() > 0
    res = runner.invoke(app, ["normalize", str(out), "--eps-source", "eps_prime_splat"])
    assert res.exit_code == 0, res.output
    corpus = read_corpus(out)
    assert corpus["eps"].notna().sum() == s["eps_prime"].notna().sum()
