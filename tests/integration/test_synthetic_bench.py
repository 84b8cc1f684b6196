"""The synthetic corner-case benchmark, end to end at a tiny size."""

import csv
import importlib.util
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
SHARED_VIDEOS = REPO.parent / "shared" / "data" / "videos"


def load_bench():
    spec = importlib.util.spec_from_file_location("synthetic_corner_cases",
                                                  REPO / "bench" / "synthetic_corner_cases.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


def road_video(path: Path, n: int = 40, w: int = 192, h: int = 108, seed: int = 0):
    """A crude road scene: blue sky, grey road with lane marks that move towards the camera."""
    rng = np.random.default_rng(seed)
    noise = rng.integers(0, 20, (h, w, 3), dtype=np.uint8)
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 25.0, (w, h))
    for f in range(n):
        img = np.zeros((h, w, 3), np.uint8)
        img[: h // 2] = (200, 160, 110)  # BGR sky
        img[h // 2:] = (90, 90, 90)
        for k in range(4):
            y = h // 2 + ((f * 3 + k * 14) % (h // 2))
            cv2.rectangle(img, (w // 2 - 2, y), (w // 2 + 2, min(h - 1, y + 5)), (240, 240, 240), -1)
        vw.write(cv2.add(img, noise))
    vw.release()


@pytest.fixture(scope="module")
def sources(tmp_path_factory):
    d = tmp_path_factory.mktemp("src")
    road_video(d / "road1.mp4", seed=1)
    road_video(d / "road2.mp4", n=36, seed=2)
    return [d / "road1.mp4", d / "road2.mp4"]


def run(bench, sources, work, seed):
    return bench.run_benchmark(sources, work, seed=seed, segmenter="none", frames=40,
                               clips_per_video=1, size=(128, 64), seg_size=(128, 64), cutout=None)


def test_tiny_benchmark_is_complete_and_deterministic(sources, tmp_path):
    bench = load_bench()
    a = run(bench, sources, tmp_path / "a", seed=5)
    rows = a.report["ablation"]
    assert [r["column"] for r in rows] == ["mse", "mse_blur", "sse_rel", "sse_rel_blur",
                                           "eps_prime_noblur", "eps_prime", "eps_prime_exposure",
                                           "eps_prime_soft", "eps_prime_consistent",
                                           "eps_prime_ignore", "eps_prime_auto_ignore",
                                           "eps_prime_combined", "eps_prime"]
    assert all(0.0 <= r["auc"] <= 1.0 for r in rows)
    assert a.n_clips == 2 and a.report["normalize"] == "corpus"
    inserted = list(csv.DictReader(open(tmp_path / "a" / "inserted.csv")))
    assert sorted(r["kind"] for r in inserted) == ["flash", "flash", "relevant", "relevant", "sky", "sky"]
    labels = list(csv.DictReader(open(tmp_path / "a" / "labels.csv")))
    rel = [r for r in inserted if r["kind"] == "relevant"]
    assert [(r["path"], int(r["start"]), int(r["end"])) for r in labels] == \
           [(r["path"], int(r["start"]), int(r["end"]) + 1) for r in rel]
    assert a.report["n_positive"] == sum(int(r["end"]) - int(r["start"]) + 1 for r in labels)
    # The inserted object is really in the clip: the frame differs where it was pasted.
    r0 = rel[0]
    cap = cv2.VideoCapture(str(tmp_path / "a" / "clips" / r0["path"]))
    frames = [cap.read()[1] for _ in range(int(r0["start"]) + 1)]
    assert np.abs(frames[-1].astype(int) - frames[-2].astype(int)).mean() > 3
    # With every pixel relevant, the mask rows equal the plain error rows.
    assert rows[0]["auc"] == rows[2]["auc"] and rows[1]["auc"] == rows[3]["auc"]

    b = run(bench, sources, tmp_path / "b", seed=5)
    assert (tmp_path / "a" / "inserted.csv").read_text() == (tmp_path / "b" / "inserted.csv").read_text()
    assert [r["auc"] for r in b.report["ablation"]] == [r["auc"] for r in rows]
    plans = [bench.plan_events("x.mp4", 64, 8, np.random.default_rng(s)) for s in (5, 5, 6)]
    assert plans[0] == plans[1] != plans[2]
    text = bench.format_result(a)
    assert "full eps (mask + row weight + blur)" in text and "machine:" in text


@pytest.mark.skipif(not SHARED_VIDEOS.is_dir(), reason="../shared/data/videos is not here")
def test_script_on_the_real_clips(tmp_path):
    r = subprocess.run([sys.executable, str(REPO / "bench" / "synthetic_corner_cases.py"),
                        "--segmenter", "none", "--size", "128x64", "--frames", "30",
                        "--clips-per-video", "1", "--work", str(tmp_path / "w")],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert "D_MSE, blurred" in r.stdout and "segmenter none" in r.stdout
    assert (tmp_path / "w" / "labels.csv").exists() and (tmp_path / "w" / "result.json").exists()
