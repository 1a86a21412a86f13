"""No module of the package imports itself back through others, not even for type hints.

Why: a circle makes the import order decide which names exist (a module half
run when the other asks for it), and it ties two modules that should be read
apart into one. The graph is read with ast from the source, so it counts every
import statement, TYPE_CHECKING blocks and function bodies included.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE_DIR = Path(__file__).resolve().parents[1] / "pneumatic_suspension_ros"
PACKAGE = PACKAGE_DIR.name


def module_name(path: Path, root: Path = PACKAGE_DIR) -> str:
    parts = [root.name, *path.relative_to(root).with_suffix("").parts]
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(path: Path, modules: set[str], root: Path = PACKAGE_DIR) -> set[str]:
    """The package's modules `path` imports (a name imported from a package, if a module)."""
    name = module_name(path, root)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                base = f"{base}.{node.module}" if node.module else base
            else:
                base = node.module or ""
            targets = [base] + [f"{base}.{alias.name}" for alias in node.names]
        else:
            continue
        for target in targets:
            # `import a.b.c` runs a, a.b and a.b.c; the innermost module is the edge
            while target and target not in modules:
                target = target.rpartition(".")[0]
            if target and target != name:
                found.add(target)
    return found


def import_graph(root: Path = PACKAGE_DIR) -> dict[str, set[str]]:
    paths = sorted(root.rglob("*.py"))
    modules = {module_name(p, root) for p in paths}
    return {module_name(p, root): imports_of(p, modules, root) for p in paths}


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every strongly connected group of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                found.append(sorted(group))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def _package(tmp_path: Path, files: dict[str, str]) -> Path:
    root = tmp_path / "pkg"
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return root


def test_the_package_has_no_import_cycle() -> None:
    graph = import_graph()
    assert f"{PACKAGE}.nodes.process" in graph and graph[f"{PACKAGE}.nodes.process"], \
        "the graph found no imports of nodes/process.py: the reading is broken"
    assert cycles(graph) == [], "import cycles in the package (each group imports itself)"


def test_a_cycle_through_a_type_checking_import_is_found(tmp_path: Path) -> None:
    root = _package(tmp_path, {
        "__init__.py": "",
        "a.py": "from .b import B\n",
        "b.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .a import A\n",
        "c.py": "from . import a\n",
    })
    assert cycles(import_graph(root)) == [["pkg.a", "pkg.b"]]


@pytest.mark.parametrize("text", [
    "import pkg.sub.y\n",               # absolute, dotted
    "from pkg.sub import y\n",          # a module imported from its package
    "from .sub.y import Y\n",           # relative, one level
    "def f():\n    from .sub import y\n",  # inside a function body
])
def test_each_import_form_is_an_edge(tmp_path: Path, text: str) -> None:
    root = _package(tmp_path, {
        "__init__.py": "", "x.py": text, "sub/__init__.py": "",
        "sub/y.py": "from ..x import X\n",
    })
    assert cycles(import_graph(root)) == [["pkg.sub.y", "pkg.x"]]


def test_an_import_of_a_parent_package_is_not_a_cycle_by_itself(tmp_path: Path) -> None:
    root = _package(tmp_path, {"__init__.py": "", "sub/__init__.py": "",
                               "sub/y.py": "from .. import something\n"})
    assert cycles(import_graph(root)) == []
