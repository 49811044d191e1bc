"""The package's modules import one way, say why an import waits, and keep private names private.

- No import cycle, counting imports made inside functions. An import inside a function hides a
  cycle from Python's start-up (the cycle only bites when the function first runs, in whatever
  order), so the graph here is built from every ``import`` and ``from ... import`` statement
  anywhere in a module, resolved like Python resolves them. A package's ``__init__`` counts as a
  module of its own; ``from .x import y`` is an edge to the submodule ``x.y`` when that is a
  module, else to ``x``.
- An import made inside a function carries its reason on its own line, ``# deferred: <why>``
  (start-up of ``chaincal --help`` / ``run``, a heavy library only one command needs, ...). An
  import that only dodged a cycle has no reason to give: it moves to the top of its module.
- No private (underscore) name of the package crosses a module: neither ``from .x import _y``
  nor ``x._y`` on an imported module. What is shared has a public name.
"""

from __future__ import annotations

import ast
import re
import shutil
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "backend"


def _module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imported_module(node: ast.ImportFrom, name: str, is_pkg: bool) -> str:
    """The absolute module a ``from ... import`` in module ``name`` imports from."""
    if not node.level:
        return node.module or ""
    base = (name if is_pkg else name.rpartition(".")[0]).split(".")
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def import_graph(root: Path, package: str = "chaincal") -> dict[str, set[str]]:
    """Edges module -> modules of ``package`` it imports (anywhere in its source)."""
    files = {_module_name(p, root): p for p in (root / package).rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in files.items():
        is_pkg = path.name == "__init__.py"
        edges: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                mod = imported_module(node, name, is_pkg)
                targets = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in files else mod
                           for a in node.names]
            # ``import a.b.c`` also runs a and a.b: the nearest known module is the edge
            for t in targets:
                while t and t not in files:
                    t = t.rpartition(".")[0]
                if t and t != name:
                    edges.add(t)
        graph[name] = edges
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    for start in graph:
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                elif w in on_stack:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 1:
                    found.append(sorted(comp))
    return found


def _describe(graph: dict[str, set[str]], comp: list[str]) -> str:
    inside = set(comp)
    return "; ".join(f"{m} -> {', '.join(sorted(graph[m] & inside))}" for m in comp)


def test_no_import_cycle_in_the_package():
    graph = import_graph(ROOT)
    assert len(graph) > 50  # the whole package was read
    found = cycles(graph)
    assert not found, "import cycles: " + " | ".join(_describe(graph, c) for c in found)


def test_the_cycle_test_finds_a_cycle_made_inside_a_function(tmp_path):
    root = tmp_path / "backend"
    shutil.copytree(ROOT / "chaincal", root / "chaincal",
                    ignore=shutil.ignore_patterns("static", "__pycache__"))
    assert not cycles(import_graph(root))
    db = root / "chaincal" / "service" / "db.py"
    db.write_text(db.read_text() + "\n\ndef _late():\n    from .maintenance import backup\n")
    found = cycles(import_graph(root))
    assert found and {"chaincal.service.db", "chaincal.service.maintenance"} <= set(found[0])


def test_the_graph_resolves_relative_and_submodule_imports(tmp_path):
    pkg = tmp_path / "chaincal"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from .sub import b\n")
    (pkg / "sub" / "__init__.py").write_text("from .. import a\n")
    (pkg / "sub" / "b.py").write_text("import chaincal.sub\n")
    graph = import_graph(tmp_path)
    assert graph["chaincal.a"] == {"chaincal.sub.b"}
    assert graph["chaincal.sub"] == {"chaincal.a"}
    assert graph["chaincal.sub.b"] == {"chaincal.sub"}
    assert cycles(graph) == [["chaincal.a", "chaincal.sub", "chaincal.sub.b"]]


# -- imports inside functions say why ------------------------------------------------------------

DEFERRED = re.compile(r"#\s*deferred:\s*\S")


def unexplained_function_imports(root: Path, package: str = "chaincal") -> list[str]:
    """``path:line: statement`` of every import inside a function without ``# deferred: <why>``.

    The reason may sit on any line of a statement that spans several lines (a parenthesised
    ``from x import (...)``); nested functions and methods count like functions.
    """
    found: list[str] = []
    for path in sorted((root / package).rglob("*.py")):
        lines = path.read_text(encoding="utf-8").splitlines()
        tree = ast.parse("\n".join(lines))
        for fn in ast.walk(tree):
            if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            for node in ast.walk(fn):
                if isinstance(node, (ast.Import, ast.ImportFrom)):
                    text = lines[node.lineno - 1:node.end_lineno]
                    if not any(DEFERRED.search(t) for t in text):
                        found.append(f"{path.relative_to(root)}:{node.lineno}: {text[0].strip()}")
    return sorted(set(found))


def test_every_import_inside_a_function_says_why():
    found = unexplained_function_imports(ROOT)
    assert not found, (f"{len(found)} imports inside functions without '# deferred: <why>' on their "
                       "line (move an import that only dodged a cycle to the top of its module):\n"
                       + "\n".join(found))


def test_the_reason_test_finds_an_unexplained_import(tmp_path):
    pkg = tmp_path / "chaincal"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "ok.py").write_text(
        "def f():\n"
        "    import json  # deferred: only the export needs it\n"
        "    from os import (  # deferred: a reason on the first line of a long import\n"
        "        path, sep)\n"
        "    return json, path, sep\n")
    assert unexplained_function_imports(tmp_path) == []
    (pkg / "bad.py").write_text(
        "import os\n\n\n"
        "class A:\n"
        "    def m(self):\n"
        "        def inner():\n"
        "            from . import ok  # a comment that is no reason\n"
        "        import sys  # deferred:\n"
        "        return inner, sys\n")
    assert unexplained_function_imports(tmp_path) == [
        "chaincal/bad.py:7: from . import ok  # a comment that is no reason",
        "chaincal/bad.py:8: import sys  # deferred:",
    ]


# -- private names stay in their module -----------------------------------------------------------

def _private(name: str) -> bool:
    return name.startswith("_") and not name.startswith("__")


def private_names_crossing(root: Path, package: str = "chaincal") -> list[str]:
    """``path:line: what`` for every private name of ``package`` used from another module.

    Two ways a private name crosses: ``from <package module> import _name`` (also as a re-export
    in a package's ``__init__``), and ``mod._name`` where ``mod`` was bound by importing a module
    of the package (``from . import x``, ``import chaincal.x as x``). Private names of other
    libraries are not this test's business.
    """
    files = {_module_name(p, root): p for p in (root / package).rglob("*.py")}
    found: list[str] = []
    for name, path in sorted(files.items()):
        is_pkg = path.name == "__init__.py"
        tree = ast.parse(path.read_text(encoding="utf-8"))
        modules: set[str] = set()  # local names bound to modules of the package
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                mod = imported_module(node, name, is_pkg)
                if mod != package and not mod.startswith(package + "."):
                    continue
                for a in node.names:
                    if _private(a.name):
                        found.append(f"{path.relative_to(root)}:{node.lineno}: from {mod} import {a.name}")
                    elif f"{mod}.{a.name}" in files:
                        modules.add(a.asname or a.name)
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if a.name == package or a.name.startswith(package + "."):
                        modules.add(a.asname or a.name.split(".")[0])
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and _private(node.attr)
                    and isinstance(node.value, ast.Name) and node.value.id in modules):
                found.append(f"{path.relative_to(root)}:{node.lineno}: {node.value.id}.{node.attr}")
    return sorted(set(found))


def test_no_private_name_crosses_a_module():
    found = private_names_crossing(ROOT)
    assert not found, ("private names used from another module (give what is shared a public "
                       "name, or keep it in its module):\n" + "\n".join(found))


def test_the_private_name_test_finds_a_crossing(tmp_path):
    pkg = tmp_path / "chaincal"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("import numpy._core\n\n_helper = 1\nshared = 2\n\n\n"
                              "def f():\n    return _helper, numpy._core\n")
    (pkg / "sub" / "__init__.py").write_text("from ..a import _helper, shared  # noqa: F401\n")
    (pkg / "sub" / "b.py").write_text("from .. import a\nfrom chaincal.a import __doc__\n\n"
                                      "print(a.shared, a._helper)\n")
    assert private_names_crossing(tmp_path) == [
        "chaincal/sub/__init__.py:1: from chaincal.a import _helper",
        "chaincal/sub/b.py:4: a._helper",
    ]
