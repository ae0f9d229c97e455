"""Imports flow one way: cli -> {engine, reporting} -> {genome, policies, envs}; every layer may import errors."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "deepga_cli"
ALLOWED = {
    "genome": {"genome", "errors"},
    "policies": {"policies", "genome", "errors"},
    "envs": {"envs", "errors"},
    "engine": {"engine", "genome", "policies", "envs", "errors"},
    "reporting": {"reporting", "genome", "envs", "errors"},
    "cli": {"cli", "engine", "reporting", "genome", "policies", "envs", "errors"},
}


def deepga_imports(path: Path) -> set[str]:
    """The deepga_cli subpackages a module imports (the first name after deepga_cli)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            names = [node.module] if node.level == 0 else []
        for name in names:
            parts = name.split(".")
            if parts[0] == "deepga_cli":
                found.add(parts[1] if len(parts) > 1 else "__init__")
    return found


@pytest.mark.parametrize("layer", sorted(ALLOWED))
def test_layer_imports_only_what_it_may(layer):
    for path in sorted((PKG / layer).glob("*.py")):
        bad = deepga_imports(path) - ALLOWED[layer] - {"__init__"}  # the version string is everyone's
        assert not bad, f"{path.relative_to(PKG.parent)} imports deepga_cli.{sorted(bad)}, against the layering"


def test_errors_is_a_leaf():
    assert deepga_imports(PKG / "errors.py") == set()


def test_no_pickle_in_formats():
    for path in PKG.rglob("*.py"):
        text = path.read_text()
        assert "pickle.load" not in text and "torch.load(" not in text, path
