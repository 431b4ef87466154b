"""Every option of every ``sgbake`` command is used by a test in tests/cli (hidden aliases too).

The options come from the click objects (:func:`conftest.command_tree`), so a new command or a new
option fails this test until a test uses it. A test *uses* ``--size`` of ``render`` when one
sequence in its source, an argument list ``sgbake("render", ..., "--size", "32x24")`` or a list
display ``["render", ..., "--size", ...]``, names the command and the option as string literals
(``--size=32x24`` counts; module-level lists of strings such as ``TINY`` are expanded where
they are starred in). A helper that passes its ``*args`` on to such a call (``_light(env, *extra)``
calling ``sgbake("light", env, *extra)``) makes its own calls count for that command. A test
decorated ``@every_command`` uses its options for every command.
"""

from __future__ import annotations

import ast
from pathlib import Path

import click

from .conftest import command_tree

HERE = Path(__file__).resolve().parent


def _strings(node, names):
    """The string literals of a sequence node's elements, module-level string lists expanded."""
    out = []
    for el in node:
        if isinstance(el, ast.Constant) and isinstance(el.value, str):
            out.append(el.value)
        elif isinstance(el, ast.Starred) and isinstance(el.value, ast.Name) and el.value.id in names:
            out.extend(names[el.value.id])
        elif isinstance(el, ast.Name) and el.id in names:
            out.extend(names[el.id])
    return out


def _module_lists(tree):
    """Module-level ``NAME = [str, ...]`` (or tuples) of a test file."""
    names = {}
    for node in tree.body:
        if isinstance(node, ast.Assign) and isinstance(node.value, (ast.List, ast.Tuple)):
            values = [e.value for e in node.value.elts if isinstance(e, ast.Constant) and isinstance(e.value, str)]
            if len(values) == len(node.value.elts):
                for target in node.targets:
                    if isinstance(target, ast.Name):
                        names[target.id] = values
    return names


def _command_of(words, tree_names):
    """The command path a sequence starts with (``glsl bundle``), or None."""
    for i, w in enumerate(words):
        if w in tree_names:
            if i + 1 < len(words) and f"{w} {words[i + 1]}" in tree_names:
                return f"{w} {words[i + 1]}"
            return w
    return None


def _helpers(tree, names, tree_names):
    """``{function name: command}`` of a file's helpers: functions that pass their ``*args`` on
    to a call naming a command (directly or through another helper)."""
    helpers: dict = {}
    functions = [fn for fn in ast.walk(tree) if isinstance(fn, ast.FunctionDef) and fn.args.vararg]
    for _ in range(len(functions) + 1):  # helpers of helpers: iterate to a fixed point
        changed = False
        for fn in functions:
            if fn.name in helpers:
                continue
            star = fn.args.vararg.arg
            for call in ast.walk(fn):
                if not isinstance(call, ast.Call):
                    continue
                if not any(isinstance(a, ast.Starred) and isinstance(a.value, ast.Name) and a.value.id == star
                           for a in call.args):
                    continue
                command = _command_of(_strings(call.args, names), tree_names)
                if command is None and isinstance(call.func, ast.Name):
                    command = helpers.get(call.func.id)
                if command is not None:
                    helpers[fn.name] = command
                    changed = True
                    break
        if not changed:
            break
    return helpers


def used_options(paths, commands):
    """``{command: {option spelling, ...}}`` the test sources use; ``"*"`` for every command."""
    tree_names = set(commands) | {c.split()[0] for c in commands}
    used: dict = {}
    for path in paths:
        tree = ast.parse(Path(path).read_text())
        names = _module_lists(tree)
        helpers = _helpers(tree, names, tree_names)
        every = set()
        for fn in ast.walk(tree):
            if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                decos = {d.id if isinstance(d, ast.Name) else getattr(d, "attr", "") for d in fn.decorator_list}
                if "every_command" in decos:
                    every.update(id(n) for n in ast.walk(fn))
        for node in ast.walk(tree):
            if isinstance(node, ast.Call):
                seq = node.args
            elif isinstance(node, (ast.List, ast.Tuple)):
                seq = node.elts
            else:
                continue
            words = _strings(seq, names)
            options = {w.split("=", 1)[0] for w in words if w.startswith("-") and len(w) > 1}
            if not options:
                continue
            command = "*" if id(node) in every else _command_of(words, tree_names)
            if command is None and isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
                command = helpers.get(node.func.id)
            if command is not None:
                used.setdefault(command, set()).update(options)
    return used


def untested_options():
    commands = command_tree()
    used = used_options(sorted(HERE.glob("test_*.py")), commands)
    missing = []
    for name, cmd in sorted(commands.items()):
        seen = used.get(name, set()) | used.get("*", set())
        for param in cmd.params:
            if not isinstance(param, click.Option):
                continue
            spellings = set(param.opts) | set(param.secondary_opts)
            if not spellings & seen:
                missing.append(f"{name} {'/'.join(sorted(spellings))}")
    return missing


def test_every_option_is_used_by_a_test():
    missing = untested_options()
    assert not missing, "options no test in tests/cli uses:\n  " + "\n  ".join(missing)


def test_the_scan_sees_calls_lists_and_expanded_names(tmp_path):
    """The scanner itself, on a small source: what counts as using an option and what does not."""
    src = tmp_path / "test_x.py"
    src.write_text(
        'EXTRA = ["--lobes", "2"]\n'
        'def test_a():\n'
        '    sgbake("render", "x.usda", "--size=32x24", *EXTRA)\n'
        '    args = ["glsl", "bundle", "-D", "A=1"]\n'
        '    other("--not-a-command-list")\n'
        '    _light("env.exr", "--levels", "3")\n'
        '    _turned("env.exr", "--rotate", "90")\n'
        'def _light(env, *extra):\n'
        '    return sgbake("light", env, "--json", *extra)\n'
        'def _turned(env, *extra):\n'
        '    return _light(env, "--lobes", "1", *extra)\n'
        '@every_command\n'
        'def test_b(command):\n'
        '    sgbake(*command.split(), "--json")\n')
    commands = {"render": None, "glsl bundle": None, "glsl path": None, "light": None}
    used = used_options([src], commands)
    assert used["render"] == {"--size", "--lobes"}
    assert used["light"] == {"--json", "--levels", "--rotate", "--lobes"}  # through helpers
    assert used["glsl bundle"] == {"-D"}
    assert used["*"] == {"--json"}
    assert set(used) == {"render", "glsl bundle", "light", "*"}
