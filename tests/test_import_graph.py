"""deepga_cli's import graph, read with `ast`: layers one way, no cycles, no private names across modules.

Layers (STYLE.md): cli -> {engine, reporting} -> {genome, policies, envs} -> errors; policies may read
genome's architecture type, nothing else crosses sideways. Every import counts, at module level or inside
a function (a deferred import is still a dependency), except those under ``if TYPE_CHECKING:``.
"""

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
# Private names allowed across modules, as (importing module, imported module, name): none. Keep it so.
KNOWN_PRIVATE: set = set()

KNOWN_CYCLES: list = []  # none: keep it so


def module_name(path: Path) -> str:
    """'deepga_cli.envs.atari' for deepga_cli/envs/atari/__init__.py, 'deepga_cli.envs.gym' for envs/gym.py."""
    parts = path.relative_to(PKG.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in sorted(PKG.rglob("*.py"))}


def _type_checking_nodes(tree: ast.AST) -> set[int]:
    """ids of the nodes inside ``if TYPE_CHECKING:`` blocks (imports for annotations only)."""
    skip = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            for child in node.body:
                skip.update(id(n) for n in ast.walk(child))
    return skip


def imports(module: str) -> list[tuple[str, str | None]]:
    """(imported deepga_cli module, name or None) for every import in `module`; names that are submodules resolve."""
    tree = ast.parse(MODULES[module].read_text())
    skip = _type_checking_nodes(tree)
    found = []
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            found += [(a.name, None) for a in node.names if a.name.split(".")[0] == "deepga_cli"]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: resolve against this module's package
                package = module if MODULES[module].name == "__init__.py" else module.rpartition(".")[0]
                base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1] + ([base] if base else []))
            if base.split(".")[0] != "deepga_cli":
                continue
            for a in node.names:
                sub = f"{base}.{a.name}"
                found.append((sub, None) if sub in MODULES else (base, a.name))
    return found


def layer(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def graph() -> dict[str, set[str]]:
    return {m: {target for target, _ in imports(m) if target in MODULES and target != m} for m in MODULES}


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan), each sorted."""
    index, low, stack, on_stack, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(edges[v]):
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
                out.append(sorted(component))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


@pytest.mark.parametrize("layer_name", sorted(ALLOWED))
def test_layer_imports_only_what_it_may(layer_name):
    for module in (m for m in MODULES if layer(m) == layer_name):
        bad = {layer(target) for target, _ in imports(module)} - ALLOWED[layer_name] - {"__init__"}  # the version
        assert not bad, f"{module} imports deepga_cli.{sorted(bad)}, against the layering cli -> engine -> ... -> errors"


def test_errors_is_a_leaf():
    assert imports("deepga_cli.errors") == []


def test_no_import_cycle():
    found = [c for c in cycles(graph()) if c not in KNOWN_CYCLES]
    assert not found, "import cycles (each line one cycle's modules): " + "; ".join(" <-> ".join(c) for c in found)


def test_no_private_name_is_imported_from_another_module():
    private = {
        (module, target, name) for module in MODULES for target, name in imports(module)
        if name and name.startswith("_") and not name.startswith("__") and target != module
    }
    assert private <= KNOWN_PRIVATE, f"private names imported across modules: {sorted(private - KNOWN_PRIVATE)}"
    assert not any(layer(m) == "envs" for m, _, _ in KNOWN_PRIVATE)


def test_no_private_attribute_of_another_deepga_module():
    """`from deepga_cli.envs.atari import ale; ale._thing` is the same private import by another spelling."""
    for module in MODULES:
        tree = ast.parse(MODULES[module].read_text())
        aliases = {}
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("deepga_cli"):
                aliases.update({a.asname or a.name: f"{node.module}.{a.name}" for a in node.names
                                if f"{node.module}.{a.name}" in MODULES})
            elif isinstance(node, ast.Import):
                aliases.update({a.asname: a.name for a in node.names if a.asname and a.name in MODULES})
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in aliases
                    and node.attr.startswith("_") and not node.attr.startswith("__")):
                assert False, f"{module} reads {aliases[node.value.id]}.{node.attr}, a private name of another module"


def test_the_checks_would_catch_a_cycle_and_a_private_import():
    """The walkers themselves: a two-module cycle is found, a private name is seen, a submodule resolves."""
    assert cycles({"a": {"b"}, "b": {"a"}, "c": {"a"}}) == [["a", "b"]]
    assert cycles({"a": {"b"}, "b": set()}) == []
    assert ("deepga_cli.envs.base", "check_int") in imports("deepga_cli.envs.gym")  # a function: (module, name)
    assert ("deepga_cli.envs.maze.gym_env", None) in imports("deepga_cli.envs.maze")  # `from pkg import submodule`


def test_no_pickle_in_formats():
    for path in PKG.rglob("*.py"):
        text = path.read_text()
        assert "pickle.load" not in text and "torch.load(" not in text, path
