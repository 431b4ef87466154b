"""Resolve ``#include "..."`` in the GLSL runtime and write single-file bundles per GLSL profile.

GLSL has no standard include: Mesa rejects ``GL_GOOGLE_include_directive``, and engines each have
their own mechanism. The runtime files (``runtime_glsl/``) therefore use plain
``#include "sgbake/sg.glsl"`` lines, with paths relative to the runtime root, and this module
inlines them:

* include-once by resolved path (the files also carry ``#ifndef SGBAKE_<NAME>_GLSL`` guards, so a
  bundle stays correct when an engine's own resolver includes a file twice);
* a cycle (``a`` includes ``b`` includes ``a``) is an error naming the chain, not an endless loop;
* include paths are looked up under the runtime root, then beside the including file;
* a missing include is an error naming the including file and line;
* every output line remembers the file and line it came from (:class:`Bundle`), so compile logs
  can be mapped back to the runtime sources.

Profiles and their headers:

=========  ==========================================================================
``330``    ``#version 330 core``
``450``    ``#version 450 core``
``es300``  ``#version 300 es`` and ``precision highp`` for float, int and the samplers
           the runtime uses (ES has no default precision for ``sampler2DArray``/``sampler3D``)
=========  ==========================================================================
"""

from __future__ import annotations

import importlib.resources
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

from sgbake.errors import InputError, UsageError

PROFILES = ("330", "450", "es300")

#: ``#version`` header and precision statements of each profile.
HEADERS = {
    "330": "#version 330 core\n",
    "450": "#version 450 core\n",
    "es300": ("#version 300 es\n"
              "precision highp float;\n"
              "precision highp int;\n"
              "precision highp sampler2D;\n"
              "precision highp sampler2DArray;\n"
              "precision highp samplerCube;\n"
              "precision highp sampler3D;\n"),
}

#: The aggregator that includes the whole runtime.
DEFAULT_ENTRY = "sgbake.glsl"

_INCLUDE = re.compile(r'^\s*#\s*include\s+(?:"([^"]*)"|<([^>]*)>)\s*(//.*)?$')
_VERSION = re.compile(r"^\s*#\s*version\b")


def runtime_root() -> Path:
    """Directory of the GLSL runtime (``runtime_glsl/``), the root of every include path.

    Found through :mod:`importlib.resources` (``sgbake/_data/runtime_glsl`` is a link to the
    top-level ``runtime_glsl/`` in a checkout and a copy in an installed wheel).
    """
    root = Path(os.fspath(importlib.resources.files("sgbake") / "_data" / "runtime_glsl"))
    return root.resolve()


@dataclass
class Bundle:
    """A resolved source: ``text`` and, for each of its lines, the ``(file, line)`` it came from.

    ``origins[i]`` belongs to line ``i + 1`` of ``text``; generated lines (headers, defines) have
    ``("<generated>", n)``.
    """

    text: str = ""
    origins: list = field(default_factory=list)
    files: list = field(default_factory=list)

    def add(self, lines, origin_file: str, first_line: int = 1):
        for k, line in enumerate(lines):
            self.text += line if line.endswith("\n") else line + "\n"
            self.origins.append((origin_file, first_line + k))

    def origin(self, line: int):
        """``(file, line)`` of 1-based output line ``line``, or ``None`` when out of range."""
        if 1 <= line <= len(self.origins):
            return self.origins[line - 1]
        return None


def _display(path: Path, root: Path) -> str:
    try:
        return path.relative_to(root).as_posix()
    except ValueError:
        return str(path)


def _inside(path: Path, folder: Path) -> bool:
    try:
        path.relative_to(folder)
    except ValueError:
        return False
    return True


def _include_target(target: str, number: int, path: Path, root: Path) -> Path:
    """The file ``#include "target"`` of ``path`` (at ``number``) names: under the runtime root,
    else beside the including file; never an absolute path nor one that ``..`` or a link takes
    outside both folders (a bundle must not copy ``/etc/passwd`` into a shader)."""
    if Path(target).is_absolute():
        raise InputError(f"line {number}: absolute include path {target!r} (include files by a path "
                         "under the runtime root or beside the including file)", path=path)
    # The runtime root first (runtime files include each other that way), then the including
    # file's own folder (a user's shader beside its own helpers).
    for folder in (root, path.parent):
        candidate = (folder / target).resolve()
        if not _inside(candidate, folder.resolve()):
            raise InputError(f"line {number}: include {target!r} leaves {folder} (resolves to "
                             f"{candidate})", path=path)
        if candidate.is_file():
            return candidate
    raise InputError(f"line {number}: included file {target!r} not found under {root} "
                     f"or {path.parent}", path=path)


def _resolve_file(path: Path, root: Path, out: Bundle, done: set, stack: list):
    from sgbake.io.files import regular_file

    path = path.resolve()
    name = _display(path, root)
    if path in stack:
        chain = " -> ".join(_display(p, root) for p in stack[stack.index(path):] + [path])
        raise InputError(f"include cycle: {chain}", path=path)
    if path in done:
        return
    if path.exists():
        regular_file(path)  # a FIFO or device would block or never end
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise InputError("GLSL file not found", path=path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read GLSL file ({exc})", path=path) from None
    stack.append(path)
    out.files.append(name)
    pending = []  # consecutive ordinary lines, flushed before each include
    first = 1
    for number, line in enumerate(text.splitlines(), start=1):
        match = _INCLUDE.match(line)
        if match is None:
            if re.match(r"^\s*#\s*include\b", line):
                raise InputError(f"line {number}: malformed include {line.strip()!r} "
                                 '(expected #include "path")', path=path)
            if _VERSION.match(line):
                raise InputError(f"line {number}: runtime files must not carry a #version "
                                 "(the bundler writes it per profile)", path=path)
            if not pending:
                first = number
            if "#include" in line:
                # Only a comment can hold one here (the directive itself matched above); some
                # loaders (moderngl) expand "#include" even in comments, so defuse it.
                line = line.replace("#include", "# include")
            pending.append(line)
            continue
        out.add(pending, name, first)
        pending = []
        target = match.group(1) if match.group(1) is not None else match.group(2)
        _resolve_file(_include_target(target, number, path, root), root, out, done, stack)
    out.add(pending, name, first)
    stack.pop()
    done.add(path)


def _entry_path(entry, root: Path) -> Path:
    p = Path(entry)
    if p.is_absolute() or p.is_file():
        return p
    return root / p


def resolve(entries, *, root=None) -> Bundle:
    """Inline the includes of one entry file or a list of them, each file at most once.

    Parameters
    ----------
    entries : str or path, or a sequence of them
        Paths relative to ``root`` (``"sgbake/sg.glsl"``), or existing/absolute file paths.
    root : path, optional
        Include root; :func:`runtime_root` by default.

    Returns
    -------
    Bundle
        Without ``#version`` header (see :func:`bundle`).

    Raises
    ------
    InputError
        A missing file or include (naming the including file and line), or an include cycle.
    """
    root = runtime_root() if root is None else Path(root).resolve()
    if isinstance(entries, (str, os.PathLike)):
        entries = [entries]
    out, done = Bundle(), set()
    for entry in entries:
        _resolve_file(_entry_path(entry, root), root, out, done, [])
    return out


def header(profile: str) -> str:
    """``#version`` line (and ES precision statements) of ``profile``."""
    if profile not in HEADERS:
        raise UsageError(f"GLSL profile must be one of {', '.join(PROFILES)}, got {profile!r}")
    return HEADERS[profile]


def define_lines(defines) -> list:
    """``#define K V`` lines of a dict (``None`` or ``True`` values give ``#define K``)."""
    lines = []
    for key, value in (defines or {}).items():
        if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", str(key)):
            raise UsageError(f"GLSL define name must be an identifier, got {key!r}")
        if isinstance(value, str) and re.search(r"[\r\n\0\\]", value):
            # a newline (or a backslash continuation) would add lines of the caller's choosing
            raise UsageError(f"GLSL define {key} must be one line without backslashes, got {value!r}")
        if value is None or value is True:
            lines.append(f"#define {key}")
        elif value is False:
            lines.append(f"#define {key} 0")
        else:
            lines.append(f"#define {key} {value}")
    return lines


def bundle_source(entries, profile: str, *, defines=None, root=None, extra_header=()) -> Bundle:
    """:func:`bundle` with the line map: a :class:`Bundle` whose text starts with the header.

    ``extra_header`` lines (``#extension ...``, layout qualifiers) go right after ``#version``.
    """
    out = Bundle()
    head = header(profile).splitlines() + list(extra_header) + define_lines(defines)
    out.add(head, "<generated>", 1)
    body = resolve(entries, root=root) if entries else Bundle()
    out.text += body.text
    out.origins += body.origins
    out.files = body.files
    return out


def bundle(entry_or_entries=DEFAULT_ENTRY, profile: str = "450", *, defines=None, root=None) -> str:
    """Single-file GLSL source of ``entry_or_entries`` for ``profile`` (``330``, ``450``, ``es300``).

    The result starts with the profile's ``#version`` header, then ``#define K V`` for each item of
    ``defines``, then the entries with their includes inlined (each file once).

    >>> src = bundle("sgbake/sg.glsl", "es300")   # doctest: +SKIP
    """
    return bundle_source(entry_or_entries, profile, defines=defines, root=root).text
