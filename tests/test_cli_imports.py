"""The CLI answers at once: ``import cornermine.cli.main``, ``cornermine --help``, ``scan --help``,
``status OUT`` and a scan refused by the lock import no torch, OpenVINO, OpenCV or pandas (and
the help no pyarrow either), and ``cornermine`` and ``cornermine.api`` import their names only
when used (PEP 562), with ``dir()``, ``__all__`` and the documented API intact.

Each check runs in a fresh interpreter, since this process has long imported everything."""

from __future__ import annotations

import ast
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
OLD_OUT = REPO / "tests" / "data" / "out_0.2.0"

# What a command that only talks must not pay for (torch alone is seconds on a small machine).
HEAVY = ("torch", "openvino", "cv2", "pandas", "matplotlib", "sklearn", "av", "onnxruntime", "ray")
# --help reads registries and dataclass defaults only: no Parquet either.
HEAVY_FOR_HELP = (*HEAVY, "pyarrow")

# Runs the CLI in-process and prints, as the last line of stderr, the heavy modules it loaded.
_PROBE = """
import json, sys
heavy = sys.argv[1].split(",")
code = 0
try:
    from cornermine.cli.main import app
    app(sys.argv[2:], prog_name="cornermine")
except SystemExit as exc:
    code = exc.code if isinstance(exc.code, int) else 1
sys.stderr.write("\\nLOADED " + json.dumps(sorted(m for m in heavy if m in sys.modules)) + "\\n")
sys.exit(code)
"""


def _probe(args: list[str], heavy: tuple[str, ...]) -> tuple[int, list[str], str, str]:
    """(exit code, heavy modules loaded, stdout, stderr without the probe's line)."""
    r = subprocess.run([sys.executable, "-c", _PROBE, ",".join(heavy), *args], cwd=REPO,
                       capture_output=True, text=True, timeout=120)
    head, _, tail = r.stderr.rpartition("\nLOADED ")
    assert tail, f"the probe did not finish: {r.stderr[-2000:]}"
    return r.returncode, json.loads(tail), r.stdout, head


def test_importing_the_cli_imports_nothing_heavy():
    code = ("import sys, cornermine.cli.main; "
            f"loaded = [m for m in {HEAVY_FOR_HELP!r} if m in sys.modules]; "
            "sys.exit(f'heavy modules at import: {loaded}' if loaded else 0)")
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr


@pytest.mark.parametrize("args", [["--help"], ["scan", "--help"], ["status", "--help"],
                                  ["export", "--help"], ["normalize", "--help"],
                                  ["models", "--help"], ["--version"]])
def test_help_imports_nothing_heavy(args):
    code, loaded, out, err = _probe(args, HEAVY_FOR_HELP)
    assert code == 0, err
    assert "Usage" in out or "cornermine" in out
    assert loaded == [], f"cornermine {' '.join(args)} imported {loaded}"


def test_status_reads_out_without_torch_opencv_or_pandas(tmp_path):
    out = shutil.copytree(OLD_OUT / "out", tmp_path / "out")
    code, loaded, stdout, err = _probe(["status", str(out), "--json"], HEAVY)
    assert code == 0, err
    st = json.loads(stdout)
    assert st["scanned"] == 2 and st["frames"] == 40  # the two 20-frame clips of the fixture
    assert loaded == [], f"cornermine status imported {loaded}"


def test_a_scan_refused_by_the_lock_loads_no_model(tmp_path):
    from cornermine.store.lock import OutLock

    out = tmp_path / "out"
    out.mkdir()
    with OutLock(out, command="test holder"):
        code, loaded, _, err = _probe(["scan", str(OLD_OUT / "videos"), "--out", str(out)],
                                      HEAVY)
    assert code == 4, err
    assert "locked by" in err and "test holder" in err and err.strip().count("\n") == 0
    assert loaded == [], f"a scan refused by the lock imported {loaded}"
    assert sorted(p.name for p in out.iterdir()) == [".lock"]  # nothing written


def _type_checking_names(path: Path) -> dict[str, str]:
    """name -> module of the ``from M import name`` lines under ``if TYPE_CHECKING:``."""
    found = {}
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            for imp in node.body:
                if isinstance(imp, ast.ImportFrom):
                    found |= {a.asname or a.name: imp.module for a in imp.names}
    return found


@pytest.mark.parametrize("module", ["cornermine", "cornermine.api"])
def test_the_lazy_names_are_the_type_checkers_names(module):
    """The table that ``__getattr__`` reads and the ``if TYPE_CHECKING:`` imports name the
    same objects, and every name of ``__all__`` resolves to the object its module defines."""
    import importlib

    mod = importlib.import_module(module)
    path = Path(mod.__file__)
    assert _type_checking_names(path) == mod._EXPORTS
    for name in mod.__all__:
        value = getattr(mod, name)
        source = mod._EXPORTS.get(name)
        if source is not None:
            assert value is getattr(importlib.import_module(source), name), name
    assert set(mod.__all__) <= set(dir(mod))
    with pytest.raises(AttributeError, match="no attribute 'no_such_name'"):
        mod.no_such_name  # noqa: B018


def test_import_cornermine_is_lazy_and_the_documented_api_works():
    code = ("import sys, cornermine; "
            f"assert not [m for m in {HEAVY_FOR_HELP!r} if m in sys.modules]; "
            "from cornermine import ScanConfig, read_corpus, scan, __version__; "
            "assert callable(scan) and ScanConfig().segmenter and __version__; "
            "assert 'cornermine.corpus.read' in sys.modules  # imported on use")
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
