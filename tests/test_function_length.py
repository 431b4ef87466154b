"""No function of the package runs over about 80 lines, outside numba kernels (one loop nest the
compiler sees whole): a long function fails here unless its docstring says why (a paragraph
starting ``Long:``)."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "sgbake"
LIMIT = 80

#: Functions over the limit without a ``Long:`` reason (none: the last ones were split).
KNOWN = {}


def _long_functions():
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        tree = ast.parse(path.read_text())
        rel = path.relative_to(PACKAGE.parent).as_posix()

        def visit(node, prefix=""):
            for child in ast.iter_child_nodes(node):
                if isinstance(child, ast.ClassDef):
                    visit(child, prefix + child.name + ".")
                elif isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    lines = child.end_lineno - child.lineno + 1
                    numba = any("njit" in ast.unparse(d) or "numba" in ast.unparse(d) for d in child.decorator_list)
                    why = "\nLong:" in "\n" + (ast.get_docstring(child) or "")
                    if lines > LIMIT and not numba and not why:
                        out[f"{rel}:{prefix}{child.name}"] = lines
                    visit(child, prefix + child.name + ".")
        visit(tree)
    return out


def test_no_new_long_functions():
    found = _long_functions()
    new = {name: n for name, n in found.items() if name not in KNOWN}
    assert not new, f"functions over {LIMIT} lines (split them, or say why under 'Long:'): {new}"

