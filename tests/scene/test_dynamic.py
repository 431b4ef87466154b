"""Dynamic prims in a bake: the plan gives them occluder spheres and a local-frame SSDF, keeps them
out of the static meshes' SSDF, and the layer carries the spheres (read back with pxr)."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from sgbake.errors import UsageError
from sgbake.scene.plan import dynamic_meshes, make_plan

from .conftest import tiny_options

ORBITER = "/World/Geometry/Sphere2"


def _mark_dynamic(scene_path, prim_path, lift=(0.0, 0.0, 0.0)):
    """Author ``sgbake:dynamic = true`` (and an optional extra translation) with plain pxr."""
    from pxr import Gf, Sdf, Usd, UsdGeom

    stage = Usd.Stage.Open(str(scene_path))
    prim = stage.GetPrimAtPath(prim_path)
    prim.CreateAttribute("sgbake:dynamic", Sdf.ValueTypeNames.Bool, custom=True).Set(True)
    if any(lift):
        xform = UsdGeom.Xformable(prim)
        op = xform.GetOrderedXformOps()[0]
        op.Set(op.Get() + Gf.Vec3d(*lift))
    stage.GetRootLayer().Save()


@pytest.fixture()
def dynamic_scene(example_scenes, tmp_path):
    folder = tmp_path / "spheres"
    shutil.copytree(example_scenes["spheres"].parent, folder)
    scene = folder / "scene.usda"
    _mark_dynamic(scene, ORBITER, lift=(0.0, 1.0, 0.0))
    return scene


def test_static_scene_plans_no_occluders(example_scenes):
    from sgbake.scene.read import read_scene

    plan = make_plan(read_scene(example_scenes["spheres"]), tiny_options(), occlusion=lambda m, i: True)
    stage = plan.by_name("occluders")
    assert stage.action == "skip" and "nothing moves" in stage.reason
    assert all(s.space == "world" for s in plan.stages if s.kind == "visibility")


def test_dynamic_prims_get_spheres_and_a_local_ssdf(dynamic_scene):
    from sgbake.scene.read import read_scene

    scene = read_scene(dynamic_scene)
    index = [m.path for m in scene.meshes].index(ORBITER)
    assert dynamic_meshes(scene) == {index}
    plan = make_plan(scene, tiny_options(), occlusion=lambda m, i: True)
    occ = plan.by_name(f"occluders:{ORBITER}")
    assert occ.action == "bake" and occ.params.count == 64
    vis = plan.by_name(f"visibility:{ORBITER}")
    assert vis.space == "local" and vis.occluders == (index,)
    # Static receivers are occluded by static meshes only: the moving sphere is not among them.
    for stage in plan.stages:
        if stage.kind == "visibility" and stage.targets[0] != ORBITER:
            assert index not in stage.occluders
    # --dynamic names prims besides the attribute; an unknown path is a usage error.
    both = dynamic_meshes(scene, ("/World/Geometry/Sphere0",))
    assert both == {index, [m.path for m in scene.meshes].index("/World/Geometry/Sphere0")}
    with pytest.raises(UsageError, match="--dynamic /World/Nothing"):
        dynamic_meshes(scene, ("/World/Nothing",))


def test_local_mesh_undoes_the_prim_transform(dynamic_scene):
    from sgbake.scene.plan import local_mesh
    from sgbake.scene.read import read_scene

    scene = read_scene(dynamic_scene)
    item = next(m for m in scene.meshes if m.path == ORBITER)
    local = local_mesh(item)
    # The example's spheres are uv spheres of radius 0.5 about their prim's origin.
    np.testing.assert_allclose(np.linalg.norm(local.positions, axis=1), 0.5, atol=1e-5)
    back = local.positions @ item.to_world[:3, :3].T + item.to_world[:3, 3]
    np.testing.assert_allclose(back, item.mesh.positions, atol=1e-5)


def test_bake_writes_occluder_spheres_that_enclose_the_mesh(dynamic_scene, tmp_path, needs_lighting):
    from pxr import Usd

    from sgbake.scene.bake import bake_scene
    from sgbake.scene.validate import validate

    options = tiny_options(occluder_spheres=8)
    report = bake_scene(dynamic_scene, tmp_path / "out", options, jobs=1)
    stage = Usd.Stage.Open(str(report.layer))
    prim = stage.GetPrimAtPath(ORBITER)
    assert "SgbakeOccluderAPI" in prim.GetAppliedSchemas()
    spheres = np.asarray(prim.GetAttribute("sgbake:occluder:spheres").Get(), np.float64)
    assert spheres.shape == (8, 4) and np.all(np.isfinite(spheres)) and np.all(spheres[:, 3] > 0)
    assert prim.GetAttribute("sgbake:occluder:count").Get() == 8
    # In the prim's local frame: the spheres stand in for a radius-0.5 ball about the origin.
    reach = np.linalg.norm(spheres[:, :3], axis=1) + spheres[:, 3]
    assert 0.35 < reach.max() < 0.65
    assert 0.0 <= prim.GetAttribute("sgbake:occluder:fitError").Get() < 0.2
    assert prim.GetAttribute("sgbake:visibility:space").Get() == "local"
    # ... and the static scene's probe volume, where it reads what the static meshes hide.
    scene_file = prim.GetAttribute("sgbake:visibility:sceneFile").Get().resolvedPath
    assert scene_file and "ssdf-scene-volume" in scene_file
    # A static mesh keeps the world frame (not authored: the fallback).
    ground = stage.GetPrimAtPath("/World/Geometry/Ground")
    assert ground.GetAttribute("sgbake:visibility:space").Get() == "world"
    result = validate(report.layer)
    assert result.valid, [str(p) for p in result.problems]
    assert result.checked.get("occluders") == 1
    # A second bake of the same scene reuses the fit.
    again = bake_scene(dynamic_scene, tmp_path / "out", options, jobs=1)
    assert f"occluders:{ORBITER}" not in again.ran


def test_validate_reports_damaged_spheres(dynamic_scene, tmp_path, needs_lighting):
    from pxr import Sdf

    from sgbake.scene.bake import bake_scene
    from sgbake.scene.validate import validate

    report = bake_scene(dynamic_scene, tmp_path / "out", tiny_options(occluder_spheres=4), jobs=1)
    layer = Sdf.Layer.FindOrOpen(str(report.layer))
    attr = layer.GetAttributeAtPath(f"{ORBITER}.sgbake:occluder:spheres")
    values = [tuple(v) for v in attr.default]
    values[1] = (values[1][0], values[1][1], values[1][2], -0.1)
    attr.default = values[:3]
    layer.Save()
    problems = [p for p in validate(report.layer, stale=False).problems if p.code == "occluders"]
    messages = " | ".join(p.message for p in problems)
    assert "radii positive" in messages and "count is 4, the prim has 3 spheres" in messages


@pytest.mark.gl
def test_preview_draws_the_moving_prims_shadow(example_scenes, tmp_path, needs_lighting, gl):
    # The baked layer's occluder spheres reach the GL preview (sgbake render's path). The yardstick
    # is the same pose baked static: there the moving sphere's shadow is in the other meshes' SSDF
    # (traced through Embree). With the sphere dynamic, its shadow comes from its 16 spheres at
    # run time; without them (spheres ignored) it is missing. On the pixels of that shadow, the
    # preview with the spheres must be far closer to the static bake than the one without.
    from sgbake.render.gl import GLRenderer
    from sgbake.render.scene_input import load_inputs, preview_lighting, preview_lut, preview_visibility
    from sgbake.scene.bake import bake_scene

    images = {}
    for kind in ("static", "dynamic"):
        folder = tmp_path / kind
        shutil.copytree(example_scenes["spheres"].parent, folder)
        _mark_dynamic(folder / "scene.usda", ORBITER, lift=(0.0, 1.0, 0.0))
        if kind == "static":  # the same pose, not marked
            from pxr import Usd

            stage = Usd.Stage.Open(str(folder / "scene.usda"))
            stage.GetPrimAtPath(ORBITER).RemoveProperty("sgbake:dynamic")
            stage.GetRootLayer().Save()
        report = bake_scene(folder / "scene.usda", folder / "out",
                            tiny_options(lobes=8, ssdf_resolution=16, occluder_spheres=16, visibility="texel",
                                         lightmap_size=48), jobs=1)
        inputs = load_inputs(report.layer)
        light = preview_lighting(inputs, 8)
        lut = preview_lut(inputs, light)
        vis = preview_visibility(inputs)
        renderer = GLRenderer("tokuyoshi", max_lobes=len(light.sharpness), ctx=gl.ctx)
        try:
            images[kind], _ = renderer.render(inputs.meshes, inputs.materials, light, lut, inputs.camera, 96, 72,
                                              visibility=vis, spheres=inputs.spheres)
            if kind == "dynamic":
                index = next(i for i, f in enumerate(inputs.to_local) if f is not None)
                assert len(inputs.spheres[index]) == 0  # not occluded by its own spheres
                assert all(len(s) == 16 for i, s in enumerate(inputs.spheres) if i != index)
                assert vis[index].frame is not None and vis[index].scene is not None
                images["ignored"], _ = renderer.render(inputs.meshes, inputs.materials, light, lut, inputs.camera,
                                                       96, 72, visibility=vis)
        finally:
            renderer.release()
    lum = {k: v[..., :3].mean(axis=-1) for k, v in images.items()}
    # The moving sphere's shadow: where the static bake is more than 3 % darker than the frame
    # without the spheres (the moving sphere's own pixels are left out: it is a receiver of
    # another kind there).
    own = np.abs(lum["static"] - lum["dynamic"]) > 0.5 * lum["static"]
    shadow = (lum["static"] < 0.97 * lum["ignored"]) & (images["static"][..., 3] > 0) & ~own
    assert shadow.sum() > 30
    err_with = np.abs(lum["dynamic"] - lum["static"])[shadow].mean()
    err_without = np.abs(lum["ignored"] - lum["static"])[shadow].mean()
    # Measured 0.021 against 0.048 (128 shadow pixels). The yardstick is itself an SSDF bake
    # (R 16, a 48-texel lightmap over the 8 m floor: 17 cm texels blur the static shadow), so
    # part of the remaining difference is the yardstick's; spheres that are ignored or left at
    # their local coordinates give a ratio of 1 or more.
    assert err_with < 0.5 * err_without, (err_with, err_without, int(shadow.sum()))
