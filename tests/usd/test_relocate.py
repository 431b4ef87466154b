"""``sgbake.usd.relocate``: localizing copies every file the layer stack names (material textures,
referenced layers and what they name), rewrites the paths to the copies, and keeps no absolute
path; checked by opening the copy with USD and comparing each resolved file's bytes."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from sgbake.io.images import write_exr
from sgbake.usd import relocate

SCENE = """#usda 1.0
def Xform "World"
{
    def DomeLight "Dome"
    {
        asset inputs:texture:file = @./maps/sky.exr@
    }
    def Xform "Prop" (references = @./props/prop.usda@</Prop>) {}
    def Material "Mat"
    {
        def Shader "Tex"
        {
            uniform token info:id = "UsdUVTexture"
            asset inputs:file = @./tex/albedo.exr@
        }
    }
}
"""

PROP = """#usda 1.0
def Xform "Prop"
{
    def Shader "Rough"
    {
        uniform token info:id = "UsdUVTexture"
        asset inputs:file = @../tex/rough.exr@
    }
}
"""


def _scene(root: Path) -> Path:
    for i, name in enumerate(("maps/sky.exr", "tex/albedo.exr", "tex/rough.exr")):
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        write_exr(root / name, np.full((4, 8, 3), 0.5 + i, np.float32))
    (root / "props").mkdir()
    (root / "props" / "prop.usda").write_text(PROP)
    (root / "scene.usda").write_text(SCENE)
    return root / "scene.usda"


def test_localize_copies_textures_and_references(tmp_path):
    from pxr import Usd

    scene = _scene(tmp_path / "src")
    copy = relocate.localize(scene, tmp_path / "out")
    assert copy.parent.parent == tmp_path / "out" / relocate.INPUTS and copy.name == "scene.usda"
    stage = Usd.Stage.Open(str(copy))
    files = {"/World/Dome": "inputs:texture:file", "/World/Mat/Tex": "inputs:file", "/World/Prop/Rough": "inputs:file"}
    originals = {"/World/Dome": "maps/sky.exr", "/World/Mat/Tex": "tex/albedo.exr", "/World/Prop/Rough": "tex/rough.exr"}
    for prim, attr in files.items():
        resolved = stage.GetPrimAtPath(prim).GetAttribute(attr).Get().resolvedPath
        assert resolved and Path(resolved).is_relative_to(copy.parent), (prim, resolved)
        assert Path(resolved).read_bytes() == (scene.parent / originals[prim]).read_bytes()
    for path in copy.parent.rglob("*.usd*"):
        assert str(tmp_path).encode() not in path.read_bytes()
    assert relocate.external_inputs(copy, tmp_path / "out") == []
    assert sorted(relocate.external_inputs(scene, tmp_path / "out")) == sorted(
        os.path.relpath(scene.parent / p, tmp_path / "out")
        for p in ("scene.usda", "props/prop.usda", "maps/sky.exr", "tex/albedo.exr", "tex/rough.exr"))


def test_localize_reuses_and_renews_by_content(tmp_path):
    scene = _scene(tmp_path / "src")
    first = relocate.localize(scene, tmp_path / "out")
    assert relocate.localize(scene, tmp_path / "out") == first
    write_exr(scene.parent / "tex" / "rough.exr", np.full((4, 8, 3), 9.0, np.float32))  # a referenced file changed
    second = relocate.localize(scene, tmp_path / "out")
    assert second != first and first.is_file()
    (tmp_path / "out" / "x.sgbake.usda").write_text(f"#usda 1.0\n(\n    subLayers = [@./inputs/{second.parent.name}/scene.usda@]\n)\n")
    relocate.collect_inputs(tmp_path / "out")
    assert not first.exists() and second.is_file()


def test_localize_file(tmp_path):
    inside = tmp_path / "scene" / "sky.exr"
    write_exr(inside, np.ones((4, 8, 3), np.float32))
    assert relocate.localize_file(inside, tmp_path / "scene") == inside
    other = tmp_path / "lib" / "sky.exr"
    write_exr(other, np.full((4, 8, 3), 2.0, np.float32))
    copy = relocate.localize_file(other, tmp_path / "scene")
    assert copy.parent == tmp_path / "scene" and copy != inside and copy.read_bytes() == other.read_bytes()
    assert inside.read_bytes() != other.read_bytes()  # the file of the same name was kept
