"""A first run as a new user has it: a fresh clone with nothing beside it (no ../shared),
the package installed from that clone, the README's quick-start commands, offline.

The install is a real, non-editable build of the clone (``pip install --target``) that
reuses the dependencies already installed here instead of downloading them again; the
console script of that install runs the README's ``cornermine`` commands literally.

One thing differs from a user's run, for the suite's time only: ``CORNERMINE_SEG_SIZE`` and
``CORNERMINE_SIZE`` (the same layered settings as ``--seg-size`` and ``--size``) run the
segmenter at 256x128 instead of 1024x512 and score at 256x128 instead of 512x256, about 16x
less network work on a 2-core machine, and ``OMP_NUM_THREADS=1``, because on a shared 2-core
box torch's spinning worker threads cost several times what they gain. Model, packaged
weights, lookup, install and every command are the user's.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from cornermine.corpus.read import stored_meta
from tests.conftest import REPO

pytestmark = pytest.mark.slow  # every test here scans video end to end

QUICK_START = re.compile(r"## Quick start\n.*?```bash\n(?P<cmd>.*?)\n```", re.S)


def quick_start_commands(readme: str) -> list[list[str]]:
    """The ``cornermine ...`` steps of the README's first quick-start command, as argv lists."""
    match = QUICK_START.search(readme)
    assert match, "README has no ## Quick start section with a bash block"
    steps = [shlex.split(part) for part in match["cmd"].split(" && ")]
    return [argv for argv in steps if argv[0] == "cornermine"]


def _run(argv: list[str], **kw) -> subprocess.CompletedProcess:
    return subprocess.run(argv, capture_output=True, text=True, timeout=1800, **kw)


@pytest.fixture(scope="module")
def clone(tmp_path_factory) -> Path:
    if shutil.which("git") is None or not (REPO / ".git").exists():
        pytest.skip("needs git and a git checkout of cornermine")
    parent = tmp_path_factory.mktemp("fresh")
    dest = parent / "cornermine"
    r = _run(["git", "clone", "--quiet", str(REPO), str(dest)])
    assert r.returncode == 0, r.stderr
    assert not (parent / "shared").exists()
    return dest


def _build_flags() -> list[str]:
    """Build with this environment's setuptools when it is new enough (no index needed)."""
    try:
        major = int(metadata.version("setuptools").split(".")[0])
    except metadata.PackageNotFoundError:
        major = 0
    return ["--no-build-isolation", "--no-index"] if major >= 77 else []


def test_readme_quick_start_runs_from_a_fresh_clone_offline(clone, tmp_path):
    site = tmp_path / "site"
    r = _run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", *_build_flags(),
              "--target", str(site), str(clone)])
    assert r.returncode == 0, r.stderr
    assert (site / "cornermine" / "models" / "weights" / "espnetv2_s_2.0_city_1024x512.pth").is_file()
    env = {k: v for k, v in os.environ.items()
           if not k.startswith("CORNERMINE_") and k != "PYTHONPATH"}
    env.update(PATH=f"{site / 'bin'}{os.pathsep}{env.get('PATH', '')}", PYTHONPATH=str(site),
               HOME=str(tmp_path / "home"), XDG_CACHE_HOME=str(tmp_path / "cache"),
               CORNERMINE_OFFLINE="1", CORNERMINE_SEG_SIZE="256x128", CORNERMINE_SIZE="256x128",
               OMP_NUM_THREADS="1")
    where = _run([sys.executable, "-c", "import cornermine; print(cornermine.__file__)"],
                 env=env, cwd=tmp_path)
    assert Path(where.stdout.strip()).is_relative_to(site), where  # the install, not this repo

    steps = quick_start_commands((clone / "README.md").read_text())
    assert [argv[1] for argv in steps] == ["scan", "export", "report"]
    for argv in steps:
        r = _run([str(site / "bin" / "cornermine"), *argv[1:]], env=env, cwd=clone)
        assert r.returncode == 0, f"{shlex.join(argv)} failed:\n{r.stdout}\n{r.stderr}"

    out = clone / "out"
    meta = stored_meta(out / "scan").to_dict()
    assert meta["n_videos"] == 2
    scores = pq.read_table(next((out / "scan" / "scores").glob("*.parquet")))
    config = json.loads(scores.schema.metadata[b"cornermine"])["config"]
    assert config["segmenter"] == "espnetv2"  # the packaged weights, not --segmenter none
    assert "espnetv2_s2.city" in config["model_fingerprints"]["segmenter"]
    assert (out / "export" / "manifest.csv").is_file()
    assert "<html" in (out / "report" / "index.html").read_text()[:500].lower()
    # Nothing downloaded: the only thing the cache may hold is the segmenter compiled for the
    # fast runtime (OpenVINO), derived from the packaged weights.
    cached = tmp_path / "cache" / "cornermine"
    assert not cached.exists() or {p.name for p in cached.iterdir()} <= {"runtimes"}
