"""``example``, ``glsl``, ``scene``, ``doctor``: each option changes what is written as it says."""

from __future__ import annotations

import math

import numpy as np
import pytest

from .conftest import sgbake


def _points(scene_usda) -> int:
    from pxr import Usd, UsdGeom

    from pxr import Sdf

    layer = Sdf.Layer.FindOrOpen(str(scene_usda))
    layer.Reload()  # the file may have been replaced after this process opened it
    stage = Usd.Stage.Open(layer)
    return sum(len(UsdGeom.Mesh(p).GetPointsAttr().Get()) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh))


# -- example -----------------------------------------------------------------------------------

def test_example_list_and_json_list():
    r = sgbake("example", "--list")
    assert r.exit_code == 0 and r.stdout.split() == ["spheres", "studio", "diffuse", "dynamic"]
    doc = sgbake("example", "--list", "--json").json
    assert set(doc["examples"]) == {"spheres", "studio", "diffuse", "dynamic"}
    assert all(isinstance(v, str) and v for v in doc["examples"].values())


def test_example_detail_scales_tessellation_and_overwrite(tmp_path):
    coarse = sgbake("example", "diffuse", "-o", tmp_path / "a", "--detail", "0.25", "-q")
    fine = sgbake("example", "diffuse", "--output", tmp_path / "b", "--detail", "0.5", "-q")
    assert coarse.exit_code == fine.exit_code == 0
    n_coarse, n_fine = _points(tmp_path / "a" / "scene.usda"), _points(tmp_path / "b" / "scene.usda")
    # detail scales both tessellation directions: about 4x the points at twice the detail
    assert 2.5 < n_fine / n_coarse < 5.0
    again = sgbake("example", "diffuse", "-o", tmp_path / "a", "--detail", "0.5")
    assert again.exit_code == 2 and "--overwrite" in again.stderr
    assert _points(tmp_path / "a" / "scene.usda") == n_coarse  # untouched
    replaced = sgbake("example", "diffuse", "-o", tmp_path / "a", "--detail", "0.5", "--overwrite", "--json")
    assert replaced.exit_code == 0 and str(tmp_path / "a" / "scene.usda") in replaced.json["outputs"]
    assert _points(tmp_path / "a" / "scene.usda") == n_fine


def test_example_needs_a_name_and_a_folder(tmp_path):
    r = sgbake("example", "-o", tmp_path / "x")
    assert r.exit_code == 2 and "NAME" in r.stderr
    r = sgbake("example", "spheres")
    assert r.exit_code == 2 and "-o DIR" in r.stderr


# -- glsl ----------------------------------------------------------------------------------------

def test_glsl_bundle_profile_defines_and_overwrite(tmp_path):
    out = tmp_path / "sg.glsl"
    r = sgbake("glsl", "bundle", "--profile", "es300", "-o", out, "-D", "SGBAKE_TEST_A=3",
               "--define", "SGBAKE_TEST_B", "--json")
    assert r.exit_code == 0, r
    text = out.read_text()
    lines = text.splitlines()
    assert lines[0].strip() == "#version 300 es"
    assert any(line.startswith("precision highp float") for line in lines[:10])
    assert "#define SGBAKE_TEST_A 3" in lines and any(line.strip() == "#define SGBAKE_TEST_B" for line in lines)
    assert "#include" not in text and r.json["profile"] == "es300" and r.json["lines"] == len(lines)
    core = sgbake("glsl", "bundle", "--profile", "330", "--output", out, "--overwrite")
    assert core.exit_code == 0 and out.read_text().splitlines()[0].strip() == "#version 330 core"
    refused = sgbake("glsl", "bundle", "-o", out)
    assert refused.exit_code == 2 and "--overwrite" in refused.stderr


def test_glsl_path_is_the_include_root():
    from pathlib import Path

    r = sgbake("glsl", "path")
    root = Path(r.stdout.strip())
    assert r.exit_code == 0 and (root / "sgbake.glsl").is_file() and (root / "sgbake" / "sg.glsl").is_file()


# -- scene ---------------------------------------------------------------------------------------

def test_scene_composes_env_meshes_materials_rotation_fov(tmp_path, sky, meshes):
    from pxr import Usd, UsdGeom, UsdLux, UsdShade

    ground, block = meshes
    out = tmp_path / "scene.usda"
    r = sgbake("scene", "--env", sky, "--mesh", ground, "--mesh", block,
               "--material", "diffuse:color=0.8,0.2,0.1", "--material", "ggx:roughness=0.3",
               "--rotate", "30", "--fov", "40", "-o", out, "--json", "-q")
    assert r.exit_code == 0, r
    assert r.json["meshes"] == 2 and r.json["materials"] == 2
    stage = Usd.Stage.Open(str(out))
    (dome,) = [p for p in stage.Traverse() if p.IsA(UsdLux.DomeLight)]
    ops = UsdGeom.Xformable(dome).GetOrderedXformOps()
    assert [op.GetOpType() for op in ops] == [UsdGeom.XformOp.TypeRotateY] and ops[0].Get() == 30
    cam = UsdGeom.Camera([p for p in stage.Traverse() if p.IsA(UsdGeom.Camera)][0])
    fov = 2 * math.degrees(math.atan(0.5 * cam.GetVerticalApertureAttr().Get() / cam.GetFocalLengthAttr().Get()))
    assert fov == pytest.approx(40.0, abs=1e-3)
    shaders = {}
    for prim in stage.Traverse():
        if prim.IsA(UsdGeom.Mesh):
            material = UsdShade.MaterialBindingAPI(prim).ComputeBoundMaterial()[0]
            surface = material.ComputeSurfaceSource()[0]
            shaders[prim.GetName()] = {i.GetBaseName(): i.Get() for i in surface.GetInputs()}
    assert np.allclose(shaders["ground"]["diffuseColor"], (0.8, 0.2, 0.1))
    assert shaders["block"]["roughness"] == pytest.approx(0.3)
    again = sgbake("scene", "--env", sky, "--mesh", ground, "-o", out)
    assert again.exit_code == 2 and "--overwrite" in again.stderr
    replaced = sgbake("scene", "--env", sky, "--mesh", ground, "--output", out, "--overwrite", "-q")
    assert replaced.exit_code == 0 and _mesh_names(out) == ["ground"]


def _mesh_names(scene_usda):
    from pxr import Sdf, Usd, UsdGeom

    layer = Sdf.Layer.FindOrOpen(str(scene_usda))
    layer.Reload()  # the file was replaced after this process opened it
    stage = Usd.Stage.Open(layer)
    return [p.GetName() for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]


def test_scene_rejects_bad_fov_and_material_count(tmp_path, sky, meshes):
    ground, block = meshes
    r = sgbake("scene", "--env", sky, "--mesh", ground, "--fov", "179", "-o", tmp_path / "s.usda")
    assert r.exit_code == 2 and "--fov must be in [1, 170]" in r.stderr
    r = sgbake("scene", "--env", sky, "--mesh", ground, "--mesh", block, "--mesh", ground,
               "--material", "diffuse", "--material", "diffuse", "-o", tmp_path / "s.usda")
    assert r.exit_code == 2 and "once per mesh" in r.stderr and "3), got 2" in r.stderr
    assert not (tmp_path / "s.usda").exists()


# -- doctor --------------------------------------------------------------------------------------

def test_doctor_text_and_quiet():
    text = sgbake("doctor")
    lines = text.stdout.splitlines()
    assert any(line.startswith("ok") and "numpy" in line for line in lines)
    assert text.exit_code == (1 if any(line.startswith("MISSING") for line in lines) else 0)
    quiet = sgbake("doctor", "-q")
    assert quiet.stdout == "" and quiet.exit_code == text.exit_code


def test_view_checks_its_options_before_it_writes_or_serves(tmp_path):
    """``sgbake view``: a port out of range is a usage error; a missing layer is an input error
    with nothing written and no server started (the page itself: tests/view)."""
    page = tmp_path / "page"
    r = sgbake("view", tmp_path / "missing.sgbake.usda", "-o", page, "--serve", "--port", "70000")
    assert r.exit_code == 2 and "--port" in r.stderr
    r = sgbake("view", tmp_path / "missing.sgbake.usda", "--output", page, "--serve", "--port", "0", "-q")
    assert r.exit_code == 1 and r.stderr.startswith("sgbake: error:") and "missing" in r.stderr
    assert not page.exists() or not any(page.iterdir())


def test_view_refuses_a_folder_with_a_page_unless_overwrite(tmp_path):
    page = tmp_path / "page"
    page.mkdir()
    (page / "index.html").write_text("an older page")
    r = sgbake("view", tmp_path / "missing.sgbake.usda", "-o", page)
    assert r.exit_code in (1, 2) and r.stderr.startswith("sgbake: error:")
    r = sgbake("view", tmp_path / "missing.sgbake.usda", "-o", page, "--overwrite")
    assert r.exit_code == 1 and "missing" in r.stderr  # past the overwrite check, the layer is missing
    assert (page / "index.html").read_text() == "an older page"  # a failed run replaces nothing
