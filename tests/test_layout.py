"""The folders are the layers (issue 11): nothing below imports what is above it."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ("envs", "selfplay.scenarios", "selfplay.teamview", "selfplay.league", "selfplay.analysis")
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
    assert any(layer_of(name) == 4 for name in imported_modules(bad))


def test_the_scenarios_do_not_import_policies():
    for path in sorted((ROOT / "selfplay" / "scenarios").rglob("*.py")):
        names = imported_modules(path)
        assert not [n for n in names if n == "policies" or n.startswith("policies.")], path
