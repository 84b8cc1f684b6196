"""The export views (export/formats/registry.py): one list that check_formats, the CLI's
help and docs/labelling.md follow, importing no writer until one is asked for."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

from cornermine.errors import UsageError
from cornermine.export.formats import check_formats
from cornermine.export.formats.registry import FORMAT_NAMES, LABELLING_VIEWS, VIEWS

REPO = Path(__file__).resolve().parents[2]


def test_the_registry_imports_no_writer():
    tree = ast.parse((REPO / "cornermine" / "export" / "formats" / "registry.py").read_text())
    imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    imported |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    assert imported <= {"__future__", "dataclasses"}


def test_every_writer_and_check_resolves():
    import importlib

    for view in VIEWS.values():
        for spec in (view.write, view.check):
            if spec is not None:
                module, _, name = spec.partition(":")
                assert callable(getattr(importlib.import_module(module), name)), spec


def test_check_formats_follows_the_registry():
    assert check_formats(("cvat", "manifest", "cvat")) == ("cvat", "manifest")
    with pytest.raises(UsageError, match="--format must be one of " + ", ".join(FORMAT_NAMES)):
        check_formats(("excel",))


def test_the_help_and_the_docs_name_every_view():
    from typer.testing import CliRunner

    from cornermine.cli.main import app

    res = CliRunner().invoke(app, ["export", "--help"], env={"COLUMNS": "400", "TERM": "dumb"})
    assert " | ".join(LABELLING_VIEWS) in res.output
    documented = re.findall(r"^- `--format ([a-z]+)`", (REPO / "docs" / "labelling.md").read_text(), flags=re.M)
    assert documented == list(LABELLING_VIEWS), "docs/labelling.md lists other views"
