"""The Ray executor: a local 2-CPU Ray instance (loopback only) produces exactly
the tables of the local executor, and a failing video on a worker is recorded."""

from __future__ import annotations

import pytest

from .ops_common import FAST, assert_same_tables, invoke, make_video, stray_files

pytestmark = pytest.mark.slow  # every test here scans video end to end

ray = pytest.importorskip("ray", reason="Ray is an optional extra: pip install 'cornermine[ray]'")


@pytest.fixture(scope="module")
def local_ray():
    # address "local": a cluster of its own, even where /tmp/ray names another one (a cluster
    # that a killed run left behind would otherwise be joined, and refuse num_cpus)
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False,
             _node_ip_address="127.0.0.1")
    yield
    ray.shutdown()


def test_ray_and_local_produce_identical_tables(tmp_path, local_ray):
    vids = tmp_path / "vids"
    for k in range(4):
        make_video(vids / f"drive{k}.mp4", 30 + 5 * k, seed=k)
    (vids / "corrupt.mp4").write_bytes(b"\x00\x00\x00\x18ftypisom" + bytes(3000))
    local, dist = tmp_path / "local", tmp_path / "ray"
    args = [*FAST, "--checkpoint-frames", "16"]
    r = invoke(["scan", vids, "--out", local, *args])
    assert r.exit_code == 3, r.output
    r = invoke(["scan", vids, "--out", dist, *args, "--executor", "ray", "--workers", "2"])
    assert r.exit_code == 3, r.output
    assert "corrupt.mp4 (open)" in r.stdout  # failed on a worker, recorded like any other
    assert_same_tables(local, dist)
    assert stray_files(dist) == []
    r = invoke(["scan", vids, "--out", dist, *args, "--executor", "ray"])
    assert "scanned 0 video(s), skipped 4 unchanged" in r.stdout  # incremental on Ray too


def test_missing_model_on_the_workers_stops_the_run(tmp_path, local_ray):
    make_video(tmp_path / "v.mp4", 12)
    r = invoke(["scan", tmp_path / "v.mp4", "--out", tmp_path / "o", *FAST,
                "--predictor", "ae:" + str(tmp_path / "missing.pt"), "--executor", "ray"])
    assert r.exit_code in (2, 5), r.output  # refused in the driver before any worker starts
    assert "\n" not in r.stderr.strip()
