"""Parity of runtime_glsl/sgbake/visibility.glsl (float32, Mesa llvmpipe) with its Python twins.

Both sides read the same atlas (normalized codes, as an R8/R16 UNORM texture holds them) with the
same layout; the GPU computes in float32, Python in float64 on the float32 inputs. Differences:
the octahedral coordinate (float32: about 2e-6 in uv, sphere.glsl's bound) moves a bilinear tap by
2e-6 * Rs texels, times the largest jump between neighbouring texels (about 0.6 rad at an
occluder's edge): below 2e-5 rad at Rs = 8 (measured 3e-6); the fraction then moves by at most
``sqrt(eta / 2 pi)`` times that: 4e-4 at eta = 2000 (measured 7e-6).
"""

from __future__ import annotations

import numpy as np
import pytest

from sgbake.visibility import bake_visibility, load
from sgbake.sphere import orthonormal_basis
from sgbake.visibility.runtime import (
    SsdfLayout, bend_axis, lobe_taps, ssdf_lookup, ssdf_texel, ssdf_texel_visible_fraction,
    ssdf_texel_visible_part, ssdf_vertex, ssdf_vertex_visible_fraction, ssdf_vertex_visible_part,
    ssdf_visible_fraction, ssdf_volume, ssdf_volume_visible_fraction, ssdf_volume_visible_part,
    ssdf_with_horizon,
)
from sgbake.scene.procedural import plane_with_box

pytestmark = pytest.mark.gl


@pytest.fixture(scope="module")
def baked(tmp_path_factory):
    from sgbake.io.images import read_image

    out = tmp_path_factory.mktemp("glsl")
    meshes = plane_with_box(6)
    res = bake_visibility(meshes, [0], "vertex", 16, 8, out_dir=out)
    pixels, attrs = read_image(res[0].path)
    atlas = pixels[..., 0] / 255.0  # what an R8 UNORM upload of the codes reads back
    return meshes, np.ascontiguousarray(atlas, np.float32), attrs, SsdfLayout.from_attributes(attrs), res[0].path


def _layout_glsl(layout):
    return (f"SgSsdfLayout L = SgSsdfLayout({layout.tile_size}, {layout.gutter}, {layout.stored_resolution}, "
            f"{layout.tiles_per_row}, vec2({layout.dequantize[0]!r}, {layout.dequantize[1]!r}));")


def _texture(atlas):
    return {"atlas": {"kind": "2d", "data": atlas[..., None], "filter": "nearest"}}


def _axes(rng, n):
    a = rng.normal(size=(n, 3))
    return (a / np.linalg.norm(a, axis=1, keepdims=True)).astype(np.float32)


def test_lookup_parity(gl, baked):
    meshes, atlas, attrs, layout, _ = baked
    rng = np.random.default_rng(0)
    n = 2000
    axis = _axes(rng, n)
    tile = rng.integers(0, meshes[0].vertex_count, n).astype(np.int32)
    got = gl.run(None, {"axis": axis, "tile": tile}, includes=("sgbake/visibility.glsl",),
                 textures=_texture(atlas), body=_layout_glsl(layout) + "result = sgSsdfLookup(atlas, L, tile, axis);")
    want = ssdf_lookup(atlas.astype(np.float64), layout, tile, axis.astype(np.float64))
    assert np.abs(got - want).max() < 2e-5


def test_vertex_interpolation_and_fraction_parity(gl, baked):
    meshes, atlas, attrs, layout, _ = baked
    rng = np.random.default_rng(1)
    n = 1000
    axis = _axes(rng, n)
    faces = meshes[0].faces[rng.integers(0, meshes[0].face_count, n)].astype(np.int32)
    bary = rng.dirichlet([1, 1, 1], n).astype(np.float32)
    eta = np.exp(rng.uniform(np.log(2), np.log(2000), n)).astype(np.float32)
    body = _layout_glsl(layout) + ("float d = sgSsdfVertex(atlas, L, ids, bary, axis);"
                                   "result = vec2(d, sgSsdfVisibleFraction(eta, d));")
    got = gl.run(None, {"axis": axis, "ids": faces, "bary": bary, "eta": eta}, output="vec2",
                 includes=("sgbake/visibility.glsl",), textures=_texture(atlas), body=body)
    d = ssdf_vertex(atlas.astype(np.float64), layout, faces, bary.astype(np.float64), axis.astype(np.float64))
    assert np.abs(got[:, 0] - d).max() < 2e-5
    frac = ssdf_visible_fraction(eta.astype(np.float64), d)
    # T's slope is at most sqrt(eta / 2 pi) = 18 at eta = 2000: 18 * 2e-5 = 4e-4 (measured 7e-6)
    assert np.abs(got[:, 1] - frac).max() < 5e-4


def test_volume_and_texel_parity(gl, baked):
    meshes, atlas, attrs, layout, _ = baked
    rng = np.random.default_rng(2)
    n = 800
    axis = _axes(rng, n)
    # the same atlas read as a 7 x 7 x 1 probe grid and as a 7 x 7 lightmap (49 ground vertices)
    dims = np.array([7, 7, 1])
    lo, hi = np.array([-1.0, 0.0, -1.0]), np.array([1.0, 1.0, 1.0])
    pos = rng.uniform(lo - 0.2, hi + 0.2, size=(n, 3)).astype(np.float32)  # also outside: clamps
    normal = _axes(rng, n)
    body = _layout_glsl(layout) + (
        "float d = sgSsdfVolume(atlas, L, ivec3(7, 7, 1), vec3(-1.0, 0.0, -1.0), vec3(1.0), pos, axis);"
        "result = vec2(d, sgSsdfWithHorizon(d, normal, axis));")
    got = gl.run(None, {"axis": axis, "pos": pos, "normal": normal}, output="vec2",
                 includes=("sgbake/visibility.glsl",), textures=_texture(atlas), body=body)
    a64 = atlas.astype(np.float64)
    d = ssdf_volume(a64, layout, dims, lo, hi, pos.astype(np.float64), axis.astype(np.float64))
    assert np.abs(got[:, 0] - d).max() < 2e-5
    assert np.abs(got[:, 1] - ssdf_with_horizon(d, normal.astype(np.float64), axis.astype(np.float64))).max() < 2e-5

    uv = rng.uniform(-0.1, 1.1, size=(n, 2)).astype(np.float32)
    body = _layout_glsl(layout) + "result = sgSsdfTexel(atlas, L, ivec2(7, 7), uv, axis);"
    got = gl.run(None, {"axis": axis, "uv": uv}, includes=("sgbake/visibility.glsl",),
                 textures=_texture(atlas), body=body)
    want = ssdf_texel(a64, layout, [7, 7], uv.astype(np.float64), axis.astype(np.float64))
    assert np.abs(got - want).max() < 2e-5


def test_lobe_taps_parity(gl):
    rng = np.random.default_rng(5)
    n = 500
    axis = _axes(rng, n)
    eta = np.exp(rng.uniform(np.log(0.01), np.log(60.0), n)).astype(np.float32)
    i = rng.integers(0, 32, n).astype(np.int32)
    got = gl.run(None, {"axis": axis, "eta": eta, "i": i}, output="vec3", includes=("sgbake/visibility.glsl",),
                 body="result = sgSsdfLobeTap(axis, eta, i, 32);")
    want = lobe_taps(axis.astype(np.float64), eta.astype(np.float64), 32)[np.arange(n), i]
    # float32 log/exp/cos/sin of the tap's angles on llvmpipe: measured 2.1e-5 at worst (a
    # direction error that moves a bilinear tap by 2e-5 * Rs / pi texels: negligible)
    assert np.abs(got - want).max() < 1e-4


def _lobe_inputs(meshes, seed, n):
    """Random lobes and shading points for the three domains (float32, as the GPU reads them)."""
    rng = np.random.default_rng(seed)
    return {"axis": _axes(rng, n), "normal": _axes(rng, n),
            "ids": meshes[0].faces[rng.integers(0, meshes[0].face_count, n)].astype(np.int32),
            "bary": rng.dirichlet([1, 1, 1], n).astype(np.float32),
            "eta": np.exp(rng.uniform(np.log(1), np.log(2000), n)).astype(np.float32),
            "uv": rng.uniform(-0.1, 1.1, size=(n, 2)).astype(np.float32),
            "pos": rng.uniform(-1.2, 1.2, size=(n, 3)).astype(np.float32)}


#: The three domains' GLSL calls on _lobe_inputs (a 7 x 7 lightmap and a 7 x 7 x 1 probe grid over
#: the same atlas), with the placeholder FN for VisibleFraction or VisiblePart.
_DOMAIN_CALLS = {
    "vertex": "sgSsdfVertexFN(atlas, L, ids, bary, normal, axis, eta)",
    "texel": "sgSsdfTexelFN(atlas, L, ivec2(7, 7), uv, normal, axis, eta)",
    "volume": "sgSsdfVolumeFN(atlas, L, ivec3(7, 7, 1), vec3(-1.0, 0.0, -1.0), vec3(1.0), pos, normal, axis, eta)",
}


def _domain_twins(atlas, layout, inp, part):
    """The Python twins of _DOMAIN_CALLS on float64 copies of the inputs."""
    a64 = atlas.astype(np.float64)
    x = {k: v.astype(np.float64) if v.dtype.kind == "f" else v for k, v in inp.items()}
    vertex, texel, volume = ((ssdf_vertex_visible_part, ssdf_texel_visible_part, ssdf_volume_visible_part) if part
                             else (ssdf_vertex_visible_fraction, ssdf_texel_visible_fraction,
                                   ssdf_volume_visible_fraction))
    return {"vertex": vertex(a64, layout, x["ids"], x["bary"], x["normal"], x["axis"], x["eta"]),
            "texel": texel(a64, layout, [7, 7], x["uv"], x["normal"], x["axis"], x["eta"]),
            "volume": volume(a64, layout, np.array([7, 7, 1]), np.array([-1.0, 0.0, -1.0]), np.ones(3), x["pos"],
                             x["normal"], x["axis"], x["eta"])}


def test_visible_fraction_parity(gl, baked):
    # broad lobes go through 32 taps, narrow ones through one direction; each tap's fraction has
    # slope at most sqrt(32 eta / 2 pi) = 16 in d (eta < 50): 16 * 2e-5 rad = 3.2e-4
    meshes, atlas, attrs, layout, _ = baked
    inp = _lobe_inputs(meshes, 6, 600)
    body = _layout_glsl(layout) + "result = vec3({}, {}, {});".format(
        *(c.replace("FN", "VisibleFraction") for c in _DOMAIN_CALLS.values()))
    got = gl.run(None, inp, output="vec3", includes=("sgbake/visibility.glsl",), textures=_texture(atlas), body=body)
    want = _domain_twins(atlas, layout, inp, part=False)
    for k, domain in enumerate(_DOMAIN_CALLS):
        assert np.abs(got[:, k] - want[domain]).max() < 5e-4, domain


def test_visible_part_parity(gl, baked):
    # The bent lookup's direction and fraction (sgSsdf*VisiblePart) against the Python twins. The
    # fraction is the VisibleFraction's (same tolerance). The direction: narrow lobes turn along a
    # forward-difference gradient over 0.1 rad, so the reads' float32 error (2e-5 rad) moves the
    # gradient by about 4e-4 and the direction by as much; broad lobes average 32 taps weighted by
    # fractions good to 3.2e-4. Measured: p99 3e-4 rad in every domain, largest 4e-4 (vertex),
    # 1.8e-3 (texel), 4.3e-3 rad (volume, whose reads switch between the probes' distance and the
    # horizon where the two are equal). Bounds: p99 1e-3, and at most one texel of a 256 cube face
    # (0.006 rad), the sharpest level the chain holds, so no lookup lands on another texel.
    meshes, atlas, attrs, layout, _ = baked
    inp = _lobe_inputs(meshes, 9, 600)
    want = _domain_twins(atlas, layout, inp, part=True)
    fractions = _domain_twins(atlas, layout, inp, part=False)
    ax = inp["axis"].astype(np.float64)
    turned = 0
    for domain, call in _DOMAIN_CALLS.items():
        got = gl.run(None, inp, output="vec4", includes=("sgbake/visibility.glsl",), textures=_texture(atlas),
                     body=_layout_glsl(layout) + f"result = {call.replace('FN', 'VisiblePart')};")
        bent, fraction = want[domain]
        np.testing.assert_array_equal(fraction, fractions[domain])  # the same estimator
        assert np.abs(got[:, 3] - fraction).max() < 5e-4, domain
        cos = np.clip(np.sum(got[:, :3] * bent, axis=1) / np.linalg.norm(got[:, :3], axis=1), -1.0, 1.0)
        angle = np.arccos(cos)
        assert np.percentile(angle, 99) < 1e-3 and angle.max() < 6e-3, domain
        assert np.all(np.isfinite(got))
        turned += int(np.sum(np.sum(bent * ax, axis=1) < np.cos(0.02)))
    assert turned > 100  # the data exercises the turn, not only unoccluded lobes


def test_bend_parity_and_range(gl):
    # sgSsdfBend in float32 against bend_axis over the ranges a runtime meets: sharpness 1e-4..1e5,
    # distances beyond +-pi/2 (clamped), gradients from 0 to 10 (saturated and steep), deep
    # occlusion (z down to -500, where phi/Phi would underflow as a plain ratio). Unit, finite,
    # at most pi/2 from the axis; float32 trigonometry and erfcx's exp keep the two within 1e-4.
    rng = np.random.default_rng(11)
    n = 4000
    axis = _axes(rng, n)
    eta = np.exp(rng.uniform(np.log(1e-4), np.log(1e5), n)).astype(np.float32)
    d = rng.uniform(-3.5, 3.5, n).astype(np.float32)
    g = np.where(rng.random((n, 2)) < 0.1, 0.0, rng.uniform(-10, 10, (n, 2))).astype(np.float32)
    got = gl.run(None, {"axis": axis, "eta": eta, "d": d, "g": g}, output="vec3", includes=("sgbake/visibility.glsl",),
                 body="vec3 t, b; sgSsdfBasis(axis, t, b); result = sgSsdfBend(axis, eta, d, g.x, g.y, t, b);")
    a64 = axis.astype(np.float64)
    t, b = orthonormal_basis(a64)
    want = bend_axis(a64, eta.astype(np.float64), d.astype(np.float64), g[:, 0].astype(np.float64),
                     g[:, 1].astype(np.float64), t, b)
    assert np.all(np.isfinite(got))
    np.testing.assert_allclose(np.linalg.norm(got, axis=1), 1.0, atol=1e-5)
    assert np.all(np.sum(want * a64, axis=1) >= -1e-6)  # at most pi/2 (axes are float32-unit)
    assert np.abs(got - want).max() < 1e-4


def test_runtime_twins_match_the_reader(baked):
    # The GPU-side twins on normalized codes and the reader on dequantized tiles are the same
    # numbers (float64 both): the layout in the header is all a runtime needs.
    meshes, atlas, attrs, layout, path = baked
    rng = np.random.default_rng(3)
    axis = _axes(rng, 300).astype(np.float64)
    tile = rng.integers(0, meshes[0].vertex_count, 300)
    asset = load(path)
    np.testing.assert_allclose(ssdf_lookup(atlas.astype(np.float64), layout, tile, axis),
                               asset.signed_distance(tile, axis), atol=1e-6)


@pytest.mark.glslang
def test_visibility_glsl_compiles_in_every_profile(glslang, tmp_path):
    import subprocess

    from sgbake.glsl.bundle import PROFILES, bundle

    body = """
uniform sampler2D atlas;
out vec4 color;
void main() {
    SgSsdfLayout L = SgSsdfLayout(18, 1, 16, 4, vec2(3.14159, -1.5708));
    vec3 a = normalize(vec3(0.3, 0.4, 0.5));
    float d = sgSsdfVertex(atlas, L, ivec3(0, 1, 2), vec3(0.2, 0.3, 0.5), a)
            + sgSsdfTexel(atlas, L, ivec2(4, 4), vec2(0.3), a)
            + sgSsdfWithHorizon(sgSsdfVolume(atlas, L, ivec3(2), vec3(0.0), vec3(1.0), vec3(0.5), a), a, a);
    color = vec4(sgSsdfVisibleFraction(20.0, d)
                 + sgSsdfVertexVisibleFraction(atlas, L, ivec3(0, 1, 2), vec3(0.2, 0.3, 0.5), a, a, 5.0)
                 + sgSsdfTexelVisibleFraction(atlas, L, ivec2(4, 4), vec2(0.3), a, a, 5.0)
                 + sgSsdfVolumeVisibleFraction(atlas, L, ivec3(2), vec3(0.0), vec3(1.0), vec3(0.5), a, a, 5.0));
}
"""
    for profile in PROFILES:
        src = bundle("sgbake/visibility.glsl", profile)
        if profile == "es300" and "precision highp sampler2D" not in src:
            src += "\nprecision highp sampler2D;\n"
        path = tmp_path / f"vis_{profile}.frag"
        path.write_text(src + body)
        proc = subprocess.run([glslang, "-S", "frag", str(path)], capture_output=True, text=True, timeout=60)
        assert proc.returncode == 0, f"{profile}:\n{proc.stdout}{proc.stderr}"
