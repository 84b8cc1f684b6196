"""Objects named by ``"package.module:name"`` strings, imported only when used.

The registries (predictors, segmenters, export views) name their builders and writers this
way, so that reading a registry, as ``--help`` does, imports no network or writer code.
"""

from __future__ import annotations

import importlib
from typing import Any


def import_object(spec: str) -> Any:
    """The object that ``"package.module:name"`` names, importing its module now."""
    module, _, name = spec.partition(":")
    return getattr(importlib.import_module(module), name)
