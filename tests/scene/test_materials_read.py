"""Reading textured UsdPreviewSurface networks and GeomSubset materials (sgbake.scene.materials):
values against an independent decode of the texels the test wrote, the UsdTransform2d rule
worked by hand, alpha not multiplied in, bad textures as one-line errors, and the planner's
chain range from the texels."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sgbake.errors import InputError
from sgbake.scene.read import read_scene

from .material_scenes import checker, connect, preview_material, texture_node, write_png, write_textured_scene


def _srgb(c):
    # IEC 61966-2-1, written out here independently of the reader
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def test_checker_reads_as_its_texels_and_subsets_bind(tmp_path):
    scene = read_scene(write_textured_scene(tmp_path, roughness_texture="checker.png"))
    floor = scene.meshes[0]
    paths, per_face = floor.face_materials
    assert paths == ("/World/Geometry/TexLooks/Checker", "/World/Geometry/TexLooks/Red", None)
    centres = floor.mesh.positions[floor.mesh.faces].mean(axis=1)
    np.testing.assert_array_equal(per_face, np.where(centres[:, 0] < 0, 0, 1))
    material = scene.materials[paths[0]]
    diffuse, rough = material.textures["diffuseColor"], material.textures["roughness"]
    stored = np.round(checker(16, 4) * 255) / 255  # what an 8-bit PNG holds
    assert diffuse.colorspace == "sRGB" and rough.colorspace == "raw"
    np.testing.assert_allclose(diffuse.values, _srgb(stored), atol=1e-6)
    np.testing.assert_allclose(rough.values[..., 0], stored[..., 0], atol=1e-6)
    assert diffuse.wrap == ("repeat", "repeat") and diffuse.st == "st"
    assert material.roughness_range() == pytest.approx((stored.min(), stored.max()), abs=1e-6)
    assert material.is_specular and not scene.materials[paths[1]].is_specular
    assert floor.mesh.uvs is not None


def _network(tmp_path, pixels, **node):
    from pxr import Usd, UsdGeom, UsdShade

    write_png(tmp_path / "t.png", pixels)
    stage = Usd.Stage.CreateNew(str(tmp_path / "m.usda"))
    mesh = UsdGeom.Mesh.Define(stage, "/M")
    mesh.CreatePointsAttr([(0, 0, 0), (1, 0, 0), (0, 0, 1)])
    mesh.CreateFaceVertexCountsAttr([3])
    mesh.CreateFaceVertexIndicesAttr([0, 2, 1])
    material, surface = preview_material(stage, "/Looks/A")
    name = node.pop("input", "roughness")
    node.setdefault("output", "rgb" if name in ("diffuseColor", "specularColor") else "r")
    connect(surface, name, texture_node(stage, material, "T", "./t.png", **node))
    UsdShade.MaterialBindingAPI.Apply(mesh.GetPrim()).Bind(material)
    stage.GetRootLayer().Save()
    return tmp_path / "m.usda"


def test_alpha_is_not_multiplied_into_the_channels(tmp_path):
    # An 8-bit RGBA PNG packing roughness in R with alpha 0.25: OpenImageIO associates alpha by
    # default (R would read 0.2); the reader takes the channels as stored.
    pixels = np.zeros((2, 2, 4), np.float32)
    pixels[..., 0], pixels[..., 3] = 0.8, 0.25
    scene = read_scene(_network(tmp_path, pixels, output="r", colorspace="auto"), meshes=False)
    tex = scene.materials["/Looks/A"].textures["roughness"]
    # auto on an 8-bit RGBA image is sRGB for r, g, b (Hydra's rule), never for alpha
    np.testing.assert_allclose(tex.values, _srgb(np.round(0.8 * 255) / 255), atol=1e-6)
    (tmp_path / "a").mkdir()
    scene = read_scene(_network(tmp_path / "a", pixels, output="a"), meshes=False)
    np.testing.assert_allclose(scene.materials["/Looks/A"].textures["roughness"].values, np.round(0.25 * 255) / 255,
                               atol=1e-6)


def test_transform2d_by_hand(tmp_path):
    from sgbake.render.textures import transformed_st

    path = _network(tmp_path, np.ones((2, 2, 3)), transform=((2.0, 3.0), 90.0, (0.5, 0.25)))
    tex = read_scene(path, meshes=False).materials["/Looks/A"].textures["roughness"]
    # (1, 0) -> scale (2, 0) -> rotate 90 degrees counter-clockwise (0, 2) -> translate (0.5, 2.25);
    # (0, 1) -> (0, 3) -> (-3, 0) -> (-2.5, 0.25)
    np.testing.assert_allclose(transformed_st(tex, [[1.0, 0.0], [0.0, 1.0]]), [[0.5, 2.25], [-2.5, 0.25]], atol=1e-12)


@pytest.mark.parametrize("case, message", [
    ("missing", "not found"), ("udim", "UDIM tiles are not supported"), ("truncated", "texture"),
    ("empty", "empty"), ("zero", "texture"), ("channels", "gives 1 channels, not 3")])
def test_bad_textures_are_one_line_errors(tmp_path, case, message):
    kwargs = {}
    if case == "channels":
        kwargs = {"input": "diffuseColor", "output": "r"}
    path = _network(tmp_path, np.full((8, 8, 3), 0.5), **kwargs)
    png = tmp_path / "t.png"
    if case == "missing":
        png.unlink()
    elif case == "udim":
        text = path.read_text().replace("./t.png", "./t.<UDIM>.png")
        path.write_text(text)
    elif case == "truncated":
        png.write_bytes(png.read_bytes()[:40])
    elif case == "empty":
        png.write_bytes(b"")
    elif case == "zero":
        png.write_bytes(_png_header(0, 0))
    with pytest.raises(InputError) as err:
        read_scene(path)
    text = str(err.value)
    assert message in text and "\n" not in text and "/Looks/A" in text


def _png_header(width: int, height: int) -> bytes:
    """A PNG signature and IHDR chunk declaring ``width`` x ``height`` 8-bit RGB (PNG
    specification, 11.2.2), then an empty IEND: a 0 x 0 image as a damaged writer leaves it."""
    import struct
    import zlib

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)) + chunk(b"IEND", b"")


def test_planner_range_is_the_texels_range(tmp_path):
    from sgbake.lighting.params import chain_for_roughness
    from sgbake.scene.plan import BakeOptions, make_plan

    rough = np.linspace(0.1, 0.35, 16, dtype=np.float32).reshape(4, 4)
    write_png(tmp_path / "rough.png", np.repeat(rough[..., None], 3, axis=2))
    scene = read_scene(write_textured_scene(tmp_path, roughness_texture="rough.png"))
    stored = np.round(rough * 255) / 255  # 8 bits, raw
    plan = make_plan(scene, BakeOptions(lobes=2, base_size=64), occlusion=lambda meshes, index: False)
    stage = next(s for s in plan.stages if s.kind == "prefiltered")
    want_levels, want_base = chain_for_roughness([stored.min(), stored.max()], 64)
    assert stage.action == "bake" and "from roughness texels" in stage.reason
    assert f"roughness {stored.min():.3g}..{stored.max():.3g}" in stage.reason
    np.testing.assert_allclose(stage.params.sharpness, want_levels, rtol=1e-12)
    # the constant roughness 0.5 of the untextured fallback would give another chain
    assert chain_for_roughness([0.5], 64)[0] != want_levels


@settings(max_examples=60, deadline=None)
@given(c=st.floats(0.0, 1.0), s=st.floats(-3.0, 3.0), t=st.floats(-3.0, 3.0),
       mode=st.sampled_from(["repeat", "clamp", "black", "mirror"]))
def test_bilinear_is_a_bounded_mean(c, s, t, mode):
    # A bilinear look-up is a convex mix of texels (black: of texels and 0): within the texels'
    # range, finite, and exact on a constant texture away from black's border.
    from sgbake.render.textures import sample_bilinear

    rng = np.random.default_rng(int(c * 1e6))
    values = rng.uniform(0, 1, (5, 7, 2))
    got = sample_bilinear(values, [[s, t]], (mode, mode))
    assert np.all(np.isfinite(got))
    lo = 0.0 if mode == "black" else values.min()
    assert np.all(got >= lo - 1e-12) and np.all(got <= values.max() + 1e-12)
    flat = sample_bilinear(np.full((5, 7, 1), c), [[s, t]], (mode, mode))
    if mode != "black" or (0.5 / 7 <= s <= 1 - 0.5 / 7 and 0.5 / 5 <= t <= 1 - 0.5 / 5):
        assert flat[0, 0] == pytest.approx(c, abs=1e-12)
    assert math.isfinite(float(flat[0, 0]))


@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 2 ** 31), workflow=st.booleans(), ior=st.floats(1.0, 4.0), n=st.integers(1, 40))
def test_point_terms_are_the_rule_at_each_point(seed, workflow, ior, n):
    # Texel-driven inputs over (and past) what textures hold after scale and bias: the rule at
    # many points is the scalar rule at each, bit for bit, and never NaN or infinite.
    from sgbake.render.shade import preview_surface_point_terms, preview_surface_terms

    rng = np.random.default_rng(seed)
    inputs = {"diffuseColor": rng.uniform(0, 1, (n, 3)), "specularColor": rng.uniform(0, 1, (n, 3)),
              "metallic": rng.uniform(-0.5, 1.5, n), "roughness": rng.uniform(-0.5, 1.5, n), "ior": ior,
              "useSpecularWorkflow": int(workflow)}
    kd, f0, rough = preview_surface_point_terms(inputs, n)
    assert np.all(np.isfinite(kd)) and np.all(np.isfinite(f0)) and np.all((rough >= 0) & (rough <= 1))
    for i in range(n):
        one = preview_surface_terms({k: (v[i] if isinstance(v, np.ndarray) else v) for k, v in inputs.items()})
        np.testing.assert_array_equal(kd[i], one[0])
        np.testing.assert_array_equal(f0[i], one[1])
        assert rough[i] == one[2]
