"""The GL runtime (shade.glsl through sgbake.render.gl on Mesa llvmpipe) against the reference.

The environment is built from known SG lobes (an almost-constant sky lobe plus a sun-like lobe),
so the lighting fit is exact and the comparison measures what the runtime approximates: the
irradiance of each lobe, the J-lobe BRDF and the prefiltered lighting of eq. (18)-(21). The chain
is the lighting stage's cube mip chain, written to EXR and read back by ``load_prefiltered``: the
same file and reader a baked scene gives the preview.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from render_helpers import box, scene_of, uv_sphere
from sgbake.render.camera import Camera
from sgbake.render.inputs import Lighting, brdf_lut, prefiltered_from_latlong
from sgbake.render.metrics import relative_rmse
from sgbake.render.reference import Environment, Materials, render_reference

LOBE_AXIS = np.array([[0.0, 1.0, 0.0], [0.3, 0.8, 0.5]])
LOBE_AXIS = LOBE_AXIS / np.linalg.norm(LOBE_AXIS, axis=1, keepdims=True)
LOBE_SHARPNESS = np.array([0.3, 20.0])
LOBE_AMPLITUDE = np.array([[0.4, 0.45, 0.5], [10.0, 8.0, 6.0]])
W = H = 64
# 16 cos(theta_o) nodes, 20 roughness nodes 0.05 apart (0.2 and 0.5 fall on nodes: the table's
# roughness interpolation is the BRDF stage's to measure; with 8 rows it adds 4 % at 0.5).
LUT_RESOLUTION = (16, 20)


def _env_pixels(height=64):
    from sgbake.sphere import latlong_directions

    d = latlong_directions(2 * height, height)
    out = np.zeros((height, 2 * height, 3))
    for a, s, mu in zip(LOBE_AXIS, LOBE_SHARPNESS, LOBE_AMPLITUDE):
        out += mu * np.exp(s * (d @ a - 1.0))[..., None]
    return out


@pytest.fixture(scope="module")
def lighting(tmp_path_factory):
    from sgbake.lighting import load_prefiltered, write_prefiltered
    from sgbake.lighting.prefilter import PrefilteredChain

    px = _env_pixels()
    # Face size 128 at level 0 (eta 1024, the sharpest lobe the glossy tests' BRDF lobes reach)
    # down to 1 texel (eta 1/16): 8 mips, a factor 4 in sharpness apart.
    env = prefiltered_from_latlong(px, base_size=128, levels=8)
    path = tmp_path_factory.mktemp("chain") / "prefiltered.exr"
    write_prefiltered(path, PrefilteredChain([lv.astype(np.float32) for lv in env.levels], env.sharpness))
    return px, Lighting(LOBE_AXIS, LOBE_SHARPNESS, LOBE_AMPLITUDE, load_prefiltered(path))


@pytest.fixture(scope="module")
def renderers(gl):
    from sgbake.render.gl import GLRenderer

    out = {k: GLRenderer(k, ctx=gl.ctx) for k in ("tokuyoshi", "cosine")}
    yield out
    for r in out.values():
        r.release()


def _sphere_scene(kd, f0, roughness):
    v, n, f = uv_sphere(rings=32, segments=64)
    mats = Materials.single(kd=kd, f0=f0, roughness=roughness)
    return [(v, n, f, 0)], mats


def _compare(renderers, lighting, kd, f0, roughness, irradiance, spp=128):
    px, light = lighting
    meshes, mats = _sphere_scene(kd, f0, roughness)
    cam = Camera.look_at((0, 0.5, 3.5), (0, 0, 0), fov_y_degrees=40)
    ref = render_reference(scene_of(*meshes, materials=mats), Environment.from_latlong(px), cam, W, H,
                           spp=spp, seed=7)
    img, _ = renderers[irradiance].render(meshes, [dict(diffuseColor=kd, specularColor=f0, roughness=roughness,
                                                        useSpecularWorkflow=1)], light, brdf_lut(resolution=LUT_RESOLUTION), cam, W, H)
    return img, ref


def test_white_furnace_gl(renderers):
    # Uniform environment L = 1 as one lobe of sharpness ~0 (amplitude 1, eta 1e-4: G = 1 within
    # 2e-4): an unoccluded Lambert surface gives kd L with Tokuyoshi 2024's irradiance (its error
    # bound: 1e-3 of the energy). The seed's cosine SG gives kd L (∫ cosine SG)/pi instead,
    # 2 pi 1.170 (1 - e^{-4.266})/2.133 / pi = 1.0816: 8 % too bright, its known bias under a
    # uniform sky (Iwasaki 2013, eq. (16); the integral is eq. (7)).
    from sgbake.lighting import PrefilteredEnvironment

    chain = PrefilteredEnvironment([np.ones((6, 8 >> m, 8 >> m, 3)) for m in range(4)], [64.0, 16.0, 4.0, 1.0])
    light = Lighting(np.array([[0.0, 1.0, 0.0]]), np.array([1e-4]), np.array([[1.0, 1.0, 1.0]]), chain)
    meshes, _ = _sphere_scene((0.5, 0.7, 0.9), (0, 0, 0), 0.5)
    cam = Camera.look_at((0, 0, 3.5), (0, 0, 0), fov_y_degrees=40)
    cosine_gain = 2 * np.pi * 1.170 * -np.expm1(-2 * 2.133) / 2.133 / np.pi
    for name, gain, tol in (("tokuyoshi", 1.0, 2e-3), ("cosine", cosine_gain, 1e-3)):
        img, _ = renderers[name].render(meshes, [dict(diffuseColor=(0.5, 0.7, 0.9), useSpecularWorkflow=1)],
                                        light, None, cam, 32, 32)
        cov = img[..., 3] > 0
        assert cov.sum() > 200
        np.testing.assert_allclose(img[cov][:, :3], gain * np.tile([0.5, 0.7, 0.9], (cov.sum(), 1)), rtol=tol)


def test_diffuse_against_reference(renderers, lighting):
    img, ref = _compare(renderers, lighting, (0.8, 0.8, 0.8), (0, 0, 0), 0.5, "tokuyoshi")
    err = relative_rmse(img, ref)
    # Done-criterion of issue #7: at most 3 % on diffuse (the reference's own noise at 128 spp is
    # about 1 %, measured as the difference of two seeds / sqrt(2)).
    assert err < 0.03, err
    # The seed's single cosine SG is measurably worse on the same picture (its 16 % irradiance
    # excess for sharp lights): the better fit must win.
    img_cos, _ = _compare(renderers, lighting, (0.8, 0.8, 0.8), (0, 0, 0), 0.5, "cosine", spp=1)
    assert relative_rmse(img_cos, ref) > err


@pytest.mark.parametrize("roughness", [0.2, 0.5])
def test_glossy_against_reference(renderers, lighting, roughness):
    img, ref = _compare(renderers, lighting, (0.05, 0.05, 0.05), (0.9, 0.8, 0.7), roughness, "tokuyoshi",
                        spp=256)
    err = relative_rmse(img, ref)
    # Done-criterion of issue #7: at most 5 % on glossy materials, roughness 0.2 to 0.5. Measured
    # with the baked cube chain (8 levels, face 128 at eta 1024): 2.1 % (0.2) and 4.0 % (0.5, of
    # which about 2 % is the reference's noise at this spp and 2 % a mean bias of the 3-lobe fit,
    # darkest at grazing view); the lat-long chain it replaced gave 2.3 % and 4.0 %.
    assert err < 0.05, err


def test_coverage_matches_reference(renderers, lighting):
    # The rasterizer and the ray tracer see the same pixels (both sample pixel centres): at most a
    # few silhouette pixels differ where a centre grazes the tessellated edge.
    img, ref = _compare(renderers, lighting, (0.5, 0.5, 0.5), (0, 0, 0), 0.5, "tokuyoshi", spp=1)
    assert np.sum((img[..., 3] > 0.5) != (ref[..., 3] > 0.5)) <= 0.01 * W * H


def _bake_ssdf(tmp_path, meshes, resolution=16, domain="vertex"):
    """SSDF of every mesh through the visibility stage (any domain; a probe volume is one asset
    that every mesh reads); None where unoccluded."""
    from sgbake.io.meshes import Mesh
    from sgbake.render.gl import MeshSsdf
    from sgbake.visibility import bake_visibility, load

    ms = [Mesh(np.asarray(v, float), np.asarray(f, np.int64), np.asarray(n, float), name=f"m{k}")
          for k, (v, n, f, _) in enumerate(meshes)]
    results = bake_visibility(ms, domain=domain, resolution=resolution, out_dir=tmp_path, threads=2)
    if domain == "volume":
        asset = load(results[0].path)
        return [MeshSsdf.from_asset(asset, v) for (v, _, _, _) in meshes]
    out = []
    for res, (v, _, _, _) in zip(results, meshes):
        out.append(None if res.domain == "none" else MeshSsdf.from_asset(load(res.path), v))
    return out


def test_sealed_surface_is_dark_in_gl(renderers, lighting, tmp_path):
    # A sphere sealed inside a closed room (a box with inward normals: an SSDF describes the side
    # its normal faces), seen by a camera inside: every visible surface is enclosed, so the SSDF says "occluded" in every direction and the picture is (almost)
    # black. "Almost": the SSDF's great-circle model saturates at d = -pi/2, where a lobe keeps
    # T(eta, -pi/2) = e^-eta / (1 + e^-eta) of its mass (8 % for the sky's product lobe, eta about
    # 2.4; nothing for the sharp sun lobe). Measured 3.8 % of the lit sphere's mean radiance; bound
    # 5 % (the reference gives exactly 0: test_reference.py). Without the SSDF it would be 100 %.
    _, light = lighting
    sv, sn, sf = uv_sphere(radius=0.4, rings=16, segments=32)
    bv, bn, bf = box((-1.5, -1.5, -1.5), (1.5, 1.5, 1.5), inward=True)
    meshes = [(sv, sn, sf, 0), (bv, bn, bf, 0)]
    vis = _bake_ssdf(tmp_path, meshes)
    assert vis[0] is not None and vis[1] is not None  # both are occluded: both have an SSDF
    cam = Camera.look_at((0, 0.2, 1.3), (0, 0, 0), fov_y_degrees=60)
    mat = [dict(diffuseColor=(0.8, 0.8, 0.8), specularColor=(0.5, 0.5, 0.5), roughness=0.4, useSpecularWorkflow=1)]
    r = renderers["tokuyoshi"]
    dark, _ = r.render(meshes, mat, light, brdf_lut(resolution=LUT_RESOLUTION), cam, 32, 32, visibility=vis)
    lit, _ = r.render(meshes[:1], mat, light, brdf_lut(resolution=LUT_RESOLUTION), cam, 32, 32)
    cov = lit[..., 3] > 0
    assert np.all(dark[..., 3] > 0)  # the box fills the view
    assert dark[..., :3].max() < 0.05 * lit[..., :3][cov].mean(), (dark[..., :3].max(), lit[..., :3][cov].mean())


#: Bounds of the occluded scene's error per SSDF domain: measured 0.045 (vertex), 0.045 (texel),
#: 0.044 (volume) against 0.174 unoccluded; the reference's own noise at 128 spp is about 0.01.
OCCLUDED_BOUNDS = {"vertex": 0.07, "texel": 0.07, "volume": 0.07}


@pytest.mark.parametrize("domain", ["vertex", "texel", "volume"])
def test_occluded_scene_against_reference(renderers, lighting, tmp_path, domain):
    # A sphere resting on a floor: contact shadow and occluded sky. With the SSDF the runtime
    # must be closer to the reference than without it, and within the bound measured here
    # (the SG visibility split of eq. (17)/(20) and a 16x16 ray map per sample are the limits;
    # the volume's probes add parallax: they see from the grid nodes, not from the surface).
    # Every domain goes through the same preview code an `sgbake render` of a baked layer runs.
    px, light = lighting
    sv, sn, sf = uv_sphere(centre=(0, 0.6, 0), radius=0.6, rings=24, segments=48)
    from render_helpers import grid_quad

    fv, fn, ff = grid_quad(size=4.0, cells=24)
    meshes = [(sv, sn, sf, 0), (fv, fn, ff, 1)]
    vis = _bake_ssdf(tmp_path, meshes, domain=domain)
    assert all(v is not None and v.domain == domain for v in vis)
    mats_gl = [dict(diffuseColor=(0.7, 0.6, 0.5), useSpecularWorkflow=1), dict(diffuseColor=(0.5, 0.5, 0.5), useSpecularWorkflow=1)]
    mats = Materials([[0.7, 0.6, 0.5], [0.5, 0.5, 0.5]], [[0, 0, 0], [0, 0, 0]], [0.5, 0.5])
    cam = Camera.look_at((0.0, 1.8, 3.4), (0, 0.4, 0), fov_y_degrees=40)
    ref = render_reference(scene_of(*meshes, materials=mats), Environment.from_latlong(px), cam, W, H, spp=128, seed=2)
    r = renderers["tokuyoshi"]
    with_vis, _ = r.render(meshes, mats_gl, light, None, cam, W, H, visibility=vis)
    without, _ = r.render(meshes, mats_gl, light, None, cam, W, H)
    e_vis, e_none = relative_rmse(with_vis, ref), relative_rmse(without, ref)
    assert e_vis < 0.7 * e_none, (e_vis, e_none)
    assert e_vis < OCCLUDED_BOUNDS[domain], e_vis


def test_no_chain_shades_no_specular(renderers, lighting):
    # A diffuse-only bake has no prefiltered chain: the runtime must shade J = 0 (diffuse only),
    # which is exactly the render without a BRDF LUT, and the Python twin agrees. The same
    # material with the chain must differ (the specular term is there): the test can fail both ways.
    from sgbake.render.shade import sg_shade

    _, light = lighting
    no_chain = Lighting(light.axis, light.sharpness, light.amplitude, None)
    meshes, _ = _sphere_scene((0.3, 0.3, 0.3), (0.9, 0.8, 0.7), 0.3)
    mat = [dict(diffuseColor=(0.3, 0.3, 0.3), specularColor=(0.9, 0.8, 0.7), roughness=0.3, useSpecularWorkflow=1)]
    cam = Camera.look_at((0, 0.5, 3.5), (0, 0, 0), fov_y_degrees=40)
    lut = brdf_lut(resolution=LUT_RESOLUTION)
    r = renderers["tokuyoshi"]
    got, _ = r.render(meshes, mat, no_chain, lut, cam, 32, 32)
    diffuse_only, _ = r.render(meshes, mat, no_chain, None, cam, 32, 32)
    with_chain, _ = r.render(meshes, mat, light, lut, cam, 32, 32)
    np.testing.assert_array_equal(got, diffuse_only)
    cov = got[..., 3] > 0
    assert np.mean(with_chain[cov][:, :3]) > 1.2 * np.mean(got[cov][:, :3])
    n = np.array([[0.0, 1.0, 0.0]])
    np.testing.assert_array_equal(sg_shade(n, n, 0.3, (0.9, 0.8, 0.7), 0.3, no_chain, lut),
                                  sg_shade(n, n, 0.3, (0.9, 0.8, 0.7), 0.3, no_chain, None))


def test_many_lobes_block(gl, lighting):
    # A bake may carry more lobes than lighting.glsl's default 64: the renderer compiles the block
    # for them (128 here). Splitting every lobe into 50 equal copies (100 lobes) is the same light
    # (the mixture is linear in the amplitudes), so the image must match the 2-lobe render to
    # float32 summation order: 1e-5 relative.
    from sgbake.render.gl import GLRenderer, block_lobes

    _, light = lighting
    many = Lighting(np.repeat(light.axis, 50, axis=0), np.repeat(light.sharpness, 50),
                    np.repeat(light.amplitude, 50, axis=0) / 50.0, light.prefiltered)
    assert block_lobes(100) == 128 and block_lobes(3) == 64
    meshes, _ = _sphere_scene((0.8, 0.8, 0.8), (0, 0, 0), 0.5)
    mat = [dict(diffuseColor=(0.8, 0.8, 0.8), useSpecularWorkflow=1)]
    cam = Camera.look_at((0, 0.5, 3.5), (0, 0, 0), fov_y_degrees=40)
    wide = GLRenderer(ctx=gl.ctx, max_lobes=100)
    small = GLRenderer(ctx=gl.ctx)
    try:
        a, _ = wide.render(meshes, mat, many, None, cam, 24, 24)
        b, _ = small.render(meshes, mat, light, None, cam, 24, 24)
        from sgbake.errors import UsageError

        with pytest.raises(UsageError, match="max_lobes=128"):
            small.render(meshes, mat, many, None, cam, 24, 24)
    finally:
        wide.release()
        small.release()
    np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-7)


def test_chain_must_be_a_mip_chain(renderers, lighting):
    # Level m of the cube-mip-strip must be S_0 >> m a side to be mip m of one cube texture.
    from sgbake.errors import AssetError
    from sgbake.lighting import PrefilteredEnvironment

    _, light = lighting
    bad = PrefilteredEnvironment([np.ones((6, 8, 8, 3)), np.ones((6, 8, 8, 3))], [16.0, 4.0])
    meshes, _ = _sphere_scene((0.5, 0.5, 0.5), (0, 0, 0), 0.5)
    with pytest.raises(AssetError, match="level 1"):
        renderers["tokuyoshi"].render(meshes, [dict(diffuseColor=(0.5,) * 3)],
                                      Lighting(light.axis, light.sharpness, light.amplitude, bad), None,
                                      Camera.look_at((0, 0, 3.5), (0, 0, 0)), 8, 8)


def test_stale_texel_asset_is_refused(tmp_path):
    # A lightmap baked for one mesh, drawn on another (moved) mesh: its covered texels no longer
    # lie on the mesh, and the preview must refuse it with the asset's path, not draw garbage.
    from render_helpers import grid_quad

    from sgbake.errors import AssetError
    from sgbake.render.gl import MeshSsdf
    from sgbake.visibility import load

    sv, sn, sf = uv_sphere(centre=(0, 0.6, 0), radius=0.6, rings=8, segments=16)
    fv, fn, ff = grid_quad(size=4.0, cells=4)
    vis = _bake_ssdf(tmp_path, [(sv, sn, sf, 0), (fv, fn, ff, 1)], resolution=8, domain="texel")
    assert vis[1].domain == "texel" and vis[1].uv_faces.shape[1] == 3
    asset = load(tmp_path / "m1.ssdf.exr")
    with pytest.raises(AssetError) as info:
        MeshSsdf.from_asset(asset, fv + np.array([10.0, 0.0, 0.0]))
    assert str(asset.path) in str(info.value)
    # the same asset on its own mesh is accepted and draws the lightmap's triangles
    ok = MeshSsdf.from_asset(asset, fv)
    pos, nrm, uv, ids = ok.geometry(fv, fn, ff)
    assert pos.shape == (3 * len(ok.uv_faces), 3) and uv.shape == (len(pos), 2) and np.all((uv >= 0) & (uv <= 1))


def _synthetic_tiles(count, resolution=8, gutter=1, seed=0):
    """SSDF tiles ``(count, R + 2 g, R + 2 g)`` float32 whose distances vary with direction and
    from tile to tile (a horizon tilted per sample, in radians): made-up data, read the same way
    by the GLSL runtime and its Python twin, so a parity test needs no bake."""
    from sgbake.sphere import octahedral_to_direction

    rng = np.random.default_rng(seed)
    size = resolution + 2 * gutter
    c = (np.arange(size) - gutter + 0.5) / resolution  # gutter texels land outside [0, 1]: any value
    u, v = np.meshgrid(np.clip(c, 0.0, 1.0), np.clip(c, 0.0, 1.0))
    w = octahedral_to_direction(u, v)
    tilt = rng.normal(size=(count, 3)) * 0.5 + [0.0, 1.0, 0.0]
    tilt /= np.linalg.norm(tilt, axis=1, keepdims=True)
    d = np.arcsin(np.clip(np.einsum("yxc,sc->syx", w, tilt), -1, 1)) - rng.uniform(0.0, 0.4, (count, 1, 1))
    return d.astype(np.float32)


def _floor_frame(gl, floor, vis, light, lut, cam, material, spheres):
    """The example shader's 40 x 40 frame of one floor quad with SSDF ``vis`` (and ``spheres``),
    the reference tracer's primary hits of the same pixels, and the hits away from the lightmap's
    texel-centre clamp at the floor's rim and from the quad's edge (``|x|, |z| < 1.6``)."""
    from sgbake.render.gl import GLRenderer
    from sgbake.render.reference import intersect

    v, n, f = floor
    kd, f0, roughness = material
    r = GLRenderer("tokuyoshi", ctx=gl.ctx)
    try:
        img, _ = r.render([(v, n, f, 0)], [dict(diffuseColor=kd, specularColor=f0, roughness=roughness,
                                                useSpecularWorkflow=1)], light, lut, cam, 40, 40, visibility=[vis],
                          spheres=spheres)
    finally:
        r.release()
    o, d = cam.rays(40, 40)
    hits = intersect(scene_of((v, n, f, 0), materials=Materials.single()), o.reshape(-1, 3), d.reshape(-1, 3))
    return img, hits, np.all(np.abs(hits.points[:, [0, 2]]) < 1.6, axis=1)


@pytest.mark.parametrize("domain, spheres", [("texel", None), ("volume", None), ("volume", "spheres")])
def test_texel_and_volume_domains_match_python_twin(gl, lighting, domain, spheres):
    # The example shader's texel-domain (lightmap) and volume-domain (probe grid) paths, as the
    # preview draws them (sgbake.render.gl: the lightmap's own triangles with sgLightmapUv; the
    # grid read at the fragment's world position), against sg_shade with the Python twins of the
    # same lookups (ssdf_texel_visible_part / ssdf_volume_visible_part; bent lookup on, the
    # example's default), per pixel. A floor whose lightmap coordinates are affine in position,
    # so a ray hit's coordinates are known exactly; made-up SSDF tiles (no bake). Diffuse and
    # glossy terms both, so the product lobes (diffuse) and the BRDF lobes' bent reads are used.
    # With spheres: the dynamic occluders' fraction multiplies the SSDF's (SGBAKE_SHADE_OCCLUDERS),
    # the bent direction stays the SSDF's (sg_shade(position=, occluders=)).
    from functools import partial

    from render_helpers import grid_quad

    from sgbake.render.gl import MeshSsdf
    from sgbake.render.shade import sg_shade
    from sgbake.visibility import runtime as vr
    from sgbake.visibility.asset import pack_atlas

    _, light = lighting
    v, n, f = grid_quad(size=4.0, cells=8)
    if domain == "texel":
        size = (6, 5)
        uvs = ((v[:, [0, 2]] + 2.0) / 4.0).astype(np.float32)
        atlas, per_row = pack_atlas(_synthetic_tiles(size[0] * size[1]))
        vis = MeshSsdf("texel", atlas, 10, 1, 8, per_row, uv_vertex=np.arange(len(v)), uv_faces=f, uvs=uvs,
                       lightmap_size=size)
    else:
        dims, box_ = np.array([3, 2, 4]), np.array([[-2.0, -0.5, -2.0], [2.0, 1.5, 2.0]])
        atlas, per_row = pack_atlas(_synthetic_tiles(int(np.prod(dims)), seed=1))
        vis = MeshSsdf("volume", atlas, 10, 1, 8, per_row, dims=dims, box=box_)
    layout = vr.SsdfLayout(10, 1, 8, per_row, (1.0, 0.0))
    cam = Camera.look_at((0.3, 2.2, 2.6), (0, 0, 0), fov_y_degrees=45)
    kd, f0, roughness = (0.5, 0.45, 0.4), (0.6, 0.6, 0.6), 0.3
    lut = brdf_lut(resolution=LUT_RESOLUTION)
    occluders = None if spheres is None else np.array([[0.3, 0.5, 0.2, 0.35], [-0.8, 0.9, -0.4, 0.5]])
    img, hits, sel = _floor_frame(gl, (v, n, f), vis, light, lut, cam, (kd, f0, roughness), occluders)
    p, nn, wo = hits.points[sel], hits.shading_normals[sel], hits.wo[sel]
    if domain == "texel":
        uv = (p[:, [0, 2]] + 2.0) / 4.0
        part = partial(vr.ssdf_texel_visible_part, atlas, layout, size)
        args = lambda lead: (uv.reshape(lead + (2,)), nn.reshape(lead + (3,)))  # noqa: E731
    else:
        part = partial(vr.ssdf_volume_visible_part, atlas, layout, dims, box_[0], box_[1])
        args = lambda lead: (p.reshape(lead + (3,)), nn.reshape(lead + (3,)))  # noqa: E731

    def visibility(axis, sharpness):  # diffuse: axis (N, K, 3)
        return part(*args((len(p), 1)), axis, sharpness)[1]

    def visible_part(axis, sharpness):  # specular: axis (J, N, 3)
        return part(*args((1, len(p))), axis, sharpness)

    want = sg_shade(nn, wo, kd, f0, roughness, light, lut, visibility=visibility, visible_part=visible_part,
                    position=p, occluders=occluders)
    plain = sg_shade(nn, wo, kd, f0, roughness, light, lut)
    mask = hits.mask.copy()
    mask[hits.mask] = sel
    got = img.reshape(-1, 4)[mask, :3]
    assert len(got) > 400
    assert np.abs(want - plain).max() > 0.1 * np.abs(plain).max()  # the SSDF changes the picture
    # float32 against float64 (the same paths as test_shade_parity.py's): measured worst pixel
    # 2.3e-6 (texel) and 8.4e-7 (volume) of its value; the bound keeps a factor ~100. With the
    # spheres, the occluder parity bound of test_shade_parity.py.
    from test_shade_parity import OCCLUDER_PARITY

    err = np.abs(got - want) / (np.abs(want) + 1e-2 * np.abs(want).max())
    assert err.max() < (2e-4 if spheres is None else OCCLUDER_PARITY), err.max()


def test_occluder_block_layout_and_errors():
    # The SgbakeOccluders block (std140): ivec4 count (x = M), then vec4 spheres[MAX], unused
    # slots zero; bad input is a UsageError naming the problem, never a partial upload.
    from sgbake.errors import UsageError
    from sgbake.render.gl import occluder_block

    spheres = np.array([[1.0, 2.0, 3.0, 0.5], [-1.0, 0.0, 0.25, 2.0]])
    block = occluder_block(spheres, 4)
    assert len(block) == 16 + 16 * 4
    assert np.frombuffer(block[:16], np.int32).tolist() == [2, 0, 0, 0]
    body = np.frombuffer(block[16:], np.float32).reshape(4, 4)
    np.testing.assert_array_equal(body[:2], spheres)
    assert not body[2:].any()
    assert np.frombuffer(occluder_block(np.zeros((0, 4)), 4)[:16], np.int32)[0] == 0
    for bad, message in ((np.zeros((5, 4)), "exceed SGBAKE_OCCLUDERS_MAX = 4"), (np.zeros((2, 3)), "(M, 4)"),
                         (np.array([[0.0, 0.0, 0.0, -1.0]]), "radii >= 0"),
                         (np.array([[np.nan, 0.0, 0.0, 1.0]]), "finite")):
        with pytest.raises(UsageError, match=re.escape(message)):
            occluder_block(bad, 4)


def test_moving_receiver_matches_python_twin(gl, lighting):
    # A moving prim as the preview draws it (sgbake:visibility:space local): its own texel SSDF is
    # read with the directions rotated into its frame (sgSsdfFrame; the bent direction rotated
    # back), the static scene's probe volume multiplies each lobe by sgSsdfSceneShare, and the
    # spheres given for this mesh (a list, one per mesh) multiply as for any receiver. Against
    # sg_shade with the same Python twins: ssdf_texel_visible_part at R-rotated axes and normals,
    # ssdf_volume_visible_part's fraction through scene_share, lobe_visibility. Made-up tiles.
    from render_helpers import grid_quad

    from sgbake.render.gl import MeshSsdf
    from sgbake.render.shade import sg_shade
    from sgbake.visibility import runtime as vr
    from sgbake.visibility.asset import pack_atlas

    _, light = lighting
    v, n, f = grid_quad(size=4.0, cells=8)
    size = (6, 5)
    uvs = ((v[:, [0, 2]] + 2.0) / 4.0).astype(np.float32)
    own_atlas, own_row = pack_atlas(_synthetic_tiles(size[0] * size[1], seed=3))
    dims, box_ = np.array([3, 2, 4]), np.array([[-2.0, -0.5, -2.0], [2.0, 1.5, 2.0]])
    scene_atlas, scene_row = pack_atlas(_synthetic_tiles(int(np.prod(dims)), seed=4))
    angle = 0.7  # the prim turned about an oblique axis: world -> frame is R
    k = np.array([0.3, 1.0, -0.2]) / np.linalg.norm([0.3, 1.0, -0.2])
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    rot = np.eye(3) + np.sin(angle) * kx + (1 - np.cos(angle)) * kx @ kx
    scene = MeshSsdf("volume", scene_atlas, 10, 1, 8, scene_row, dims=dims, box=box_)
    vis = MeshSsdf("texel", own_atlas, 10, 1, 8, own_row, uv_vertex=np.arange(len(v)), uv_faces=f, uvs=uvs,
                   lightmap_size=size, frame=rot, scene=scene)
    own = vr.SsdfLayout(10, 1, 8, own_row, (1.0, 0.0))
    world = vr.SsdfLayout(10, 1, 8, scene_row, (1.0, 0.0))
    cam = Camera.look_at((0.3, 2.2, 2.6), (0, 0, 0), fov_y_degrees=45)
    kd, f0, roughness = (0.5, 0.45, 0.4), (0.6, 0.6, 0.6), 0.3
    lut = brdf_lut(resolution=LUT_RESOLUTION)
    others = np.array([[0.3, 0.5, 0.2, 0.35], [-0.8, 0.9, -0.4, 0.5]])
    img, hits, sel = _floor_frame(gl, (v, n, f), vis, light, lut, cam, (kd, f0, roughness), [others])
    p, nn, wo = hits.points[sel], hits.shading_normals[sel], hits.wo[sel]
    uv = (p[:, [0, 2]] + 2.0) / 4.0

    def part(lead, axis, sharpness):
        frame_axis = axis @ rot.T
        frame_normal = (nn @ rot.T).reshape(lead + (3,))
        bent, fraction = vr.ssdf_texel_visible_part(own_atlas, own, size, uv.reshape(lead + (2,)), frame_normal,
                                                     frame_axis, sharpness)
        _, seen = vr.ssdf_volume_visible_part(scene_atlas, world, dims, box_[0], box_[1], p.reshape(lead + (3,)),
                                              nn.reshape(lead + (3,)), axis, sharpness)
        return bent @ rot, fraction * vr.scene_share(seen, nn.reshape(lead + (3,)), axis, sharpness)

    want = sg_shade(nn, wo, kd, f0, roughness, light, lut,
                    visibility=lambda axis, sharpness: part((len(p), 1), axis, sharpness)[1],
                    visible_part=lambda axis, sharpness: part((1, len(p)), axis, sharpness),
                    position=p, occluders=others)
    def unrotated_fraction(axis, sharpness):  # the own SSDF read in the world frame, no scene share
        lead = (len(p), 1) if np.shape(sharpness)[0] == len(p) else (1, len(p))
        return vr.ssdf_texel_visible_part(own_atlas, own, size, uv.reshape(lead + (2,)), nn.reshape(lead + (3,)),
                                          axis, sharpness)[1]

    unrotated = sg_shade(nn, wo, kd, f0, roughness, light, lut, position=p, occluders=others,
                         visibility=unrotated_fraction)
    mask = hits.mask.copy()
    mask[hits.mask] = sel
    got = img.reshape(-1, 4)[mask, :3]
    assert len(got) > 400
    # The frame and the scene's share both change the picture: a preview that ignored either fails.
    assert np.abs(want - unrotated).max() > 0.05 * np.abs(want).max()
    from test_shade_parity import OCCLUDER_PARITY

    err = np.abs(got - want) / (np.abs(want) + 1e-2 * np.abs(want).max())
    assert err.max() < OCCLUDER_PARITY, err.max()
