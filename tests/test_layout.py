"""The folders are the layers: nothing below imports what is above it, and no modules import each
other in a circle. ``selfplay.cli`` (the ``selfplay`` command) and ``selfplay.__main__`` sit above the layers."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ("envs", "selfplay.scenarios", "selfplay.teamview", "selfplay.measure", "selfplay.league",
          "selfplay.analysis")
"""Bottom to top. ``policies`` sits beside the team view: it may be imported from layer 2 (the team view) up."""


def layer_of(module: str) -> int | None:
    for index, prefix in reversed(list(enumerate(LAYERS))):
        if module == prefix or module.startswith(prefix + "."):
            return index
    return None


def imported_modules(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
            names.update(f"{node.module}.{alias.name}" for alias in node.names)
    return names


SOURCES = sorted(p for folder in ("envs", "selfplay") for p in (ROOT / folder).rglob("*.py"))
PACKAGES = ("envs", "selfplay", "policies")
TOP = ("selfplay.cli", "selfplay.__main__")
"""Above the layers: they may import any layer, and nothing of the project imports them."""


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_module_imports_a_layer_above_its_own(path):
    module = ".".join(path.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
    own = layer_of(module)
    if own is None:
        return  # the top-level package docstring
    above = sorted(name for name in imported_modules(path) if (layer_of(name) or 0) > own)
    assert not above, f"{module} (layer {own}) imports {above} from above"


def test_the_layer_rule_catches_an_upward_import(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("from selfplay.analysis.replay import record_match\n")
    assert layer_of("selfplay.scenarios.registry") == 1
    assert layer_of("selfplay.teamview.team_env") == 2
    assert any(layer_of(name) == 5 for name in imported_modules(bad))


def test_the_scenarios_do_not_import_policies():
    for path in sorted((ROOT / "selfplay" / "scenarios").rglob("*.py")):
        names = imported_modules(path)
        assert not [n for n in names if n == "policies" or n.startswith("policies.")], path


def test_nothing_imports_the_command_line():
    for path in SOURCES:
        module = ".".join(path.relative_to(ROOT).with_suffix("").parts)
        if module in TOP:
            continue
        names = imported_modules(path)
        assert not [n for n in names if any(n == top or n.startswith(top + ".") for top in TOP)], path


# ------------------------------------------------------------------------------------------ import circles
KNOWN_CIRCLES: frozenset[tuple[str, ...]] = frozenset()
"""Circles left to fix, each from its first module in sorted order. Empty this once they are gone
(``test_every_known_circle_still_exists`` says when)."""


def _module_name(path: Path, root: Path) -> str:
    return ".".join(path.relative_to(root).with_suffix("").parts).removesuffix(".__init__")


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _runtime_imports(tree: ast.AST) -> list[ast.Import | ast.ImportFrom]:
    """Every import statement, at module level or inside a function or class, except under ``if TYPE_CHECKING:``."""
    found: list[ast.Import | ast.ImportFrom] = []
    todo = [tree]
    while todo:
        node = todo.pop()
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            found.append(node)
        type_only = isinstance(node, ast.If) and _is_type_checking(node.test)
        todo.extend(node.orelse if type_only else ast.iter_child_nodes(node))
    return found


def import_graph(root: Path, packages: tuple[str, ...] = PACKAGES) -> dict[str, set[str]]:
    """Module -> the modules of ``packages`` under ``root`` it imports (absolute or relative imports).

    ``from P import name`` is an edge to the module ``P.name`` if there is one, else to ``P``; ``import P.M``
    is an edge to ``P.M`` only (a package's ``__init__`` runs first, but a partly run package is no circle).
    """
    paths = {_module_name(p, root): p for package in packages for p in sorted((root / package).rglob("*.py"))}

    def known(name: str) -> str | None:
        while name and name not in paths:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, set[str]] = {}
    for module, path in paths.items():
        package = module if path.name == "__init__.py" else module.rpartition(".")[0]
        targets: set[str | None] = set()
        for node in _runtime_imports(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                targets.update(known(alias.name) for alias in node.names)
                continue
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                base = ".".join(parts[:len(parts) - node.level + 1] + ([node.module] if node.module else []))
            for alias in node.names:
                child = f"{base}.{alias.name}"
                targets.add(child if child in paths else known(base))
        graph[module] = {t for t in targets if t is not None and t != module}
    return graph


def import_circles(graph: dict[str, set[str]]) -> list[tuple[str, ...]]:
    """Every elementary circle of ``graph``, each as the tuple of its modules from the first in sorted order."""
    circles = []
    for start in sorted(graph):
        path, stack = [start], [iter(sorted(graph[start]))]
        while stack:
            for child in stack[-1]:
                if child == start:
                    circles.append(tuple(path))
                elif child > start and child not in path:
                    path.append(child)
                    stack.append(iter(sorted(graph.get(child, ()))))
                    break
            else:
                stack.pop()
                path.pop()
    return circles


def _show(circle: tuple[str, ...]) -> str:
    return " -> ".join((*circle, circle[0]))


def test_no_import_circles():
    new = [c for c in import_circles(import_graph(ROOT)) if c not in KNOWN_CIRCLES]
    assert not new, "import circles:\n" + "\n".join(map(_show, new))


def test_every_known_circle_still_exists():
    found = set(import_circles(import_graph(ROOT)))
    gone = sorted(KNOWN_CIRCLES - found)
    assert not gone, "fixed, so drop from KNOWN_CIRCLES:\n" + "\n".join(map(_show, gone))


def test_the_circle_detector_catches_circles(tmp_path):
    def write(relative: str, text: str = "") -> None:
        path = tmp_path / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)

    write("pkg/__init__.py", "from pkg.a import thing\n")
    write("pkg/a.py", "import os\nfrom pkg import b\nthing = 1\n")
    write("pkg/b.py", "def late():\n    from .c import other\n")  # a function-level, relative import
    write("pkg/c.py", "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import pkg.sub.d\n"
                      "else:\n    from pkg.sub import d\n")
    write("pkg/sub/__init__.py")
    write("pkg/sub/d.py", "from ..a import thing\n")  # closes a -> b -> c -> sub.d -> a
    write("pkg/e.py", "from pkg import f\n")
    write("pkg/f.py", "from pkg.e import x\n")  # e <-> f
    write("pkg/g.py", "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from pkg.a import thing\n")
    graph = import_graph(tmp_path, ("pkg",))
    assert graph["pkg"] == {"pkg.a"} and graph["pkg.b"] == {"pkg.c"} and graph["pkg.c"] == {"pkg.sub.d"}
    assert graph["pkg.g"] == set()  # a type-only import runs nothing
    assert import_circles(graph) == [("pkg.a", "pkg.b", "pkg.c", "pkg.sub.d"), ("pkg.e", "pkg.f")]
    write("pkg/f.py", "x = 1\n")
    assert import_circles(import_graph(tmp_path, ("pkg",))) == [("pkg.a", "pkg.b", "pkg.c", "pkg.sub.d")]
