"""Imports only go down the layers of chord.layers.LAYERS, and no chord modules import each other in a cycle."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from chord.layers import LAYERS, layer_of

PACKAGE = Path(__file__).resolve().parents[1] / "chord"


def module_name(path: Path) -> str:
    rel = path.relative_to(PACKAGE.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def all_modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def chord_imports(path: Path, modules: dict[str, Path]) -> set[str]:
    """The chord modules a file imports anywhere (module level, inside functions, under TYPE_CHECKING).

    ``from a.b import c`` counts as importing ``a.b.c`` when that is a module, else ``a.b``.
    """
    this = module_name(path)
    package = this if path.name == "__init__.py" else this.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                source = ".".join(base + ([node.module] if node.module else []))
            else:
                source = node.module
            for alias in node.names:
                sub = f"{source}.{alias.name}"
                found.add(sub if sub in modules else source)
    return {m for m in found if m == "chord" or m.startswith("chord.")}


def import_graph() -> dict[str, set[str]]:
    modules = all_modules()
    return {name: chord_imports(path, modules) - {name} for name, path in modules.items()}


def test_every_module_is_in_a_layer():
    for name in all_modules():
        if name != "chord":
            layer_of(name)  # raises for a top-level part missing from LAYERS


def test_imports_only_go_down():
    upward = []
    for name, imported in import_graph().items():
        if name == "chord":
            continue
        for target in imported:
            if target != "chord" and layer_of(target) > layer_of(name):
                upward.append(f"{name} (layer {layer_of(name)}) imports {target} (layer {layer_of(target)})")
    assert sorted(upward) == []


def test_package_root_imports_nothing_of_its_own():
    assert import_graph()["chord"] == set()


def test_no_import_cycles():
    graph = import_graph()
    state: dict[str, int] = {}
    cycles = []

    def visit(node, stack):
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                cycles.append(" -> ".join(stack[stack.index(nxt):] + [nxt]))
            elif nxt in graph and state.get(nxt) is None:
                visit(nxt, stack)
        stack.pop()
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [])
    assert cycles == []


def test_layer_of_names_the_missing_layer():
    assert layer_of("chord.geometry.camera") == 0
    assert layer_of("chord.cli") == len(LAYERS) - 1
    with pytest.raises(ValueError, match="chord.nowhere is in no layer"):
        layer_of("chord.nowhere.x")


def test_the_walker_sees_function_local_and_relative_imports(tmp_path, monkeypatch):
    import tests.test_layers as me

    pkg = tmp_path / "chord"
    (pkg / "data").mkdir(parents=True)
    (pkg / "viz").mkdir()
    for f in ("__init__.py", "data/__init__.py", "viz/__init__.py", "viz/sheet.py"):
        (pkg / f).write_text("")
    (pkg / "data" / "views.py").write_text("def f():\n    from ..viz import sheet\n    import chord.viz\n")
    monkeypatch.setattr(me, "PACKAGE", pkg)
    assert me.import_graph()["chord.data.views"] == {"chord.viz.sheet", "chord.viz"}
