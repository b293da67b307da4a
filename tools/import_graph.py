"""redham's module import graph: cycles, and imports made inside functions.

    python tools/import_graph.py            print both; exit 1 if there is a cycle

Every ``import`` and ``from ... import`` of a redham module is an edge, at
module level or inside a function alike (a function-level import hides a
cycle from the interpreter, not from this graph).  Modules are named as
installed (``redham.harness.runner``); the folders map to them as in
pyproject.toml.
"""
from __future__ import annotations

import ast
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGES = {"redham": "redham", "redham.reduction": "reduction", "redham.engines": "engines",
            "redham.scenarios": "scenarios", "redham.harness": "harness", "redham.reports": "reports"}
#: Imports that may stay inside functions: engines loaded lazily (an engine that is not installed
#: must not break an import), and the optional Dask executor.
LAZY_OK = ("pydrake", "pybullet", "pybullet_data", "mujoco", "dartpy", "dask", "distributed", "redham.api",
           "playwright", "numba")


def modules() -> dict[str, Path]:
    out = {}
    for pkg, folder in PACKAGES.items():
        for f in sorted((REPO / folder).glob("*.py")):
            out[pkg if f.stem == "__init__" else f"{pkg}.{f.stem}"] = f
    return out


def _resolve(mod: str, is_pkg: bool, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    base = mod.split(".") if is_pkg else mod.split(".")[:-1]
    base = base[:len(base) - node.level + 1]
    return ".".join(base + ([node.module] if node.module else []))


def imports(mod: str, path: Path, known: set[str]) -> list[tuple[str, int, bool]]:
    """(imported module, line, inside a function) of every import in ``path``."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    is_pkg = path.stem == "__init__"
    found = []

    def visit(node, in_function):
        for child in ast.iter_child_nodes(node):
            inner = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, ast.Import):
                found.extend((a.name, child.lineno, in_function) for a in child.names)
            elif isinstance(child, ast.ImportFrom):
                target = _resolve(mod, is_pkg, child)
                for a in child.names:            # `from pkg import module` imports the module
                    sub = f"{target}.{a.name}"
                    found.append((sub if sub in known else target, child.lineno, in_function))
            visit(child, inner)

    visit(tree, False)
    return found


def graph() -> tuple[dict[str, set[str]], list[tuple[str, int, str]]]:
    mods = modules()
    known = set(mods)
    edges, lazy = {m: set() for m in mods}, []
    for m, path in mods.items():
        for target, line, in_function in imports(m, path, known):
            hit = next((k for k in sorted(known, key=len, reverse=True)
                        if target == k or target.startswith(k + ".")), None)
            if hit and hit != m:
                edges[m].add(hit)
            if in_function and not target.startswith(LAZY_OK) and target != "__future__":
                lazy.append((m, line, target))
    return edges, lazy


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out, n = {}, {}, [], set(), [], [0]

    def strong(v):
        index[v] = low[v] = n[0]
        n[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges[v]:
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    sys.setrecursionlimit(10000)
    for v in sorted(edges):
        if v not in index:
            strong(v)
    return out


def main() -> int:
    edges, lazy = graph()
    found = cycles(edges)
    print(f"{len(edges)} modules, {sum(map(len, edges.values()))} import edges")
    print(f"import cycles: {len(found)}")
    for c in found:
        print("  " + " <-> ".join(c))
    print(f"imports inside functions (other than lazily loaded engines): {len(lazy)}")
    for m, line, target in lazy:
        print(f"  {m}:{line} imports {target}")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
