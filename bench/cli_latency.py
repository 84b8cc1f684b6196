"""How fast the CLI answers: ``cornermine --help``, ``cornermine status OUT`` and a scan that the
lock refuses, each a fresh ``python -m cornermine`` process, median wall and CPU seconds of
``--repeat`` runs, and the import time of ``cornermine.cli.main`` (``python -X importtime``).

    python bench/cli_latency.py                      # this tree
    python bench/cli_latency.py --before-tree DIR    # and another checkout, alternating

Run it on an idle machine: on a loaded one the figures say little. OUT is a copy of
``tests/data/out_0.2.0/out`` (two 20-frame clips).
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine import machine_line  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
FIXTURE = REPO / "tests" / "data" / "out_0.2.0"


def _run(tree: Path, args: list[str]) -> tuple[float, float, int]:
    """(wall s, CPU s of the child, exit code) of ``python -m cornermine ARGS`` in ``tree``."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    code = subprocess.run([sys.executable, "-m", "cornermine", *args], cwd=tree, env=env,
                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL).returncode
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, code


def import_seconds(tree: Path) -> float:
    """Cumulative import time of ``cornermine.cli.main``, from ``-X importtime`` (seconds)."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    err = subprocess.run([sys.executable, "-X", "importtime", "-c", "import cornermine.cli.main"],
                         cwd=tree, env=env, capture_output=True, text=True).stderr
    line = next(ln for ln in err.splitlines() if re.search(r"\|\s*cornermine\.cli\.main\s*$", ln))
    return int(line.split("|")[1]) / 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--before-tree", type=Path, help="another checkout to time beside this one")
    ap.add_argument("--repeat", type=int, default=5, help="runs per command and tree (median)")
    a = ap.parse_args()
    print(machine_line())
    trees = {"this tree": REPO} | ({"before": a.before_tree.resolve()} if a.before_tree else {})
    with tempfile.TemporaryDirectory() as tmp:
        out = shutil.copytree(FIXTURE / "out", Path(tmp) / "out")
        locked = Path(tmp) / "locked"
        locked.mkdir()
        sys.path.insert(0, str(REPO))
        from cornermine.store.lock import OutLock

        commands = {"--help": ["--help"], "status OUT": ["status", str(out)],
                    "scan refused by the lock": ["scan", str(FIXTURE / "videos"), "--out", str(locked)]}
        times: dict[tuple[str, str], list[tuple[float, float]]] = {}
        with OutLock(locked, command="bench holder"):
            for _ in range(a.repeat):
                for label, tree in trees.items():  # alternating, so drifting load hits both
                    for name, args in commands.items():
                        wall, cpu, code = _run(tree, args)
                        assert code == (4 if "lock" in name else 0), (label, name, code)
                        times.setdefault((label, name), []).append((wall, cpu))
        print(f"{'tree':<10} {'command':<26} {'median wall s':>13} {'median CPU s':>12}")
        for (label, name), runs in times.items():
            print(f"{label:<10} {name:<26} {statistics.median(w for w, _ in runs):13.3f} "
                  f"{statistics.median(c for _, c in runs):12.3f}")
        for label, tree in trees.items():
            print(f"{label}: import cornermine.cli.main {import_seconds(tree):.3f} s (-X importtime)")


if __name__ == "__main__":
    main()
