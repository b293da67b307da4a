"""The dependency rules of docs/design.md §1, checked on the source (tools/import_graph.py)."""
from __future__ import annotations

import ast
import re
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tools"))
import import_graph  # noqa: E402


def test_no_import_cycle():
    """No two modules import each other, directly or round a loop, counting imports inside functions."""
    edges, _ = import_graph.graph()
    assert import_graph.cycles(edges) == []


def test_imports_inside_functions_only_load_engines_lazily():
    _, lazy = import_graph.graph()
    assert lazy == [], "\n".join(f"{m}:{line} imports {t}" for m, line, t in lazy)


def test_the_mathematics_depends_on_nothing_above_it():
    """reduction/ imports only reduction/ (and numpy, scipy, numba), and names no other package in a string
    (no "module:function" pointers resolved at run time)."""
    edges, _ = import_graph.graph()
    for m, targets in edges.items():
        if m.startswith("redham.reduction"):
            assert all(t.startswith("redham.reduction") for t in targets), (m, targets)
    names = re.compile(r"redham\.(engines|scenarios|harness|reports)|\b(engines|scenarios|harness|reports)\.\w+:\w+")
    for f in sorted((REPO / "reduction").glob("*.py")):
        tree = ast.parse(f.read_text(encoding="utf-8"))
        docstrings = {id(n.body[0].value) for n in ast.walk(tree)
                      if isinstance(getattr(n, "body", None), list) and n.body and isinstance(n.body[0], ast.Expr)}
        for node in ast.walk(tree):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docstrings:
                assert not names.search(node.value), f"{f.name}: {node.value!r}"


def test_engines_depend_only_on_the_mathematics():
    edges, _ = import_graph.graph()
    for m, targets in edges.items():
        if m.startswith("redham.engines"):
            assert all(t.startswith(("redham.engines", "redham.reduction")) for t in targets), (m, targets)


def test_the_graph_sees_a_cycle_and_a_hidden_import(tmp_path, monkeypatch):
    """The checker itself: a cycle through a function-level import is found."""
    pkg = tmp_path / "harness"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from .b import x\n")
    (pkg / "b.py").write_text("x = 1\ndef f():\n    from .a import x\n")
    monkeypatch.setattr(import_graph, "REPO", tmp_path)
    monkeypatch.setattr(import_graph, "PACKAGES", {"redham.harness": "harness"})
    edges, lazy = import_graph.graph()
    assert import_graph.cycles(edges) == [["redham.harness.a", "redham.harness.b"]]
    assert lazy == [("redham.harness.b", 3, "redham.harness.a")]
