"""Textured, multi-material scenes through bake, validate and both renderers: the GL preview
(textures sampled per pixel, mip-mapped) within 5 % of the Monte Carlo reference (the same texels,
bilinear at level 0) on interior pixels with the reference's own noise taken out; a texture, its
inverse and the untextured fallback render apart, following the texels; a missing texture is the
same one-line error in bake and render, and nothing is written."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scene"))

from material_scenes import TINY_CLI, checker, sgbake, write_textured_scene  # noqa: E402


def _read(path):
    from sgbake.io.images import read_image

    return read_image(path)[0]


def _interior(image):
    """Pixels whose 3 x 3 neighbourhood is all covered (no silhouette or image edge)."""
    covered = image[..., 3] > 0.5
    inner = covered.copy()
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            inner &= np.roll(np.roll(covered, dy, 0), dx, 1)
    inner[[0, -1], :] = inner[:, [0, -1]] = False
    return inner


def _rr(a, b, mask):
    return float(np.sqrt(np.sum((a[mask, :3] - b[mask, :3]) ** 2) / np.sum(b[mask, :3] ** 2)))


def _compare(scene: Path, out: Path, size=48, spp=48, cover=0.5):
    """``(error, noise)``: the preview's relative RMSE against the reference and the reference's
    own relative noise (two seeds differ by sqrt(2) times it), on interior pixels."""
    gl, ref, ref2 = out / "gl.exr", out / "ref.exr", out / "ref2.exr"
    for args in ((gl,), (ref, "--reference", "--spp", spp, "--seed", 1),
                 (ref2, "--reference", "--spp", spp, "--seed", 2)):
        res = sgbake("render", scene, "-o", args[0], "--size", size, "-q", *args[1:])
        assert res.exit_code == 0, res.output
    a, b, b2 = _read(gl), _read(ref), _read(ref2)
    mask = _interior(b) & _interior(a)
    assert mask.sum() > cover * size * size
    return _rr(a, b, mask), _rr(b2, b, mask) / np.sqrt(2.0), (a, b, mask)


@pytest.fixture(scope="module")
def baked(tmp_path_factory):
    """The checker scene with a roughness texture (specular), baked and validated."""
    from material_scenes import write_png

    root = tmp_path_factory.mktemp("textured")
    write_png(root / "rough.png", np.repeat(np.linspace(0.3, 0.7, 64).reshape(8, 8, 1), 3, axis=2))
    scene = write_textured_scene(root, roughness_texture="rough.png")
    res = sgbake("bake", scene, "-o", root / "out", "-q", *TINY_CLI)
    assert res.exit_code == 0, res.output
    layer = root / "out" / "scene.sgbake.usda"
    res = sgbake("validate", layer, "-q")
    assert res.exit_code == 0, res.output
    return layer


def test_baked_preview_within_5_percent_of_reference(baked, tmp_path, gl):
    err, noise, _ = _compare(baked, tmp_path)
    corrected = np.sqrt(max(err * err - noise * noise, 0.0))
    assert corrected < 0.05, (err, noise)


@pytest.mark.parametrize("wrap", ["mirror", "black", "clamp"])
def test_wrap_modes_agree(tmp_path, wrap, gl):
    # st scaled 1.5x about the texture's centre: the floor reads past [0, 1]^2, where each wrap
    # mode decides the texel (the preview folds mirror and black in its shader, the reference
    # on the texel indices)
    from pxr import Sdf, Usd, UsdShade

    scene = write_textured_scene(tmp_path)
    stage = Usd.Stage.Open(str(scene))
    texture = UsdShade.Shader.Get(stage, "/World/Geometry/TexLooks/Checker/Albedo")
    for axis in ("wrapS", "wrapT"):
        texture.GetInput(axis).Set(wrap)
    reader = texture.GetInput("st").GetConnectedSources()[0][0].source
    node = UsdShade.Shader.Define(stage, "/World/Geometry/TexLooks/Checker/Zoom")
    node.CreateIdAttr("UsdTransform2d")
    node.CreateInput("in", Sdf.ValueTypeNames.Float2).ConnectToSource(reader.GetOutput("result"))
    node.CreateInput("scale", Sdf.ValueTypeNames.Float2).Set((1.5, 1.5))
    node.CreateInput("translation", Sdf.ValueTypeNames.Float2).Set((-0.25, -0.25))
    texture.GetInput("st").ConnectToSource(node.CreateOutput("result", Sdf.ValueTypeNames.Float2))
    stage.GetRootLayer().Save()
    err, noise, _ = _compare(scene, tmp_path)
    assert np.sqrt(max(err * err - noise * noise, 0.0)) < 0.05, (err, noise)


def _gl_image(scene: Path, strip=False, size=48):
    """The GL preview of ``scene`` (its textures dropped with ``strip``: the constant fallback)."""
    from sgbake.render.gl import GLRenderer
    from sgbake.render.scene_input import load_inputs, preview_lighting

    inputs = load_inputs(scene)
    light = preview_lighting(inputs, lobes=8)
    materials = [{k: v for k, v in m.items() if not strip or k != "textures"} for m in inputs.materials]
    renderer = GLRenderer()
    try:
        return renderer.render(inputs.meshes, materials, light, None, inputs.camera, size, size)[0]
    finally:
        renderer.release()


def test_texture_inverse_and_fallback_render_apart(tmp_path, gl):
    from sgbake.render.reference import intersect, Materials, TriangleScene
    from sgbake.render.scene_input import load_inputs

    plain = _gl_image(write_textured_scene(tmp_path / "a"))
    inverse = _gl_image(write_textured_scene(tmp_path / "b", inverse=True))
    fallback = _gl_image(tmp_path / "a" / "scene.usda", strip=True)
    # where each pixel hits the floor's checkered half, and its st there
    inputs = load_inputs(tmp_path / "a" / "scene.usda")
    scene = TriangleScene.from_meshes(inputs.meshes, Materials.from_preview_surfaces(inputs.materials))
    origins, dirs = inputs.camera.rays(48, 48)
    hits = intersect(scene, origins.reshape(-1, 3), dirs.reshape(-1, 3))
    left = np.zeros(48 * 48, bool)
    left[np.flatnonzero(hits.mask)[hits.material == 0]] = True
    st = np.zeros((48 * 48, 2))
    st[hits.mask] = hits.st
    # the checker's own cell at each pixel, from the image the test wrote (row 0 at t = 1)
    texels = checker(16, 4)[..., 0]
    row = np.clip(((1.0 - st[:, 1]) * 16).astype(int), 0, 15)
    col = np.clip((st[:, 0] * 16).astype(int), 0, 15)
    expected = texels[row, col] - 0.5
    diff = (plain - inverse)[..., 0].reshape(-1)
    on = left & _interior(plain).reshape(-1)
    assert on.sum() > 200
    # a texture and its inverse differ cell by cell with the sign of the texel (a t-flip, a
    # constant fallback or a texture read in the other workflow fails this)
    assert np.corrcoef(diff[on], expected[on])[0, 1] > 0.9
    assert np.mean(np.abs(diff[on])) > 0.2 * np.mean(plain[..., 0].reshape(-1)[on])
    # the untextured render is the constant 0.18 material: not the textured one
    gap = np.abs(plain - fallback)[..., 0].reshape(-1)[on]
    assert np.mean(gap) > 0.2 * np.mean(plain[..., 0].reshape(-1)[on])
    # the constant red half is the same in all three
    right = hits.mask.copy()
    right[np.flatnonzero(hits.mask)[hits.material == 0]] = False
    right &= _interior(plain).reshape(-1)
    np.testing.assert_allclose(plain.reshape(-1, 4)[right], inverse.reshape(-1, 4)[right], rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("command", ["bake", "render"])
def test_missing_texture_is_one_error_in_bake_and_render(tmp_path, command):
    scene = write_textured_scene(tmp_path)
    (tmp_path / "checker.png").unlink()
    out = tmp_path / ("out" if command == "bake" else "image.exr")
    res = sgbake(command, scene, "-o", out)
    assert res.exit_code == 1
    lines = [line for line in res.output.splitlines() if line.startswith("sgbake: error:")]
    assert len(lines) == 1 and "checker.png not found" in lines[0] and "TexLooks/Checker/Albedo" in lines[0]
    assert not out.exists()


@pytest.mark.parametrize("profile", ["330", "450", "es300"])
def test_textured_example_compiles_for_every_gl_profile(glslang, tmp_path, profile):
    # SGBAKE_EXAMPLE_TEXTURES is an OpenGL option (loose uniforms): each GL profile compiles it
    import subprocess

    from sgbake.glsl.bundle import bundle

    for stage, entry in (("frag", "examples/sgbake_example.frag"), ("vert", "examples/sgbake_example.vert")):
        src = tmp_path / f"example.{stage}"
        src.write_text(bundle(entry, profile, defines={"SGBAKE_EXAMPLE_TEXTURES": 1, "SGBAKE_EXAMPLE_SSDF_TEXEL": 1}))
        proc = subprocess.run([glslang, "-S", stage, str(src)], capture_output=True, text=True, timeout=120)
        assert proc.returncode == 0, proc.stdout[-2000:]


def test_cut_out_shows_what_is_behind(tmp_path, gl):
    # opacity from the checker (0.9 kept, 0.1 cut at threshold 0.5) over a red sheet below: the
    # preview's discard and the reference's pass-through agree, and the cut cells show red
    from pxr import Gf, Sdf, Usd, UsdGeom, UsdShade

    from material_scenes import connect, texture_node

    scene = write_textured_scene(tmp_path)
    stage = Usd.Stage.Open(str(scene))
    Sdf.CopySpec(stage.GetRootLayer(), "/World/Geometry/Floor", stage.GetRootLayer(), "/World/Geometry/Under")
    under = stage.GetPrimAtPath("/World/Geometry/Under")
    for child in list(under.GetChildren()):
        stage.RemovePrim(child.GetPath())
    UsdGeom.Xformable(under).AddTranslateOp().Set(Gf.Vec3d(0.0, -0.4, 0.0))
    red = UsdShade.Material.Get(stage, "/World/Geometry/TexLooks/Red")
    UsdShade.MaterialBindingAPI.Apply(under).Bind(red)
    material = UsdShade.Material.Get(stage, "/World/Geometry/TexLooks/Checker")
    surface = UsdShade.Shader.Get(stage, "/World/Geometry/TexLooks/Checker/Surface")
    connect(surface, "opacity", texture_node(stage, material, "Mask", "./checker.png", output="r", colorspace="raw"))
    surface.CreateInput("opacityThreshold", Sdf.ValueTypeNames.Float).Set(0.5)
    stage.GetRootLayer().Save()
    # baked, so that the preview's sheet is shadowed by the floor as the reference's is (both
    # treat the cut-out as opaque for shadows: the SSDF bake sees every surface as opaque)
    res = sgbake("bake", scene, "-o", tmp_path / "out", "-q", *TINY_CLI[:-4], "--ssdf-resolution", "12",
                 "--visibility", "vertex")
    assert res.exit_code == 0, res.output
    err, noise, (a, b, mask) = _compare(tmp_path / "out" / "scene.sgbake.usda", tmp_path)
    assert np.sqrt(max(err * err - noise * noise, 0.0)) < 0.05, (err, noise)
    plain = _gl_image(write_textured_scene(tmp_path / "plain"))
    # on the checkered half, the cut cells turned red in both renderers
    left = np.zeros(a.shape[:2], bool)
    left[:, 4:20] = True
    redder = (a[..., 0] > 2.0 * a[..., 1]) & ~(plain[..., 0] > 2.0 * plain[..., 1]) & mask & left
    assert redder.sum() > 20
    np.testing.assert_array_less(b[redder, 1] * 2.0, b[redder, 0])


def test_spot_with_its_own_texture(tmp_path, shared_data, gl):
    # The shared cow and its 1024^2 PNG (copied beside the scene: the bake reads inside the scene's
    # folder): the texels read as an independent reader (Pillow) decodes them, and the textured
    # cow bakes, validates and renders in both renderers. The preview mip-maps a texture this
    # minified (16-32 texels a pixel) and the reference averages the texels over each pixel; they
    # differ by the mip filter's kernel against the pixel's box (7-12 % on the albedo alone),
    # so their pixels are not compared here (decision 170 records the numbers).
    import shutil

    from PIL import Image
    from pxr import Usd, UsdShade

    from material_scenes import connect, texture_node
    from sgbake.io.images import write_exr
    from sgbake.scene.procedural import sky_map
    from sgbake.scene.read import read_scene

    src = shared_data / "meshes"
    shutil.copy(src / "spot_texture.png", tmp_path / "spot_texture.png")
    write_exr(tmp_path / "sky.exr", sky_map(32, 16))
    res = sgbake("scene", "--env", tmp_path / "sky.exr", "--mesh", src / "spot_triangulated.obj", "-o",
                 tmp_path / "scene.usda", "-q")
    assert res.exit_code == 0, res.output
    stage = Usd.Stage.Open(str(tmp_path / "scene.usda"))
    material = UsdShade.Material.Get(stage, "/World/Materials/Material")
    surface = UsdShade.Shader.Get(stage, "/World/Materials/Material/PreviewSurface")
    connect(surface, "diffuseColor", texture_node(stage, material, "Albedo", "./spot_texture.png"))
    stage.GetRootLayer().Save()
    texture = read_scene(tmp_path / "scene.usda", meshes=False).materials["/World/Materials/Material"].textures[
        "diffuseColor"]
    pixels = np.asarray(Image.open(tmp_path / "spot_texture.png").convert("RGB"), np.float64) / 255.0
    want = np.where(pixels <= 0.04045, pixels / 12.92, ((pixels + 0.055) / 1.055) ** 2.4)
    assert texture.colorspace == "sRGB"
    np.testing.assert_allclose(texture.values, want, atol=1e-6)
    res = sgbake("bake", tmp_path / "scene.usda", "-o", tmp_path / "out", "-q", *TINY_CLI)
    assert res.exit_code == 0, res.output
    layer = tmp_path / "out" / "scene.sgbake.usda"
    assert sgbake("validate", layer, "-q").exit_code == 0
    for args in ((), ("--reference", "--spp", "4")):
        image = tmp_path / f"spot{len(args)}.exr"
        assert sgbake("render", layer, "-o", image, "--size", 32, "-q", *args).exit_code == 0
        assert np.all(np.isfinite(_read(image)))


def test_tangent_frame_of_the_floor():
    # the floor's st: s along +x, t along +z, normal +y; cross(n, +x) = -z, so w = -1
    from sgbake.render.textures import vertex_tangents
    from sgbake.scene.procedural import plane

    floor = plane(2.0, 4)
    frames = vertex_tangents(floor.positions, floor.normals, floor.uvs, floor.faces)
    np.testing.assert_allclose(frames, np.tile([1.0, 0.0, 0.0, -1.0], (len(frames), 1)), atol=1e-12)


def test_normal_map_agrees_and_tilts_the_shading(tmp_path, gl):
    # stripes across s whose tangent-space normals lean to (-s, +t) and (+s, -t) by 34 degrees:
    # under a sky with a sun to +x the stripes alternate dark and bright, in both renderers alike
    from pxr import Usd, UsdShade

    from material_scenes import connect, texture_node, write_png

    lean = np.array([[-0.6, 0.3, 1.0], [0.6, -0.3, 1.0]])  # along s and t: the bitangent counts
    lean /= np.linalg.norm(lean, axis=1, keepdims=True)
    stripes = np.repeat(lean[(np.arange(16) * 4 // 16) % 2][None], 16, axis=0)  # 4 stripes across s
    write_png(tmp_path / "bumps.png", (stripes + 1.0) / 2.0)
    scene = write_textured_scene(tmp_path)
    flat = _gl_image(scene)
    stage = Usd.Stage.Open(str(scene))
    material = UsdShade.Material.Get(stage, "/World/Geometry/TexLooks/Checker")
    surface = UsdShade.Shader.Get(stage, "/World/Geometry/TexLooks/Checker/Surface")
    connect(surface, "normal", texture_node(stage, material, "Bumps", "./bumps.png", colorspace="raw",
                                            scale=(2, 2, 2, 1), bias=(-1, -1, -1, 0)))
    stage.GetRootLayer().Save()
    err, noise, (a, b, mask) = _compare(scene, tmp_path)
    assert np.sqrt(max(err * err - noise * noise, 0.0)) < 0.05, (err, noise)
    left = (np.arange(48)[None, :] < 24) & mask  # the checkered (normal-mapped) half
    delta_gl, delta_ref = (a - flat)[..., 0][left], (b - flat)[..., 0][left]
    assert np.mean(np.abs(delta_gl)) > 0.1 * np.mean(flat[..., 0][left])  # the map shows
    assert np.corrcoef(delta_gl, delta_ref)[0, 1] > 0.9  # and shows alike
