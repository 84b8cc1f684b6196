"""Objects named by ``"package.module:name"`` strings, imported only when used.

The registries (predictors, segmenters, export views) name their builders and writers this
way, so that reading a registry, as ``--help`` does, imports no network or writer code. The
package root and :mod:`cornermine.api` offer their names the same way (:func:`lazy_exports`),
so that ``import cornermine`` and the CLI's start import no torch, OpenCV or pandas.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any


def import_object(spec: str) -> Any:
    """The object that ``"package.module:name"`` names, importing its module now."""
    module, _, name = spec.partition(":")
    return getattr(importlib.import_module(module), name)


def lazy_exports(module_name: str, exports: Mapping[str, str],
                 ) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """A module's ``__getattr__`` and ``__dir__`` (PEP 562) for ``exports``: name ->
    ``"package.module"`` that defines it, imported on first use and then kept in the module,
    so each name costs one import once."""
    import sys

    def __getattr__(name: str) -> Any:
        source = exports.get(name)
        if source is None:
            raise AttributeError(f"module {module_name!r} has no attribute {name!r}")
        value = import_object(f"{source}:{name}")
        setattr(sys.modules[module_name], name, value)
        return value

    def __dir__() -> list[str]:
        return sorted(set(vars(sys.modules[module_name])) | set(exports))

    return __getattr__, __dir__
