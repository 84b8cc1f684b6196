"""Every name a module lists in ``__all__`` exists, so ``from cornermine.x import *`` works."""

import importlib
import pkgutil

import pytest

import cornermine

MODULES = [m.name for m in pkgutil.walk_packages(cornermine.__path__, "cornermine.")]


@pytest.mark.parametrize("name", MODULES)
def test_all_names_exist(name):
    try:
        module = importlib.import_module(name)
    except ImportError as exc:  # an optional extra (Ray, ONNX Runtime) that is not installed
        pytest.skip(f"{name}: {exc}")
    missing = [n for n in getattr(module, "__all__", ()) if not hasattr(module, n)]
    assert not missing, f"{name}.__all__ names what it does not define: {missing}"
