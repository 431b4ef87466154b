"""Relocatable output: each example, and a scene composed from loose files, baked with
``--localize`` and moved on its own (another depth, another parent) still validates and renders the
same image; a default bake moves with its scene; no file written holds an absolute path."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from .conftest import TINY, sgbake


def _render(layer: Path, out: Path) -> np.ndarray:
    from sgbake.io.images import read_image

    r = sgbake("render", layer, "-o", out, "--size", "32x24", "-q")
    assert r.exit_code == 0, r
    return read_image(out)[0]


def _valid(layer: Path):
    r = sgbake("validate", layer, "--json")
    assert r.exit_code == 0 and r.json["valid"], r


def _no_absolute_paths(folder: Path, *prefixes):
    """Every file under ``folder`` (layers, EXR headers, NPZ, KTX2, JSON, the cache) read as bytes:
    none holds one of ``prefixes`` (the test's own temporary folders)."""
    files = [p for p in folder.rglob("*") if p.is_file()]
    assert files
    for path in files:
        data = path.read_bytes()
        for prefix in prefixes:
            assert str(prefix).encode() not in data, f"{path} holds {prefix}"


def _composed(root: Path) -> Path:
    """A scene from loose files in other folders: a map in maps/, meshes in meshes/."""
    from sgbake.io.meshes import write_mesh
    from sgbake.scene.examples import build_example
    from sgbake.scene.procedural import plane_with_box

    sky = build_example("spheres", root / "maps", detail=0.25).parent / "sky.exr"
    ground, block = plane_with_box(4)
    (root / "meshes").mkdir()
    g, b = write_mesh(ground, root / "meshes" / "ground.ply"), write_mesh(block, root / "meshes" / "block.obj")
    out = root / "scene" / "scene.usda"
    r = sgbake("scene", "--env", sky, "--mesh", g, "--mesh", b, "--material", "ggx:roughness=0.3",
               "--localize", "-o", out, "-q")
    assert r.exit_code == 0, r
    assert (out.parent / "sky.exr").is_file()  # the map was copied beside the scene
    return out


@pytest.mark.parametrize("name", ["spheres", "studio", "diffuse", "composed"])
def test_a_localized_bake_moves_on_its_own(tmp_path, name):
    src = tmp_path / "src"
    if name == "composed":
        scene = _composed(src)
    else:
        r = sgbake("example", name, "-o", src / name, "--detail", "0.25", "-q")
        assert r.exit_code == 0, r
        scene = src / name / "scene.usda"
    baked = src / "baked"
    r = sgbake("bake", scene, "-o", baked, *TINY, "--localize", "--json", "-q")
    assert r.exit_code == 0, r
    assert r.json["external"] == []
    layer = baked / "scene.sgbake.usda"
    before = _render(layer, tmp_path / "before.exr")
    moved = tmp_path / "elsewhere" / "two" / "levels" / "moved"
    moved.parent.mkdir(parents=True)
    shutil.move(baked, moved)
    _no_absolute_paths(scene.parent, tmp_path)  # what sgbake example / sgbake scene wrote
    shutil.rmtree(src)  # the inputs are gone: the folder holds what it needs
    _valid(moved / "scene.sgbake.usda")
    after = _render(moved / "scene.sgbake.usda", tmp_path / "after.exr")
    np.testing.assert_array_equal(after, before)
    _no_absolute_paths(moved, src, baked, tmp_path)


def test_a_default_bake_moves_with_its_scene(tmp_path):
    src = tmp_path / "a" / "spheres"
    assert sgbake("example", "spheres", "-o", src, "--detail", "0.25", "-q").exit_code == 0
    r = sgbake("bake", src / "scene.usda", "-o", src / "baked", *TINY, "--json", "-q")
    assert r.exit_code == 0, r
    assert sorted(r.json["external"]) == ["../scene.usda", "../sky.exr"]  # listed, not copied
    before = _render(src / "baked" / "scene.sgbake.usda", tmp_path / "before.exr")
    moved = tmp_path / "b" / "c" / "spheres"
    moved.parent.mkdir(parents=True)
    shutil.move(src, moved)
    _valid(moved / "baked" / "scene.sgbake.usda")
    np.testing.assert_array_equal(_render(moved / "baked" / "scene.sgbake.usda", tmp_path / "after.exr"), before)
    _no_absolute_paths(moved / "baked", src, tmp_path)
    # the folder moved without its scene loses the sublayer: an error naming it, not "0 DomeLights"
    alone = tmp_path / "alone"
    shutil.move(moved / "baked", alone)
    r = sgbake("validate", alone / "scene.sgbake.usda", "--json")
    assert r.exit_code == 1 and "scene.usda" in r.json["problems"][0]["message"], r


def test_a_rebake_reuses_the_localized_inputs(tmp_path, spheres):
    """A re-bake of unchanged inputs copies nothing (a changed input gets a new folder and the old
    one is collected: tests/usd/test_relocate.py)."""
    out = tmp_path / "out"
    scene = shutil.copytree(spheres.parent, tmp_path / "scene") / "scene.usda"
    assert sgbake("bake", scene, "-o", out, *TINY, "--localize", "-q").exit_code == 0
    (first,) = list((out / "inputs").iterdir())
    stamp = (first / "scene.usda").stat().st_mtime_ns
    assert sgbake("bake", scene, "-o", out, *TINY, "--localize", "-q").exit_code == 0
    assert list((out / "inputs").iterdir()) == [first] and (first / "scene.usda").stat().st_mtime_ns == stamp
