"""The import layering of docs/architecture.md, checked on the source text.

``sim`` and ``pomdp`` import nothing else of the package; ``rl`` only ``sim``; ``arch`` joins
``sim``, ``pomdp`` and ``rl``; ``experiments`` uses ``arch`` (and what it builds on); ``cli``
sits on top. ``twolayer.errors`` and ``twolayer.stamps`` are leaves (they import nothing)
that every layer may use; ``twolayer.outdir`` (output folders and files) uses only them and
serves ``arch`` and above.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "twolayer"

LEAVES = {"errors", "stamps"}
"""Modules that import nothing of the package and that every layer may use."""

ALLOWED: dict[str, set[str]] = {
    "errors": set(),
    "stamps": set(),
    "outdir": {*LEAVES},
    "sim": {*LEAVES},
    "pomdp": {*LEAVES},
    "rl": {*LEAVES, "sim"},
    "arch": {*LEAVES, "outdir", "sim", "pomdp", "rl"},
    "experiments": {*LEAVES, "outdir", "sim", "pomdp", "rl", "arch"},
    "cli": {*LEAVES, "outdir", "sim", "pomdp", "rl", "arch", "experiments", "__init__"},
}


def _layer(path: Path) -> str:
    rel = path.relative_to(SRC)
    return rel.parts[0].removesuffix(".py")


def _imported_layers(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    found: set[str] = set()
    for node in ast.walk(tree):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
            if node.module == "twolayer":
                names = [
                    f"twolayer.{alias.name}" if (SRC / alias.name).exists() else "twolayer"
                    for alias in node.names
                ]
        for name in names:
            parts = name.split(".")
            if parts[0] == "twolayer":
                found.add(parts[1] if len(parts) > 1 else "__init__")
    return found


SOURCES = sorted(p for p in SRC.rglob("*.py") if _layer(p) in ALLOWED)


def test_every_module_belongs_to_a_known_layer() -> None:
    stray = [
        p
        for p in SRC.rglob("*.py")
        if _layer(p) not in ALLOWED and p.name not in {"__init__.py", "__main__.py"}
    ]
    assert not stray, f"modules outside the layers: {stray}"


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(SRC)))
def test_module_imports_only_lower_layers(path: Path) -> None:
    layer = _layer(path)
    bad = _imported_layers(path) - ALLOWED[layer] - {layer}
    assert not bad, f"{path.relative_to(SRC)} ({layer}) imports {sorted(bad)}"
