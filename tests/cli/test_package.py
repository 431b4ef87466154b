"""``sgbake package``: a usdz that pxr opens, holding what USD's own dependency walk lists and the
engine output (manifest and KTX2 files), that ``sgbake validate`` and ``sgbake render`` (through
``sgbake.runtime.load``) read through Ar; and ``--allow-path`` on the commands
that read layers."""

from __future__ import annotations

import json
import os
import shutil
import zipfile

import numpy as np
import pytest

from .conftest import TINY, sgbake


@pytest.fixture(scope="module")
def usdz(baked, tmp_path_factory):
    out = tmp_path_factory.mktemp("package") / "scene.usdz"
    r = sgbake("package", baked, "-o", out, "--json")
    assert r.exit_code == 0, r
    return out, r.json


def test_the_package_holds_what_usd_lists(usdz, baked):
    from pxr import Usd, UsdUtils

    out, summary = usdz
    layers, assets, unresolved = UsdUtils.ComputeAllDependencies(str(baked))
    needed = [layer.realPath for layer in layers] + list(assets)
    root = baked.parent
    # the engine output, which no USD property names: the manifest and every texture file in it
    manifest = baked.with_name(baked.name.removesuffix(".usda") + ".json")
    engine = {manifest.name} | set(_texture_files(json.loads(manifest.read_text())))
    assert len(engine) >= 4 and not unresolved
    assert sorted(summary["files"]) == sorted({os.path.relpath(p, root) for p in needed} | engine)
    with zipfile.ZipFile(out) as zf:
        names = zf.namelist()
        assert len(names) == len(set(needed)) + len(engine) and names[0] == baked.name  # the root layer first
        for name in engine:   # at the bake folder's relative paths, byte for byte
            assert zf.read(name) == (root / name).read_bytes(), name
        blob = b"".join(zf.read(n) for n in names)
    assert str(root).encode() not in blob and str(root.parent).encode() not in blob  # nothing absolute
    stage = Usd.Stage.Open(str(out))
    assert stage is not None and stage.GetRootLayer().customLayerData["sgbake"]
    assert summary["outputs"] == [str(out)] and summary["bytes"] == out.stat().st_size


def _texture_files(node):
    if isinstance(node, dict):
        if "container" in node:
            yield node["file"]
        for value in node.values():
            yield from _texture_files(value)
    elif isinstance(node, list):
        for value in node:
            yield from _texture_files(value)


def test_the_package_validates_and_renders_as_the_folder_does(usdz, baked, tmp_path):
    from sgbake.io.images import read_image

    out, _ = usdz
    r = sgbake("validate", out, "--json")
    assert r.exit_code == 0 and r.json["valid"], r
    images = []
    for source, name in ((baked, "folder.exr"), (out, "usdz.exr")):
        r = sgbake("render", source, "-o", tmp_path / name, "--size", "32x24", "-q")
        assert r.exit_code == 0, r
        images.append(read_image(tmp_path / name)[0])
    np.testing.assert_array_equal(images[1], images[0])
    assert not [p for p in os.listdir(os.environ.get("TMPDIR", "/tmp")) if p.startswith("sgbake-asset-")]


def test_package_errors(baked, tmp_path, usdz):
    r = sgbake("package", baked, "-o", tmp_path / "scene.zip")
    assert r.exit_code == 2 and ".usdz" in r.stderr
    r = sgbake("package", tmp_path / "missing.usda", "-o", tmp_path / "x.usdz", "--json")
    assert r.exit_code == 1 and r.json["error"]["path"].endswith("missing.usda"), r
    assert not (tmp_path / "x.usdz").exists()
    out, _ = usdz
    r = sgbake("package", baked, "-o", out)
    assert r.exit_code == 2 and "--overwrite" in r.stderr
    before = out.stat().st_mtime_ns
    r = sgbake("package", baked, "-o", out, "--overwrite", "-q")
    assert r.exit_code == 0 and out.stat().st_mtime_ns >= before
    assert not [p for p in os.listdir(out.parent) if p.endswith(".tmp.usdz")]


def test_allow_path_on_the_commands_that_read_layers(tmp_path, sky, meshes):
    """A map kept in a library folder: refused by default (an error naming it), read with
    --allow-path; the usdz of that bake holds the map, so it needs no --allow-path."""
    library = tmp_path / "library"
    library.mkdir()
    shutil.copy(sky, library / "sky.exr")
    scene = tmp_path / "scene" / "scene.usda"
    r = sgbake("scene", "--env", library / "sky.exr", "--mesh", meshes[0], "--no-localize", "-o", scene, "-q")
    assert r.exit_code == 0, r
    out = tmp_path / "scene" / "baked"
    r = sgbake("bake", scene, "-o", out, *TINY, "--json")
    assert r.exit_code == 1 and "outside the allowed folders" in r.json["error"]["message"], r
    assert "sky.exr" in r.json["error"]["message"] and not (out / "scene.sgbake.usda").exists()
    r = sgbake("bake", scene, "-o", out, *TINY, "--allow-path", library, "-q")
    assert r.exit_code == 0, r
    layer = out / "scene.sgbake.usda"
    refused = sgbake("validate", layer, "--json")
    assert refused.exit_code == 1 and "outside the allowed folders" in refused.json["problems"][0]["message"]
    assert sgbake("validate", layer, "--allow-path", library, "-q").exit_code == 0
    r = sgbake("render", layer, "-o", tmp_path / "x.exr", "--size", "16x12", "-q")
    assert r.exit_code == 1 and "outside the allowed folders" in r.stderr
    r = sgbake("render", layer, "-o", tmp_path / "x.exr", "--size", "16x12", "--allow-path", library, "-q")
    assert r.exit_code == 0, r
    assert sgbake("package", layer, "-o", tmp_path / "s.usdz", "-q").exit_code == 1
    assert sgbake("package", layer, "-o", tmp_path / "s.usdz", "--allow-path", library, "-q").exit_code == 0
    r = sgbake("validate", tmp_path / "s.usdz", "--json")
    assert r.exit_code == 0 and r.json["valid"], r


def test_a_packaged_scene_bakes_as_the_folder_does(spheres, baked, tmp_path):
    """The unbaked scene as a usdz: its map and meshes are package members, read through Ar."""
    from sgbake.io.images import read_image

    usdz = tmp_path / "spheres.usdz"
    assert sgbake("package", spheres, "-o", usdz, "-q").exit_code == 0
    r = sgbake("bake", usdz, "-o", tmp_path / "out", *TINY, "--json")
    assert r.exit_code == 0, r
    layer = tmp_path / "out" / "spheres.sgbake.usda"
    r = sgbake("validate", layer, "--json")
    assert r.exit_code == 0 and r.json["valid"], r
    images = []
    for source, name in ((baked, "folder.exr"), (layer, "usdz.exr")):
        assert sgbake("render", source, "-o", tmp_path / name, "--size", "32x24", "-q").exit_code == 0
        images.append(read_image(tmp_path / name)[0])
    np.testing.assert_array_equal(images[1], images[0])


def test_allow_path_on_the_commands_that_read_mesh_layers(tmp_path, sky):
    """A USD mesh file that references geometry in another folder: scene and ssdf refuse it by
    default (an error naming the path) and read it with --allow-path."""
    from pxr import Usd, UsdGeom

    lib = tmp_path / "lib" / "box.usda"
    lib.parent.mkdir()
    stage = Usd.Stage.CreateNew(str(lib))
    mesh = UsdGeom.Mesh.Define(stage, "/Box")
    mesh.CreatePointsAttr([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)])
    mesh.CreateFaceVertexCountsAttr([4] * 6)
    mesh.CreateFaceVertexIndicesAttr([0, 3, 2, 1, 4, 5, 6, 7, 0, 1, 5, 4, 2, 3, 7, 6, 1, 2, 6, 5, 0, 4, 7, 3])
    stage.Save()
    wrapper = tmp_path / "shot" / "box.usda"
    wrapper.parent.mkdir()
    wrapper.write_text('#usda 1.0\ndef Mesh "Box" (references = @../lib/box.usda@</Box>) {}\n')
    refused = [sgbake("scene", "--env", sky, "--mesh", wrapper, "-o", tmp_path / "s.usda", "--json"),
               sgbake("ssdf", wrapper, "-o", tmp_path / "ssdf", "--resolution", "4", "--json")]
    for r in refused:
        assert r.exit_code == 1 and "outside the allowed folders" in r.json["error"]["message"], r
    allowed = [sgbake("scene", "--env", sky, "--mesh", wrapper, "-o", tmp_path / "s.usda", "--allow-path", lib.parent),
               sgbake("ssdf", wrapper, "-o", tmp_path / "ssdf", "--resolution", "4", "--allow-path", lib.parent)]
    for r in allowed:
        assert r.exit_code == 0, r
