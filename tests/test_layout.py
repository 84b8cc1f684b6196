"""The layout rules the code keeps: docs/architecture.md's table matches the tree, no import
circle (every import counted: top-level, lazy and type-only), every import follows the layers
of pyproject.toml's import-linter contract (the check ``lint-imports`` runs, here in the
suite), at most 7 modules at the package root, the CLI reaches the library only through the
API and a few types, and no module reaches into another module's private names."""

from __future__ import annotations

import ast
import re
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "cornermine"
ARCHITECTURE = REPO / "docs" / "architecture.md"
PYPROJECT = REPO / "pyproject.toml"
ROOT_MODULE_LIMIT = 7
CLI_INTERNAL_LIMIT = 5


def _rooms() -> dict[str, str]:
    text = ARCHITECTURE.read_text()
    table = text.split("| room | what it does |", 1)[1].split("\n\n", 1)[0]
    rooms = {}
    for row in table.splitlines()[2:]:
        first, rest = row.strip("|").split("|", 1)
        for name in re.findall(r"`([^`]+)`", first):
            rooms[name] = rest
    return rooms


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {_module_name(p): p for p in PACKAGE.rglob("*.py")}


def _imported(module: str, path: Path, node: ast.ImportFrom | ast.Import) -> list[str]:
    """The cornermine modules one import statement names (a name that is a submodule counts
    as that submodule)."""
    if isinstance(node, ast.Import):
        names = [a.name for a in node.names]
    else:
        base = node.module or ""
        if node.level:
            parts = module.split(".")[: len(module.split(".")) - node.level + (path.name == "__init__.py")]
            base = ".".join(parts + ([node.module] if node.module else []))
        names = [f"{base}.{a.name}" if f"{base}.{a.name}" in MODULES else base for a in node.names]
    found = []
    for name in names:
        while name and name not in MODULES:
            name = name.rpartition(".")[0]
        if name and name != module:
            found.append(name)
    return found


def import_graph() -> dict[str, set[str]]:
    """module -> the cornermine modules it imports anywhere (also inside functions and
    ``if TYPE_CHECKING:``)."""
    graph = {}
    for module, path in MODULES.items():
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                deps.update(_imported(module, path, node))
        graph[module] = deps
    return graph


def import_circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on_stack, circles = {}, {}, [], set(), []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                circles.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return circles


def test_the_circle_finder_finds_a_circle():
    assert import_circles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert import_circles({"a": {"b"}, "b": set()}) == []


def test_no_import_circle():
    circles = import_circles(import_graph())
    assert not circles, "import circles: " + "; ".join(" <-> ".join(c) for c in circles)


def contract_layers() -> list[list[str]]:
    """The layers of pyproject.toml's import-linter ``layers`` contract, top first, each a
    list of its rooms (``a | b``: independent rooms of one layer)."""
    config = tomllib.loads(PYPROJECT.read_text())["tool"]["importlinter"]
    (contract,) = [c for c in config["contracts"] if c["type"] == "layers"]
    return [[room.strip() for room in re.split(r"[|:]", layer)] for layer in contract["layers"]]


def layer_crossings(graph: dict[str, set[str]], layers: list[list[str]]) -> list[str]:
    """Each import against ``layers``: a module importing from a layer above its own, or
    from another room of its own layer."""
    def room(module: str) -> tuple[int, str] | None:
        for i, rooms in enumerate(layers):
            for r in rooms:
                if module == r or module.startswith(r + "."):
                    return i, r
        return None

    found = []
    for module, deps in sorted(graph.items()):
        here = room(module)
        for dep in sorted(deps):
            there = room(dep)
            if here is None or there is None or here[1] == there[1]:
                continue
            if there[0] <= here[0]:
                found.append(f"{module} -> {dep}")
    return found


def test_the_layer_check_finds_a_crossing():
    layers = [["p.top"], ["p.mid_a", "p.mid_b"], ["p.low"]]
    graph = {"p.top.x": {"p.low.y"}, "p.low.y": {"p.mid_a"}, "p.mid_a": {"p.mid_b.z"},
             "p.mid_b.z": {"p.low.y"}}
    assert layer_crossings(graph, layers) == ["p.low.y -> p.mid_a", "p.mid_a -> p.mid_b.z"]


def test_imports_follow_the_layers():
    crossings = layer_crossings(import_graph(), contract_layers())
    assert not crossings, "imports against pyproject.toml's layers:\n" + "\n".join(crossings)


def test_every_room_has_a_layer():
    rooms = {r for layer in contract_layers() for r in layer}
    homeless = sorted(m for m in MODULES if m.count(".") and not any(
        m == r or m.startswith(r + ".") for r in rooms) and m != "cornermine.__main__")
    assert not homeless, f"pyproject.toml's layers do not place {homeless}"


def test_architecture_states_the_layers():
    text = ARCHITECTURE.read_text()
    table = text.split("| layer | rooms | why there |", 1)[1].split("\n\n", 1)[0]
    stated = [["cornermine." + r for r in re.findall(r"`([^`]+)`", row.split("|")[2])]
              for row in table.splitlines()[2:]]
    assert stated == contract_layers(), "docs/architecture.md's layers differ from pyproject.toml's"


def test_at_most_seven_modules_at_the_package_root():
    root = sorted(p.name for p in PACKAGE.glob("*.py") if p.name not in ("__init__.py", "__main__.py"))
    assert len(root) <= ROOT_MODULE_LIMIT, root


def test_the_cli_imports_only_the_api_and_the_types_it_takes():
    graph = import_graph()
    reached = {d for m, deps in graph.items() if m.startswith("cornermine.cli")
               for d in deps if not d.startswith("cornermine.cli")}
    assert "cornermine.api" in reached
    assert len(reached) <= CLI_INTERNAL_LIMIT, sorted(reached)


def test_architecture_table_matches_the_tree():
    rooms = _rooms()
    listed = set(rooms)
    tree = {p.name for p in PACKAGE.glob("*.py") if p.name not in ("__init__.py", "__main__.py")}
    tree |= {p.name + "/" for p in PACKAGE.iterdir() if (p / "__init__.py").is_file()}
    assert listed == tree, f"docs/architecture.md lists {sorted(listed - tree)} that do not exist; " \
                           f"the tree has {sorted(tree - listed)} that it does not list"
    for package in sorted(n for n in tree if n.endswith("/") and n != "cli/"):
        folder = PACKAGE / package
        modules = {p.stem for p in folder.glob("*.py") if p.stem != "__init__"}
        modules |= {p.name + "/" for p in folder.iterdir() if (p / "__init__.py").is_file()}
        named = set(re.findall(r"`([^`]+)`", rooms[package]))
        assert modules <= named, f"{package}: docs/architecture.md does not name {sorted(modules - named)}"


def test_every_package_says_what_it_offers():
    for init in sorted(PACKAGE.rglob("__init__.py")):
        doc = ast.get_docstring(ast.parse(init.read_text()))
        assert doc and "TODO" not in doc, f"{init.relative_to(REPO)} has no docstring"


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
