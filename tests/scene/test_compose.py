"""Scene composition and reading: what `sgbake scene` / `sgbake example` write reads back exactly."""

from __future__ import annotations

import math

import numpy as np
import pytest
from click.testing import CliRunner

from sgbake.cli import cli
from sgbake.errors import UsageError
from sgbake.io.meshes import write_mesh
from sgbake.scene import procedural as proc
from sgbake.scene import read_scene
from sgbake.scene.compose import MaterialSpec, MeshPart, parse_material, write_scene
from sgbake.scene.examples import EXAMPLES, build_example
from sgbake.io.images import write_exr


def test_parse_material_specs():
    m = parse_material("ggx:roughness=0.3,f0=0.04")
    assert (m.model, m.roughness, m.f0) == ("ggx", 0.3, (0.04, 0.04, 0.04))
    m = parse_material("diffuse:color=0.8,0.2,0.1")
    assert m.color == (0.8, 0.2, 0.1)
    m = parse_material("ggx:color=0.9/0.6/0.2,metallic=1,roughness=0.2")
    assert m.metallic == 1.0 and m.color == (0.9, 0.6, 0.2)
    for bad in ("phong:roughness=0.3", "ggx:roughness=1.5", "ggx:shininess=3", "ggx:roughness=abc",
                "diffuse:f0=0.04", "ggx:color=0.1,0.2", "ggx:0.3"):
        with pytest.raises(UsageError):
            parse_material(bad)


def _env(tmp_path):
    path = tmp_path / "env.exr"
    write_exr(path, proc.sky_map(32, 16))
    return path


def test_write_then_read_scene_round_trip(tmp_path):
    env = _env(tmp_path)
    sphere = proc.uv_sphere(0.5, 6, 12)
    parts = [MeshPart("ball", sphere, 0, translate=(1.0, 0.5, -2.0)), MeshPart("floor", proc.plane(4.0), 1)]
    materials = [MaterialSpec("ggx", color=(0.2, 0.3, 0.4), roughness=0.35, f0=(0.05, 0.05, 0.05), name="Shiny"),
                 MaterialSpec("diffuse", color=(0.5, 0.5, 0.5), name="Matte")]
    path = write_scene(tmp_path / "s.usda", env=env, parts=parts, materials=materials, dome_rotation=40.0)
    scene = read_scene(path)
    assert scene.dome.texture == env.resolve()
    assert scene.dome.rotation_y == pytest.approx(40.0, abs=1e-9)
    ball = scene.meshes[0]
    # World-space points: the translate op is applied (float32 storage: 1e-6 absolute at these
    # magnitudes). Compare bounds: the reader may split vertices at UV seams.
    lo, hi = ball.mesh.bounds()
    np.testing.assert_allclose(lo, sphere.positions.min(axis=0) + (1.0, 0.5, -2.0), atol=1e-6)
    np.testing.assert_allclose(hi, sphere.positions.max(axis=0) + (1.0, 0.5, -2.0), atol=1e-6)
    assert ball.mesh.face_count == sphere.face_count
    shiny = scene.materials[ball.material]
    assert shiny.roughness == pytest.approx(0.35, abs=1e-7)
    np.testing.assert_allclose(shiny.f0, 0.05, atol=1e-7)
    assert shiny.is_specular
    matte = scene.materials[scene.meshes[1].material]
    assert not matte.is_specular and np.max(matte.f0) == 0.0
    # The automatic camera sees every vertex of every mesh (project into its frustum).
    cam = scene.camera
    world_to_cam = np.linalg.inv(cam.to_world)
    for item in scene.meshes:
        p = np.c_[item.mesh.positions, np.ones(len(item.mesh.positions))] @ world_to_cam.T
        assert np.all(p[:, 2] < 0)  # in front (USD cameras look down -Z)
        tan_y = np.abs(p[:, 1] / p[:, 2])
        tan_x = np.abs(p[:, 0] / p[:, 2])
        assert tan_y.max() <= math.tan(cam.fov_y / 2) + 1e-9
        assert tan_x.max() <= math.tan(cam.fov_y / 2) * cam.aspect + 1e-9


def test_metallic_f0_follows_usd_preview_surface(tmp_path):
    env = _env(tmp_path)
    spec = MaterialSpec("ggx", color=(1.0, 0.5, 0.25), roughness=0.2, metallic=0.5, name="Half")
    path = write_scene(tmp_path / "m.usda", env=env, parts=[MeshPart("b", proc.box(), 0)], materials=[spec])
    m = next(iter(read_scene(path).materials.values()))
    # UsdPreviewSurface: F0 = mix(((ior-1)/(ior+1))^2, diffuseColor, metallic), ior 1.5 -> 0.04.
    np.testing.assert_allclose(m.f0, 0.5 * 0.04 + 0.5 * np.array([1.0, 0.5, 0.25]), atol=1e-6)


def test_cli_scene_from_loose_files(tmp_path):
    env = _env(tmp_path)
    write_mesh(proc.uv_sphere(1.0, 6, 12), tmp_path / "ball.ply")
    write_mesh(proc.box(), tmp_path / "cube.obj")
    out = tmp_path / "scene.usda"
    result = CliRunner().invoke(cli, ["scene", "--env", str(env), "--mesh", str(tmp_path / "ball.ply"),
                                      "--mesh", str(tmp_path / "cube.obj"), "--material", "ggx:roughness=0.3,f0=0.04",
                                      "--material", "diffuse:color=0.8,0.2,0.1", "-o", str(out)])
    assert result.exit_code == 0, result.output
    scene = read_scene(out)
    assert [scene.materials[m.material].is_specular for m in scene.meshes] == [True, False]
    assert scene.meshes[0].mesh.face_count == proc.uv_sphere(1.0, 6, 12).face_count
    # Refuses to overwrite; a bad spec is a usage error (exit 2) naming the spec.
    again = CliRunner().invoke(cli, ["scene", "--env", str(env), "--mesh", str(tmp_path / "ball.ply"), "-o", str(out)])
    assert again.exit_code == 2 and "--overwrite" in again.output
    bad = CliRunner().invoke(cli, ["scene", "--env", str(env), "--mesh", str(tmp_path / "ball.ply"),
                                   "--material", "ggx:roughness=7", "-o", str(tmp_path / "x.usda")])
    assert bad.exit_code == 2 and "roughness must be in [0, 1]" in bad.output
    missing = CliRunner().invoke(cli, ["scene", "--env", str(tmp_path / "nope.exr"), "--mesh",
                                       str(tmp_path / "ball.ply"), "-o", str(tmp_path / "y.usda")])
    assert missing.exit_code == 1 and "nope.exr" in missing.output


def test_example_list_and_every_example_reads(tmp_path):
    result = CliRunner().invoke(cli, ["example", "--list"])
    assert result.exit_code == 0 and result.output.split() == list(EXAMPLES)
    for name in EXAMPLES:
        scene = read_scene(build_example(name, tmp_path / name, detail=0.25))
        assert scene.dome is not None and scene.camera is not None and scene.meshes
        specular = [m.is_specular for m in scene.materials.values()]
        assert any(specular) == (name != "diffuse")
    bad = CliRunner().invoke(cli, ["example", "nosuch", "-o", str(tmp_path / "z")])
    assert bad.exit_code == 2


def test_tilted_dome_is_read_with_its_rotation_and_a_mirrored_one_is_refused(tmp_path):
    """A dome turned about X is read (its rotation is the transform's; the lighting turns with
    it, tests/scene/test_lights.py); a mirroring transform has no rotation and is an error."""
    from pxr import Usd, UsdGeom

    from sgbake.errors import InputError

    path = write_scene(tmp_path / "t.usda", env=_env(tmp_path), parts=[MeshPart("b", proc.box(), 0)],
                       materials=[MaterialSpec()])
    stage = Usd.Stage.Open(str(path))
    dome = UsdGeom.Xformable(stage.GetPrimAtPath("/World/Lights/Environment"))
    dome.AddRotateXOp().Set(30.0)
    stage.Save()
    c, s = np.cos(np.radians(30.0)), np.sin(np.radians(30.0))
    np.testing.assert_allclose(read_scene(path).dome.rotation, [[1, 0, 0], [0, c, -s], [0, s, c]], atol=1e-6)
    dome.AddScaleOp().Set((-1.0, 1.0, 1.0))
    stage.Save()
    with pytest.raises(InputError, match="mirror"):
        read_scene(path)


def test_dome_rotation_matches_the_lighting_stages_rotate(tmp_path):
    # The bake passes Dome.rotation_y as `rotate` to the lighting stage; a texel at local +Z must
    # land where the DomeLight's transform sends +Z (USD's rotateY and the map rotation agree).
    from sgbake import sphere
    from sgbake.lighting.environment import rotate_latlong

    path = write_scene(tmp_path / "r.usda", env=_env(tmp_path), parts=[MeshPart("b", proc.box(), 0)],
                       materials=[MaterialSpec()], dome_rotation=70.0)
    dome = read_scene(path).dome
    img = np.zeros((64, 128, 3))
    img[32, 64] = 1.0  # u = 0.5 +Z, on the horizon
    out = rotate_latlong(img, dome.rotation_y)
    i, j = np.unravel_index(np.argmax(out[..., 0]), out.shape[:2])
    got = sphere.latlong_to_direction((j + 0.5) / 128, (i + 0.5) / 64)
    want = dome.to_world[:3, :3] @ np.array([0.0, 0.0, 1.0])
    # One texel of a 128-wide map is 2.8 degrees: the peak lands within one texel.
    assert np.degrees(np.arccos(np.clip(got @ want, -1, 1))) < 4.0


from hypothesis import given, settings, strategies as st  # noqa: E402


@settings(max_examples=300, deadline=None)
@given(st.text(alphabet="ggxdifuse:roughnesf0metalicorl=,/.0123456789-e ", max_size=40))
def test_parse_material_never_fails_untyped(text):
    # Whatever a user types, the parser returns a spec with values in range or raises UsageError.
    try:
        spec = parse_material(text)
    except UsageError:
        return
    assert spec.model in ("diffuse", "ggx")
    assert 0.0 <= spec.roughness <= 1.0 and all(0.0 <= c <= 1.0 for c in spec.color)
