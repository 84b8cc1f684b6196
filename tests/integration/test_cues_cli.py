"""The cues beside the pixel error (cornermine.cues) through the real CLI: a scan of a real clip
with ESPNetv2 stores them, ``export --score ego`` selects ego-motion events, overlays draw the
tracked objects, ``evaluate --eps-source eps_fused`` ranks by the combined score."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from cornermine.cli.main import app
from tests.conftest import CLIPS

pytestmark = pytest.mark.slow  # every test here scans video end to end

runner = CliRunner()
CUES = ["sem_js", "obj_max", "obj_sum", "ego_motion", "ego_shock", "feat_err", "eps_fused"]
EVENTS = {"moved", "appeared", "vanished", "merged", "split"}


def cli(*args, ok=True):
    res = runner.invoke(app, [str(a) for a in args])
    if ok:
        assert res.exit_code == 0, res.output
    return res


@pytest.fixture(scope="module")
def real_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("cues") / "out"
    cli("scan", CLIPS / "vd_test_video.mp4", "--out", out, "--size", "256x128", "--seg-size",
        "256x128", "--runtime", "torch", "--quiet")
    return out


def test_a_real_scan_stores_every_cue(real_out):
    d = pd.read_parquet(real_out / "corpus.parquet")
    s = d[d["eps_prime"].notna()]
    assert len(s) == 30 and s[CUES].notna().all().all()
    assert (s[CUES] >= 0).all().all()
    assert s["sem_js"].iloc[0] == 0.0 and s["obj_max"].iloc[0] == 0.0  # nothing to compare with
    assert (s["sem_js"].iloc[1:] > 0).all()  # segmentation always changes a little
    assert s["feat_err"].iloc[0] == 0.0 and (s["feat_err"].iloc[1:] > 0).all()  # so do features
    assert (s["obj_sum"] >= s["obj_max"] - 1e-9).all()
    assert s["ego_motion"].between(0.0, 20.0).all()  # pixels per frame at 256x128
    np.testing.assert_allclose(s["ego"], 1 - np.exp(-s["ego_shock"] / 2.0))
    # the flow-tracked objects (track null); the detector's tracks: tests/integration/test_detector_scan.py
    tops = [[o for o in objs if o["track"] is None] for objs in s["objects"]]
    tops = [top for top in tops if len(top)]
    assert len(tops) > len(s) // 2  # two cars ahead: most frames track something
    for top in tops:
        scores = [o["score"] for o in top]
        assert scores == sorted(scores, reverse=True) and len(top) <= 3
        for o in top:
            assert 0 <= o["x0"] < o["x1"] <= 1 and 0 <= o["y0"] < o["y1"] <= 1
            assert o["event"] in EVENTS and o["score"] > 0
    # obj_max is the stored top object's score
    for objs, m in zip(s["objects"], s["obj_max"]):
        top = [o for o in objs if o["track"] is None]
        if len(top):
            assert top[0]["score"] == pytest.approx(m, rel=1e-5)


def test_export_selects_ego_motion_events_and_draws_objects(real_out, tmp_path):
    dest = tmp_path / "ego"
    cli("export", real_out, "--top", "2", "--score", "ego", "--overlay", "--dest", dest)
    m = pd.read_parquet(dest / "manifest.parquet")
    d = pd.read_parquet(real_out / "corpus.parquet").set_index("frame")
    assert len(m) >= 1 and set(m["score"]) == {"ego"}
    assert m["eps_peak"].iloc[0] == pytest.approx(d["ego"].max())  # the strongest jolt first
    assert (dest / m["overlay_path"].iloc[0]).is_file()


def test_evaluate_ranks_by_the_combined_score(real_out, tmp_path):
    labels = tmp_path / "labels.csv"
    labels.write_text("path,start,end,unit\nvd_test_video.mp4,20,25,frames\n")
    res = cli("evaluate", real_out, "--labels", labels, "--eps-source", "eps_fused", "--ablate")
    assert "eps_fused" in res.output
    for name in ("semantic prediction error", "objects: the most unpredictable", "ego-motion shock"):
        assert name in res.output
