"""Shared test helpers: the shipped clips and weights, ../shared, small generated videos.

Every test runs on what a clone holds: the two real clips of ``examples/data`` and the
ESPNetv2 weights shipped in ``cornermine/models/weights``. Only the reference vectors of
``../shared/models/espnetv2_reference.npz`` (and the published key list) live outside.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from importlib import metadata
from pathlib import Path

import cv2
import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
# The two real dashcam clips shipped with the project (the same files as ../shared/data/videos).
CLIPS = REPO / "examples" / "data"
# The ESPNetv2 Cityscapes checkpoint shipped as package data.
WEIGHTS_DIR = REPO / "cornermine" / "models" / "weights"
CHECKPOINT = WEIGHTS_DIR / "espnetv2_s_2.0_city_1024x512.pth"
# Reference material that only CI and developers have beside the clone.
SHARED = REPO.parent / "shared"


def _installed(distribution: str) -> str:
    """The installed version of a distribution, read without importing it."""
    try:
        return metadata.version(distribution)
    except metadata.PackageNotFoundError:
        return "not installed"


def _stack() -> str:
    return (f"stack: OpenCV {cv2.__version__}, numpy {np.__version__}, "
            f"torch {_installed('torch')}, OpenVINO {_installed('openvino')}")


def pytest_report_header(config: pytest.Config) -> str:
    # Scores depend on these four: a failure report names the stack it ran on.
    return _stack()


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--fail-on-skip", action="store_true",
                     help="exit non-zero when a selected test skips (.ci/run's extras' environments, "
                          "whose tests must really run there)")


def _skipped_tests(reporter) -> list:
    # Selected tests only: a module that skips as a whole at collection (an optional extra
    # missing) is reported too, before -m deselects its tests.
    return [r for r in reporter.stats.get("skipped", []) if isinstance(r, pytest.TestReport)]


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    if session.config.getoption("--fail-on-skip") and reporter and _skipped_tests(reporter):
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


def pytest_terminal_summary(terminalreporter, exitstatus: int, config: pytest.Config) -> None:
    if config.option.verbose < 0:  # -q (the README's command) hides the header: name the stack here
        terminalreporter.write_line(_stack())
    skipped = _skipped_tests(terminalreporter)
    if config.getoption("--fail-on-skip") and skipped:
        terminalreporter.write_sep("=", f"--fail-on-skip: {len(skipped)} selected test(s) skipped, "
                                        "so this run fails", red=True)


def write_video(path: Path, frames, fps: float = 25.0, fourcc: str = "mp4v") -> Path:
    """Write (H, W, 3) uint8 BGR (or (H, W) grey) frames, from a list or any iterable,
    with OpenCV (``fourcc`` mp4v: an MP4); returns the path. The one video writer of the tests."""
    frames = iter(frames)
    first = next(frames)
    h, w = first.shape[:2]
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), fps, (w, h))
    assert writer.isOpened(), f"OpenCV cannot write {fourcc} to {path}"
    for f in (first, *frames):
        f = cv2.cvtColor(f, cv2.COLOR_GRAY2BGR) if f.ndim == 2 else f
        writer.write(np.ascontiguousarray(f))
    writer.release()
    return path


def private_copy(folder: Path, dest: Path) -> Path:
    """A copy of a module-scoped fixture's folder (a scanned OUT, an export) for one test that
    changes it, so that the module's other tests see the folder as the fixture made it, in
    whatever order they run. Copying costs far less than scanning again."""
    return Path(shutil.copytree(folder, dest, symlinks=True))


def textured_background(h: int, w: int, seed: int = 0) -> np.ndarray:
    """A smooth random BGR texture (road-like grey noise), deterministic."""
    rng = np.random.default_rng(seed)
    small = rng.integers(60, 160, size=(h // 8 + 1, w // 8 + 1, 1), dtype=np.uint8)
    img = cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)
    return np.repeat(img[:, :, None] if img.ndim == 2 else img, 3, axis=2)


def sudden_object_frames(n: int = 24, h: int = 128, w: int = 256, appear_at: int = 16,
                         row: float = 0.8, seed: int = 0) -> list[np.ndarray]:
    """A static scene in which a bright box appears at frame ``appear_at``.

    ``row`` is the box centre as a fraction of the height (1 = bottom).
    """
    base = textured_background(h, w, seed)
    frames = []
    for t in range(n):
        f = base.copy()
        if t >= appear_at:
            cy, cx, s = int(row * h), w // 2, h // 6
            cv2.rectangle(f, (cx - s, cy - s // 2), (cx + s, cy + s // 2), (250, 250, 250), -1)
        frames.append(f)
    return frames


@pytest.fixture
def video_from_frames(tmp_path: Path) -> Callable[..., Path]:
    """``video_from_frames(name, frames, fps)`` writes a video under tmp_path."""

    def _make(name: str, frames, fps: float = 25.0) -> Path:
        path = tmp_path / name
        path.parent.mkdir(parents=True, exist_ok=True)
        return write_video(path, frames, fps)

    return _make


@pytest.fixture(scope="module")
def one_torch_thread():
    """torch on one thread for a module; small tensors stall on two busy cores."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)

