"""Helpers shared by the operations tests (test_ops_*.py): generated videos,
running the real CLI, and comparing whole output folders."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from cornermine.cli.main import app
from cornermine.corpus.read import read_corpus

from ..conftest import write_video

REPO = Path(__file__).resolve().parents[2]
FAST = ["--segmenter", "none", "--predictor", "flow", "--size", "128x64", "--patch", "32",
        "--history", "2"]


def make_video(path: Path, frames: int = 30, seed: int = 0, size=(160, 96), fps: int = 25,
               fourcc: str = "mp4v") -> Path:
    """A panning random texture (so flow has something to predict), written with OpenCV."""
    rng = np.random.default_rng(seed)
    w, h = size
    base = rng.integers(0, 255, (h, w + 3 * frames, 3), dtype=np.uint8)
    base = cv2.GaussianBlur(base, (5, 5), 0)

    def frame(i: int) -> np.ndarray:
        f = base[:, 3 * i:3 * i + w]
        return 255 - f if i == frames // 2 else f  # one surprising frame, so that eps' varies

    return write_video(path, (frame(i) for i in range(frames)), fps, fourcc)


def bright_segmenter(path):
    """A TorchScript segmenter that calls bright pixels "car" and the rest road, so that the
    object tracker, the semantic error and the relevance maps all have road users to follow."""
    import torch

    class Bright(torch.nn.Module):
        def forward(self, x: torch.Tensor) -> torch.Tensor:
            red = x[:, 0] * 0.229 + 0.485  # back from the ImageNet normalisation to 0..1
            logits = torch.zeros(x.shape[0], 19, x.shape[2], x.shape[3])
            logits[:, 0] = 1.0
            logits[:, 13] = (red > 0.6).float() * 10.0
            return logits

    torch.jit.script(Bright()).save(str(path))
    return path


def road_users_video(path, frames):
    """A dark panning texture with two bright 16 x 16 "cars": one drifting steadily, one
    jumping by a random step every few frames (so the tracker has surprises to score)."""
    rng = np.random.default_rng(4)
    w, h = 160, 96
    base = cv2.GaussianBlur(rng.integers(0, 120, (h, w + 2 * frames, 3), dtype=np.uint8), (5, 5), 0)
    jumper = np.array([100, 50])

    def frame(i):
        nonlocal jumper
        f = base[:, 2 * i:2 * i + w].copy()
        f[40:56, 10 + i:26 + i] = 250
        if i % 5 == 0:
            jumper = np.clip(jumper + rng.integers(-12, 13, 2), [20, 10], [130, 70])
        x, y = jumper
        f[y:y + 16, x:x + 16] = 250
        return f

    return write_video(path, (frame(i) for i in range(frames)))


def invoke(args, env=None):
    """Run the CLI in-process; returns click's Result (exit_code, stdout, stderr)."""
    return CliRunner().invoke(app, [str(a) for a in args], env=env or {})


def scan_fast(*args, code=(0,)):
    """``cornermine scan ARGS`` in-process with the FAST settings; asserts its exit code."""
    r = invoke(["scan", *args, *FAST])
    assert r.exit_code in code, r.output
    return r


def forbid(monkeypatch, module, name: str, why: str = "here") -> None:
    """Make ``module.name`` fail the test if it is called (work that must not happen)."""
    def boom(*a, **k):
        raise AssertionError(f"{name} must not run {why}")
    monkeypatch.setattr(module, name, boom)


def mount_tmpfs(mnt: Path, size: str) -> Path:
    """Mount a fresh tmpfs of ``size`` (e.g. ``1m``) on the new folder ``mnt``, or skip the test
    where that cannot be done (it needs root and ``mount``). Unmount it with :func:`unmount`."""
    mnt.mkdir()
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("mounting a tmpfs needs root")
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(mnt)],
                       capture_output=True, text=True)
    if r.returncode:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
    return mnt


def unmount(mnt: Path) -> None:
    subprocess.run(["umount", "-l", str(mnt)], check=False)


def cli_env(**extra) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith("CORNERMINE_")}
    env.update({k: str(v) for k, v in extra.items()})
    return env


def popen_scan(args, env=None, **kw) -> subprocess.Popen:
    """A real ``python -m cornermine scan`` process."""
    return subprocess.Popen([sys.executable, "-m", "cornermine", "scan", *map(str, args)],
                            cwd=REPO, env=env or cli_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)


def run_scan(args, env=None, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cornermine", "scan", *map(str, args)],
                          cwd=REPO, env=env or cli_env(), capture_output=True, text=True,
                          timeout=timeout)


def tables(out: Path) -> dict:
    """Every result table of OUT as DataFrames, keyed by relative path (errors without time)."""
    found = {}
    for p in sorted((out / "scores").glob("*.parquet")):
        found[f"scores/{p.name}"] = pq.read_table(p).to_pandas()
    if (out / "corpus.parquet").exists():
        found["corpus.parquet"] = read_corpus(out)
    if (out / "errors.parquet").exists():
        err = pq.read_table(out / "errors.parquet").to_pandas().drop(columns=["time"])
        found["errors.parquet"] = err.sort_values("path").reset_index(drop=True)
    return found


def assert_same_tables(a: Path, b: Path) -> None:
    ta, tb = tables(a), tables(b)
    assert sorted(ta) == sorted(tb)
    for name in ta:
        x, y = ta[name], tb[name]
        assert list(x.columns) == list(y.columns), name
        assert len(x) == len(y), name
        for col in x.columns:
            xs, ys = x[col].tolist(), y[col].tolist()
            assert _canon(xs) == _canon(ys), f"{name}: column {col} differs"


def _canon(values):
    out = []
    for v in values:
        if isinstance(v, float) and np.isnan(v):
            out.append("nan")
        elif isinstance(v, np.ndarray):
            out.append(v.tolist())
        else:
            out.append(v)
    return out


def stray_files(out: Path) -> list[str]:
    """Temporaries and progress folders that a finished run must not leave behind."""
    return sorted(str(p.relative_to(out)) for p in out.rglob("*")
                  if ".tmp-" in p.name or p.name == ".parts")
