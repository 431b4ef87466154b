"""Every sgbake module imports on its own, in a fresh interpreter, and the package's import graph
(module-level imports, read with ``ast``) has no cycle.

A module that imports only because another one ran first, or two modules that need each other
half-initialised, break in an engine or a worker process that imports them in another order; the
graph is checked statically so a cycle is caught even where Python's import order happens to
hide it.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "sgbake"

#: Imports each module named on stdin in a child forked from an interpreter that has imported
#: no sgbake module (only the third-party libraries, so the children do not pay for them
#: each); prints one JSON line per module: null, or the error.
_DRIVER = r"""
import json, os, sys, traceback
import numpy, scipy, numba  # third-party only: nothing of sgbake is in sys.modules
assert not any(m == "sgbake" or m.startswith("sgbake.") for m in sys.modules)
for name in sys.stdin.read().split():
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:
        os.close(r)
        try:
            __import__(name)
            msg = None
        except BaseException:
            msg = traceback.format_exc(limit=-3)
        os.write(w, json.dumps(msg).encode())
        os._exit(0)
    os.close(w)
    with os.fdopen(r) as f:
        out = f.read()
    os.waitpid(pid, 0)
    print(json.dumps([name, json.loads(out) if out else "child died"]))
"""


def _modules() -> dict:
    """Module name -> source path, for every ``.py`` under ``sgbake/`` (``__main__`` is the
    ``python -m sgbake`` script: importing it runs the command line)."""
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        if path.name == "__main__.py":
            continue
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _module_level_imports(tree: ast.Module, name: str, is_package: bool, modules) -> set:
    """sgbake modules a module imports when it is first imported: the import statements at module
    level (also inside module-level ``if``/``try``/``with``), not those inside functions."""
    found = set()
    base = name if is_package else name.rpartition(".")[0]

    def visit(body):
        for node in body:
            if isinstance(node, ast.Import):
                found.update(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    parent = base.rsplit(".", node.level - 1)[0] if node.level > 1 else base
                    module = f"{parent}.{node.module}" if node.module else parent
                else:
                    module = node.module
                for a in node.names:
                    sub = f"{module}.{a.name}"
                    found.add(sub if sub in modules else module)
            elif isinstance(node, (ast.If, ast.Try, ast.With)):
                for field in ("body", "orelse", "finalbody"):
                    visit(getattr(node, field, []) or [])
                for handler in getattr(node, "handlers", []):
                    visit(handler.body)
    visit(tree.body)
    return {m for m in found if m in modules and m != name}


def _graph() -> dict:
    modules = _modules()
    return {name: _module_level_imports(ast.parse(path.read_text()), name, path.name == "__init__.py", modules)
            for name, path in modules.items()}


def _cycle(graph: dict):
    """One cycle of ``graph`` as a list of modules, or None (iterative depth-first search)."""
    state = {}
    for root in sorted(graph):
        if state.get(root):
            continue
        stack = [(root, iter(sorted(graph[root])))]
        path = [root]
        state[root] = 1
        while stack:
            node, children = stack[-1]
            child = next(children, None)
            if child is None:
                state[node] = 2
                stack.pop()
                path.pop()
            elif state.get(child) == 1:
                return path[path.index(child):] + [child]
            elif not state.get(child):
                state[child] = 1
                stack.append((child, iter(sorted(graph[child]))))
                path.append(child)
    return None


def test_cycle_finder_finds_cycles():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b", "c"}, "b": {"c"}, "c": set()}) is None


def test_import_graph_is_acyclic():
    graph = _graph()
    assert len(graph) > 50 and "sgbake.scene.read" in graph
    cycle = _cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_every_module_imports_in_a_fresh_interpreter():
    names = sorted(_modules())
    proc = subprocess.run([sys.executable, "-c", _DRIVER], input="\n".join(names), capture_output=True,
                          text=True, cwd=ROOT, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    results = dict(json.loads(line) for line in proc.stdout.splitlines() if line.startswith("["))
    assert set(results) == set(names)
    failed = {name: error for name, error in results.items() if error is not None}
    assert not failed, "\n".join(f"{name}:\n{error}" for name, error in failed.items())
