"""A real multi-node Ray cluster (``ray.cluster_utils.Cluster``: a head without CPUs and two
1-CPU worker nodes on this machine) scanned through ``cornermine scan --executor ray
--address``, as a user would, with faults: a worker node killed mid-scan, one actor process
SIGKILLed, the driver SIGKILLed and the scan run again. Each time the corpus must equal a local
scan of the same videos in every column; a video whose actor keeps dying is tried a bounded
number of times, then recorded as failed."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import NoReturn

import numpy as np
import pyarrow.parquet as pq
import pytest

from cornermine import read_corpus
from cornermine.scanning.executors.ray import RETRIES

from .ops_common import FAST, REPO, cli_env, invoke, make_video

pytestmark = [
    pytest.mark.slow,  # every test here scans video end to end, on a cluster of its own
    pytest.mark.skipif(not sys.platform.startswith("linux"), reason="finds actors in /proc"),
]

ray = pytest.importorskip("ray", reason="Ray is an optional extra: pip install 'cornermine[ray]'")
cluster_utils = pytest.importorskip("ray.cluster_utils")

# Parts of 8 frames: a 60-frame video commits 8 times, so a retried one resumes mid-video.
ARGS = [*FAST, "--checkpoint-frames", "8"]
N_VIDEOS, FRAMES = 4, 60


@pytest.fixture(scope="module")
def videos(tmp_path_factory) -> Path:
    vids = tmp_path_factory.mktemp("vids")
    for k in range(N_VIDEOS):
        make_video(vids / f"drive{k}.mp4", FRAMES, seed=k)
    return vids


@pytest.fixture(scope="module")
def local_corpus(videos, tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    r = invoke(["scan", videos, "--out", out, *ARGS])
    assert r.exit_code == 0, r.output
    return corpus_of(out)


@pytest.fixture(scope="module")
def cluster():
    c = cluster_utils.Cluster(initialize_head=True,
                              head_node_args={"num_cpus": 0, "include_dashboard": False})
    yield c
    c.shutdown()


@pytest.fixture
def nodes(cluster):
    """The cluster with two 1-CPU worker nodes again (a test may have killed one)."""
    while len(cluster.worker_nodes) < 2:
        cluster.add_node(num_cpus=1)
    cluster.wait_for_nodes()
    return cluster


def corpus_of(out: Path):
    """OUT's corpus as one DataFrame through the public API, rows in a fixed order."""
    df = read_corpus(out)
    return df.sort_values(["path", "frame"], kind="stable").reset_index(drop=True)


def _cells(values) -> list:
    return ["nan" if isinstance(v, float) and np.isnan(v) else
            v.tolist() if isinstance(v, np.ndarray) else v for v in values]


def assert_same_corpus(got, want) -> None:
    assert list(got.columns) == list(want.columns)
    assert len(got) == len(want) == N_VIDEOS * FRAMES
    for col in want.columns:
        assert _cells(got[col]) == _cells(want[col]), f"column {col} differs"


def start_scan(videos: Path, out: Path, cluster) -> subprocess.Popen:
    """A real ``cornermine scan --executor ray --address`` driver process; its stderr goes to
    a file beside OUT (a pipe nobody reads mid-scan could fill up and stall it)."""
    with open(out.parent / f"{out.name}.stderr", "a") as err:  # the child keeps its own copy
        return subprocess.Popen(
            [sys.executable, "-m", "cornermine", "scan", str(videos), "--out", str(out), *ARGS,
             "--executor", "ray", "--address", cluster.address],
            cwd=REPO, env=cli_env(), stdout=subprocess.DEVNULL, stderr=err, text=True)


def finish(proc: subprocess.Popen, timeout: float = 600) -> tuple[int, str]:
    """Wait for the scan; (exit code, its stderr)."""
    try:
        proc.wait(timeout=timeout)
    finally:
        proc.kill()
    return proc.returncode, _stderr(proc)


def _stderr(proc: subprocess.Popen) -> str:
    args = [str(a) for a in proc.args]  # type: ignore[union-attr]  # a list: start_scan's
    out = Path(args[args.index("--out") + 1])
    return (out.parent / f"{out.name}.stderr").read_text()


def give_up(proc: subprocess.Popen, why: str) -> NoReturn:
    proc.kill()
    proc.wait()
    pytest.fail(f"{why} (scan exit {proc.returncode}); its stderr ends:\n{_stderr(proc)[-3000:]}")


def _raylets(cluster) -> dict[int, object]:
    return {n.all_processes["raylet"][0].process.pid: n for n in cluster.worker_nodes}


def _title(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")[0].decode(errors="replace")
    except OSError:
        return ""


def _parent(pid: int) -> int:
    try:
        return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])
    except (OSError, IndexError, ValueError):
        return -1


def running_actor(cluster) -> tuple[int, int] | None:
    """(pid, raylet pid) of an actor of this cluster that scans a video now, if any: Ray
    titles the process ``ray::RayWorker.run`` for the length of the call."""
    raylets = _raylets(cluster)
    for entry in os.listdir("/proc"):
        if entry.isdigit() and _title(int(entry)).startswith("ray::RayWorker.run"):
            parent = _parent(int(entry))
            if parent in raylets:  # ours, not another test's Ray
                return int(entry), parent
    return None


def busy_actor(cluster, proc: subprocess.Popen, timeout: float = 300) -> tuple[int, int]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        found = running_actor(cluster)
        if found:
            return found
        time.sleep(0.02)
    give_up(proc, "no actor of the cluster ran a video")


def wait_for_table(out: Path, proc: subprocess.Popen, timeout: float = 300) -> None:
    deadline = time.monotonic() + timeout
    while not list((out / "scores").glob("*.parquet")):
        if proc.poll() is not None or time.monotonic() > deadline:
            give_up(proc, "no table written while the scan ran")
        time.sleep(0.02)


def test_worker_node_lost_mid_scan(tmp_path, videos, local_corpus, nodes):
    out = tmp_path / "out"
    proc = start_scan(videos, out, nodes)
    wait_for_table(out, proc)
    _, raylet = busy_actor(nodes, proc)
    nodes.remove_node(_raylets(nodes)[raylet], allow_graceful=False)
    code, err = finish(proc)
    assert code == 0, err  # the lost node cost a retry, not the run
    assert "retry 1 of" in err
    assert_same_corpus(corpus_of(out), local_corpus)


def test_actor_process_killed(tmp_path, videos, local_corpus, nodes):
    out = tmp_path / "out"
    proc = start_scan(videos, out, nodes)
    pid, _ = busy_actor(nodes, proc)
    os.kill(pid, signal.SIGKILL)
    code, err = finish(proc)
    assert code == 0, err
    assert "retry 1 of" in err
    assert_same_corpus(corpus_of(out), local_corpus)


def test_driver_killed_then_run_again(tmp_path, videos, local_corpus, nodes):
    out = tmp_path / "out"
    proc = start_scan(videos, out, nodes)
    wait_for_table(out, proc)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=60)
    code, err = finish(start_scan(videos, out, nodes))
    assert code == 0, err
    assert_same_corpus(corpus_of(out), local_corpus)


def test_actor_that_keeps_dying_fails_its_video_after_the_retries(tmp_path, nodes):
    vids = tmp_path / "vids"
    make_video(vids / "doomed.mp4", FRAMES)
    out = tmp_path / "out"
    proc = start_scan(vids, out, nodes)
    kills: list[int] = []

    def kill_every_actor_that_runs_it() -> None:
        while proc.poll() is None:
            found = running_actor(nodes)
            if found and found[0] not in kills:  # a killed one keeps its title until reaped
                kills.append(found[0])
                os.kill(found[0], signal.SIGKILL)
            time.sleep(0.02)

    killer = threading.Thread(target=kill_every_actor_that_runs_it, daemon=True)
    killer.start()
    code, err = finish(proc)
    killer.join(timeout=10)
    assert code == 3, err  # finished, with the video recorded as failed
    assert len(kills) == 1 + RETRIES
    errors = pq.read_table(out / "errors.parquet").to_pylist()
    assert [(e["stage"], e["path"]) for e in errors] == [("worker", str(vids / "doomed.mp4"))]
    assert f"died {1 + RETRIES} times" in errors[0]["reason"]
