"""What a mesh file must show before pymeshlab (and the Assimp readers behind it) may read it.

pymeshlab's readers trust their input: random bytes named ``.fbx`` or ``.3ds`` crash the process
(SIGSEGV, nothing on stderr), an OBJ face that indexes past the vertex list is dropped without a
word, and a binary STL whose count says 4e9 triangles is allocated before it is read. So
:func:`check_mesh_file` refuses, with a one-line :class:`InputError`, a suffix sgbake does not
read, a file that does not start as its format does, and counts the file cannot hold; an OBJ's
face indices are checked against its vertex count. The checks read the file's bytes with
``re``/numpy (no per-line Python loop).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from sgbake.errors import InputError
from sgbake.io.files import regular_file

#: The least bytes one element of each kind takes in any encoding of its format (ASCII
#: ``"0 0 0\n"`` for a vertex, ``"3 0 1 2\n"`` for a PLY/OFF face), so a header claiming more
#: elements than ``size / least`` is refused before anything is allocated.
_LEAST_VERTEX_BYTES = 6
_LEAST_FACE_BYTES = 8
#: Binary STL: an 80-byte header, a uint32 count, then 50 bytes a triangle.
_STL_HEADER, _STL_TRIANGLE = 84, 50

_OBJ_VERTEX = re.compile(rb"^[ \t]*v[ \t]", re.M)
_OBJ_FACE = re.compile(rb"^[ \t]*f[ \t]+([^\r\n#]*)", re.M)
_OBJ_INDEX = re.compile(rb"(?:^|[ \t])([-+]?\d+)")


def check_mesh_file(path, suffixes) -> None:
    """Refuse ``path`` unless it is a regular, non-empty file with one of ``suffixes`` whose
    bytes start as that format does and whose declared counts fit its size (OBJ: every face
    index within the vertices)."""
    path = Path(path)
    size = regular_file(path)
    suffix = path.suffix.lower()
    if suffix not in suffixes:
        raise InputError(f"unsupported mesh format {suffix or '(no suffix)'!r}; sgbake reads "
                         f"{', '.join(suffixes)}", path)
    if size == 0:
        raise InputError("the file is empty (0 bytes)", path)
    with open(path, "rb") as fh:
        head = fh.read(1 << 16)
    check = _CHECKS.get(suffix)
    if check is not None:
        check(path, head, size)


def _text(path, head, what):
    if b"\0" in head:
        raise InputError(f"not a text {what} file (binary bytes in its first {len(head)})", path)


def _obj(path, head, size):
    _text(path, head, "OBJ")
    data = Path(path).read_bytes()
    vertices = len(_OBJ_VERTEX.findall(data))
    faces = _OBJ_FACE.findall(data)
    if not faces:
        return
    tokens = _OBJ_INDEX.findall(b" ".join(faces))
    index = np.array(tokens, dtype=np.int64) if tokens else np.zeros(0, np.int64)
    if (index == 0).any():
        raise InputError("a face uses vertex index 0 (OBJ indices start at 1)", path)
    worst = int(np.abs(index).max(initial=0))
    if worst > vertices:
        raise InputError(f"a face indexes vertex {worst}, past the file's {vertices} vertices", path)


def _counts(path, size, vertices, faces, what):
    need = vertices * _LEAST_VERTEX_BYTES + faces * _LEAST_FACE_BYTES
    if vertices < 0 or faces < 0 or need > size:
        raise InputError(f"{what} declares {vertices} vertices and {faces} faces, more than its "
                         f"{size} bytes can hold (truncated, or a damaged header)", path)


def _ply(path, head, size):
    if not head.startswith(b"ply"):
        raise InputError("not a PLY file (it does not start with 'ply')", path)
    end = head.find(b"end_header")
    if end < 0:
        raise InputError("PLY header has no end_header in its first 64 KiB", path)
    found = dict(re.findall(rb"^element[ \t]+(vertex|face)[ \t]+(-?\d+)", head[:end], re.M))
    _counts(path, size, int(found.get(b"vertex", 0)), int(found.get(b"face", 0)), "the PLY header")


def _off(path, head, size):
    _text(path, head, "OFF")
    body = re.sub(rb"#[^\n]*", b"", head)
    match = re.match(rb"\s*[A-Z]*OFF\s+(-?\d+)\s+(-?\d+)", body)
    if not match:
        raise InputError("not an OFF file (no 'OFF' header with vertex and face counts)", path)
    _counts(path, size, int(match.group(1)), int(match.group(2)), "the OFF header")


def _stl(path, head, size):
    if len(head) >= _STL_HEADER:
        count = int(np.frombuffer(head[80:84], "<u4")[0])
        if _STL_HEADER + _STL_TRIANGLE * count == size:
            return  # a binary STL whose count matches its size
    if head.lstrip().startswith(b"solid") and b"\0" not in head:
        return  # ASCII STL
    count = int(np.frombuffer(head[80:84], "<u4")[0]) if len(head) >= _STL_HEADER else 0
    raise InputError(f"not a readable STL: a binary STL of {size} bytes holds "
                     f"{max(size - _STL_HEADER, 0) // _STL_TRIANGLE} triangles, its header says {count}, "
                     f"and it is not ASCII ('solid ...')", path)


def _starts(magic: bytes, what: str):
    def check(path, head, size):
        if not head.lstrip().startswith(magic):
            raise InputError(f"not a {what} file (it does not start with {magic.decode()!r})", path)
    return check


_CHECKS = {".obj": _obj, ".ply": _ply, ".off": _off, ".stl": _stl,
           ".glb": _starts(b"glTF", "binary glTF"), ".gltf": _starts(b"{", "glTF (JSON)"),
           ".dae": _starts(b"<", "COLLADA (XML)"), ".3ds": _starts(b"\x4d\x4d", "3DS")}
