"""Mesh files that would crash, hang or mislead pymeshlab are refused first, each with one line
naming the file (issue #23, "crash-proof readers"). Every refused case below either crashed the
process (SIGSEGV), was silently dropped, or allocated its declared size before this check."""

from __future__ import annotations

import os
import struct
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from sgbake.errors import InputError
from sgbake.io.meshes import load_mesh

TRIANGLE = "v 0 0 0\nv 1 0 0\nv 0 1 0\n"


def _refused(path, *words):
    with pytest.raises(InputError) as err:
        load_mesh(path)
    message = str(err.value)
    assert str(path) in message and "\n" not in message, message
    for w in words:
        assert w in message, message


@pytest.mark.parametrize("faces, words", [("f 1 2 999\n", ("999", "3 vertices")),
                                          ("f 0 1 2\n", ("index 0",)),
                                          ("f -1 -2 -9\n", ("9",)),
                                          ("f 1/1 2/1 40/1\n", ("40",))])
def test_obj_faces_past_the_vertices_are_refused(tmp_path, faces, words):
    path = tmp_path / "bad.obj"
    path.write_text(TRIANGLE + faces)
    _refused(path, *words)


def test_a_good_obj_with_relative_and_slashed_indices_loads(tmp_path):
    path = tmp_path / "ok.obj"
    path.write_text(TRIANGLE + "vt 0 0\nf -3/1 -2/1 -1/1\n")
    mesh = load_mesh(path)
    assert mesh.faces.shape == (1, 3)
    np.testing.assert_allclose(np.abs(mesh.normals[:, 2]), 1.0)


def test_binary_stl_count_must_match_its_size(tmp_path):
    path = tmp_path / "huge.stl"
    path.write_bytes(b"\0" * 80 + struct.pack("<I", 4_000_000_000) + os.urandom(100))
    _refused(path, "4000000000")
    good = tmp_path / "one.stl"
    tri = struct.pack("<12f", 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1, 0) + b"\0\0"
    good.write_bytes(b"\0" * 80 + struct.pack("<I", 1) + tri)
    assert load_mesh(good).faces.shape == (1, 3)


def test_ply_and_off_headers_that_the_file_cannot_hold(tmp_path):
    ply = tmp_path / "huge.ply"
    ply.write_bytes(b"ply\nformat ascii 1.0\nelement vertex 1000000000\nproperty float x\n"
                    b"property float y\nproperty float z\nelement face 1\n"
                    b"property list uchar int vertex_indices\nend_header\n0 0 0\n")
    _refused(ply, "1000000000")
    off = tmp_path / "huge.off"
    off.write_text("OFF\n500000000 1 0\n0 0 0\n")
    _refused(off, "500000000")


@pytest.mark.parametrize("name, words", [("random.fbx", ("unsupported", ".fbx")),
                                         ("random.3ds", ("3DS",)), ("random.glb", ("glTF",)),
                                         ("random.dae", ("COLLADA",)), ("random.ply", ("PLY",)),
                                         ("random.obj", ("text",))])
def test_random_bytes_are_refused_by_format(tmp_path, name, words):
    path = tmp_path / name
    path.write_bytes(b"\x01\x00" + bytes(range(256)) * 8)
    _refused(path, *words)


def test_non_regular_and_empty_files(tmp_path):
    folder = tmp_path / "mesh.obj"
    folder.mkdir()
    _refused(folder, "directory")
    empty = tmp_path / "empty.ply"
    empty.write_bytes(b"")
    _refused(empty, "empty")
    if hasattr(os, "mkfifo"):
        fifo = tmp_path / "pipe.obj"
        os.mkfifo(fifo)
        _refused(fifo, "FIFO")


def test_random_fbx_no_longer_kills_the_process(tmp_path):
    """The case that crashed with SIGSEGV, run as a user would: a clean exit code and message."""
    path = tmp_path / "scene.fbx"
    path.write_bytes(os.urandom(2000))
    code = "import sys; from sgbake.io.meshes import load_mesh; load_mesh(sys.argv[1])"
    run = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True, timeout=120)
    assert run.returncode == 1 and "unsupported mesh format" in run.stderr


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(-6, 6), min_size=3, max_size=12))
def test_obj_index_rule_matches_the_definition(tmp_path_factory, indices):
    """A face list is refused exactly when an index is 0 or reaches past the 3 vertices."""
    path = tmp_path_factory.mktemp("obj") / "m.obj"
    path.write_text(TRIANGLE + "f " + " ".join(str(i) for i in indices) + "\n")
    bad = any(i == 0 or abs(i) > 3 for i in indices)
    try:
        load_mesh(path)
    except InputError as err:
        assert bad or "index" not in str(err), str(err)  # a good index list fails only for geometry
    else:
        assert not bad
