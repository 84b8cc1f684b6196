"""The argmax and the relevant-class probability inside the compiled OpenVINO graph
(models/postprocess.py) give the tables of post-processing the logits in Python, on a
shipped real clip: class maps and every column that only they decide identical, the columns
the probability weighs within float rounding (the in-graph softmax sums in another order:
3.6e-7 at most on 12 frames of the shipped clips)."""

from __future__ import annotations

import numpy as np
import pytest

from cornermine.segment.net import NetSegmenter

from ..conftest import CLIPS
from .ops_common import invoke, tables

pytestmark = pytest.mark.slow  # scans a real clip twice, compiling two graphs on first use

RTOL, ATOL = 1e-5, 1e-6  # a stored float column, post-processed in the graph against in Python


def test_post_processing_in_the_graph_keeps_every_stored_column(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    args = ["scan", CLIPS / "vd_test_video.mp4", "--size", "256x128", "--seg-size", "256x128",
            "--runtime", "openvino", "--quiet"]
    used = []
    fits = NetSegmenter._post_fits

    def spy(self, *a):
        used.append(fits(self, *a))
        return used[-1]

    monkeypatch.setattr(NetSegmenter, "_post_fits", spy)
    r = invoke([*args, "--out", tmp_path / "graph"], env={"XDG_CACHE_HOME": str(tmp_path / "cache")})
    assert r.exit_code == 0, r.output
    assert used and all(used)  # every chunk's maps came from the graph
    monkeypatch.setattr(NetSegmenter, "_post_fits", lambda self, *a: False)
    r = invoke([*args, "--out", tmp_path / "python"], env={"XDG_CACHE_HOME": str(tmp_path / "cache")})
    assert r.exit_code == 0, r.output
    graph, python = tables(tmp_path / "graph"), tables(tmp_path / "python")
    assert sorted(graph) == sorted(python)
    for name, a in graph.items():
        b = python[name]
        assert list(a.columns) == list(b.columns) and len(a) == len(b)
        for col in a.columns:
            x, y = a[col], b[col]
            if x.dtype.kind == "f":
                assert np.allclose(x, y, rtol=RTOL, atol=ATOL, equal_nan=True), f"{name}: {col}"
            elif col == "patch_eps_prime":
                for u, v in zip(x, y):
                    assert (u is None) == (v is None)
                    if u is not None:
                        assert np.allclose(u, v, rtol=RTOL, atol=ATOL), f"{name}: {col}"
            elif col != "objects":  # object boxes hold float scores: compared below
                assert x.astype(str).tolist() == y.astype(str).tolist(), f"{name}: {col}"
        if "objects" in a.columns:
            for u, v in zip(a["objects"], b["objects"]):
                boxes_u = [] if u is None else [(o["x0"], o["y0"], o["x1"], o["y1"], o["event"]) for o in u]
                boxes_v = [] if v is None else [(o["x0"], o["y0"], o["x1"], o["y1"], o["event"]) for o in v]
                assert boxes_u == boxes_v
