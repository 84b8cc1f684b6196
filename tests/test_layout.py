"""The layout rules the code keeps: the README's module map matches the tree, and no module
reaches into another module's private names."""

from __future__ import annotations

import ast
import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "cornermine"


def _rooms_in_readme() -> dict[str, str]:
    text = (REPO / "README.md").read_text()
    table = text.split("| room | what it does |", 1)[1].split("\n\n", 1)[0]
    rooms = {}
    for row in table.splitlines()[2:]:
        first, rest = row.strip("|").split("|", 1)
        for name in re.findall(r"`([^`]+)`", first):
            rooms[name] = rest
    return rooms


def test_readme_module_table_matches_the_tree():
    rooms = _rooms_in_readme()
    listed = set(rooms)
    tree = {p.name for p in PACKAGE.glob("*.py") if p.name not in ("__init__.py", "__main__.py")}
    tree |= {p.name + "/" for p in PACKAGE.iterdir() if (p / "__init__.py").is_file()}
    assert listed == tree, f"README lists {sorted(listed - tree)} that do not exist; " \
                           f"the tree has {sorted(tree - listed)} that the README does not list"
    for package in ("export", "report", "evaluation", "training"):
        modules = {p.stem for p in (PACKAGE / package).glob("*.py") if p.stem != "__init__"}
        modules |= {p.name + "/" for p in (PACKAGE / package).iterdir() if (p / "__init__.py").is_file()}
        named = set(re.findall(r"`([^`]+)`", rooms[package + "/"]))
        assert modules <= named, f"{package}/: the README does not name {sorted(modules - named)}"


def _private_uses(path: Path) -> list[str]:
    tree = ast.parse(path.read_text())
    modules = set()
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            for a in node.names:
                if a.name.startswith("_") and not a.name.startswith("__"):
                    found.append(f"{path.relative_to(REPO)}:{node.lineno} imports {a.name}")
                modules.add(a.asname or a.name)
        elif isinstance(node, ast.Import):
            modules |= {(a.asname or a.name).split(".")[0] for a in node.names}
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and node.attr.startswith("_")
                and not node.attr.startswith("__") and isinstance(node.value, ast.Name)
                and node.value.id in modules):
            found.append(f"{path.relative_to(REPO)}:{node.lineno} uses {node.value.id}.{node.attr}")
    return found


def test_no_module_uses_another_modules_private_names():
    found = [f for p in sorted(PACKAGE.rglob("*.py")) for f in _private_uses(p)]
    assert not found, "\n".join(found)


def test_every_exception_lives_in_errors_py():
    for p in sorted(PACKAGE.rglob("*.py")):
        if p.name == "errors.py":
            continue
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.ClassDef):
                bases = {getattr(b, "id", getattr(b, "attr", "")) for b in node.bases}
                assert not any(b.endswith(("Error", "Exception", "Failure")) for b in bases), \
                    f"{p.relative_to(REPO)}: exception {node.name} belongs in cornermine/errors.py"
