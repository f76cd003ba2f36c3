"""The package's layout: modules small enough to read in one sitting, and dependencies that
go one way (no import cycle at run time, no module importing the package that holds it)."""

from __future__ import annotations

import ast
import pathlib

import pytest

PACKAGE = pathlib.Path(__file__).resolve().parent.parent / "rehab_app"
MAX_LINES = 400


def _modules() -> dict[str, pathlib.Path]:
    modules = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        modules[name] = path
    return modules


def _run_time_imports(name: str, path: pathlib.Path, modules: dict[str, pathlib.Path]) -> set[str]:
    """The package's modules ``name`` imports when it runs (at the top or inside a
    function), without those under ``if TYPE_CHECKING:`` (annotations only)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    typing_only = {
        id(node)
        for block in ast.walk(tree)
        if isinstance(block, ast.If) and "TYPE_CHECKING" in ast.unparse(block.test)
        for node in ast.walk(block)
    }
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if id(node) in typing_only:
            continue
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names if alias.name in modules)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join([*base, *([node.module] if node.module else [])])
            else:
                module = node.module or ""
            for alias in node.names:
                if f"{module}.{alias.name}" in modules:
                    found.add(f"{module}.{alias.name}")
                elif module in modules:
                    found.add(module)
    found.discard(name)
    return found


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {name: _run_time_imports(name, path, modules) for name, path in modules.items()}


def test_no_module_is_longer_than_can_be_read_in_one_sitting():
    long = {name: n for name, path in _modules().items()
            if (n := len(path.read_text().splitlines())) > MAX_LINES}
    assert long == {}, f"modules over {MAX_LINES} lines: {long}"


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The groups of modules that import each other (Tarjan's strongly connected
    components of more than one module)."""
    cycles = []
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while (w := stack.pop()) != v:
                component.append(w)
            if component:
                cycles.append(sorted([v, *component]))

    for v in graph:
        if v not in index:
            visit(v)
    return cycles


def test_no_import_cycle():
    assert _cycles(_graph()) == []


def test_a_cycle_through_several_modules_is_found():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a", "d"}, "d": set(), "e": {"d"}}
    assert _cycles(graph) == [["a", "b", "c"]]


def test_no_module_imports_the_package_that_holds_it():
    upward = [(name, dep) for name, deps in _graph().items() for dep in deps
              if name.startswith(dep + ".") and not name.endswith(".__main__")]
    assert upward == []


@pytest.mark.parametrize("source, expected", [
    ("import rehab_app.b\n", {"rehab_app.b"}),
    ("from rehab_app import b\n", {"rehab_app.b"}),
    ("from . import b\n", {"rehab_app.b"}),
    ("def f():\n    from rehab_app.b import thing\n", {"rehab_app.b"}),
    ("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from rehab_app.b import X\n",
     set()),
])
def test_the_import_reader_sees_run_time_imports_only(tmp_path, source, expected):
    path = tmp_path / "a.py"
    path.write_text(source)
    modules = {"rehab_app": tmp_path / "__init__.py", "rehab_app.a": path,
               "rehab_app.b": tmp_path / "b.py"}
    assert _run_time_imports("rehab_app.a", path, modules) == expected
