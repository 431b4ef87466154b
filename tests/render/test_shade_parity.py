"""``sgShade`` on llvmpipe against its float64 Python twin ``sgbake.render.shade.sg_shade``."""

from __future__ import annotations

import numpy as np
import pytest

from render_helpers import scene_of, uv_sphere
from sgbake.render.camera import Camera
from sgbake.render.inputs import Lighting, brdf_lut, prefiltered_from_latlong
from sgbake.render.reference import Materials, intersect
from sgbake.render.shade import sg_shade


@pytest.fixture(scope="module")
def setup(gl):
    from sgbake.render.gl import GLRenderer
    from sgbake.sphere import latlong_directions

    axis = np.array([[0.0, 1.0, 0.0], [0.6, 0.3, -0.74], [-0.5, 0.2, 0.84]])
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    eta = np.array([0.5, 30.0, 200.0])
    mu = np.array([[0.3, 0.35, 0.4], [5.0, 4.0, 3.0], [20.0, 30.0, 40.0]])
    d = latlong_directions(128, 64)
    px = sum(m * np.exp(e * (d @ a - 1.0))[..., None] for a, e, m in zip(axis, eta, mu))
    # The lighting stage's cube mip chain (face 64 at eta 256 down to 1 texel); the scale is not
    # 1 so that sgLightScale is exercised on both sides.
    light = Lighting(axis, eta, mu, prefiltered_from_latlong(px, base_size=64, levels=7), np.array([1.5, 1.0, 0.5]))
    out = {(k, b): GLRenderer(k, ctx=gl.ctx, blend=b) for k in ("tokuyoshi", "cosine") for b in ("quadratic", "sqrt")}
    yield light, out
    for r in out.values():
        r.release()


# Every variant shade.glsl keeps (SGBAKE_SHADE_IRRADIANCE_TOKUYOSHI / _COSINE_SG,
# SGBAKE_SHADE_BLEND_QUADRATIC / _SQRT) against sg_shade(irradiance=..., blend=...), each with a
# diffuse and a specular term so both families' choices show in the picture.
@pytest.mark.parametrize("irradiance, blend, kd, f0, roughness", [
    ("tokuyoshi", "quadratic", (0.8, 0.6, 0.4), (0, 0, 0), 0.5),
    ("tokuyoshi", "quadratic", (0.3, 0.25, 0.2), (0.9, 0.7, 0.5), 0.3),
    ("cosine", "quadratic", (0.3, 0.25, 0.2), (0.9, 0.7, 0.5), 0.3),
    ("tokuyoshi", "sqrt", (0.05, 0.05, 0.05), (0.9, 0.7, 0.5), 0.3),
    ("cosine", "sqrt", (0.3, 0.25, 0.2), (0.9, 0.7, 0.5), 0.6),
])
def test_gl_matches_python_twin(setup, irradiance, blend, kd, f0, roughness):
    light, renderers = setup
    lut = brdf_lut(resolution=(16, 20)) if max(f0) > 0 else None
    v, n, f = uv_sphere(rings=48, segments=96)
    cam = Camera.look_at((0, 0.4, 3.2), (0, 0, 0), fov_y_degrees=40)
    size = 48
    img, _ = renderers[irradiance, blend].render([(v, n, f, 0)], [dict(diffuseColor=kd, specularColor=f0,
                                                                       roughness=roughness, useSpecularWorkflow=1)],
                                                 light, lut, cam, size, size)
    o, d = cam.rays(size, size)
    hits = intersect(scene_of((v, n, f, 0), materials=Materials.single()), o.reshape(-1, 3), d.reshape(-1, 3))
    # Pixels well inside the silhouette: the rasterizer interpolates vertex normals across the
    # triangle as the ray tracer does, so both shade the same point with the same normal.
    interior = hits.mask.copy()
    interior[hits.mask] = np.sum(hits.shading_normals * hits.wo, axis=1) > 0.3
    py = np.zeros((size * size, 3))
    sel = np.sum(hits.shading_normals * hits.wo, axis=1) > 0.3
    py[interior] = sg_shade(hits.shading_normals[sel], hits.wo[sel], kd, f0, roughness, light, lut,
                            irradiance=irradiance, blend=blend)
    got = img.reshape(-1, 4)[interior, :3]
    want = py[interior]
    # float32 against float64, the sampler's fixed-point filter weights (llvmpipe's 8-bit
    # bilinear weights: at most 1/512 of the difference between neighbouring prefiltered texels)
    # and the rasterizer's float32 normal interpolation. Was 0.5 % + 1e-4 with the lat-long chain;
    # with the baked cube chain (PrefilteredEnvironment.sample against sgPrefiltered) the measured
    # worst pixel is 1.1e-5 of its value (specular case; 8e-7 diffuse), so 0.1 % + 1e-4 keeps a
    # factor 90 of margin for the filter weights on sharper maps.
    assert interior.sum() > 500
    np.testing.assert_allclose(got, want, rtol=1e-3, atol=1e-4)
    # The define is not ignored: the other variant of a family the picture depends on is farther
    # from the GL image than the tolerance (by the margin below) somewhere.
    other = {"irradiance": {"tokuyoshi": "cosine", "cosine": "tokuyoshi"}[irradiance], "blend": blend}
    if max(f0) > 0:
        other = {"irradiance": irradiance, "blend": {"quadratic": "sqrt", "sqrt": "quadratic"}[blend]}
    alt = sg_shade(hits.shading_normals[sel], hits.wo[sel], kd, f0, roughness, light, lut, **other)
    assert np.max(np.abs(alt - got) / (1e-3 * np.abs(want) + 1e-4)) > 5.0


def test_bent_lookup_hook_matches_python_twin(setup, gl):
    # SGBAKE_SHADE_VISIBILITY_PART (the bent lookup) against sg_shade(visible_part=...): the same
    # made-up visible part on both sides (P read 0.3 rad off each lobe's axis, towards +x, and a
    # fraction that depends on the axis), so the hook's direction and its fraction are both used
    # where the twin uses them; the diffuse term keeps SGBAKE_SHADE_VISIBILITY (unoccluded).
    # Tolerance as test_gl_matches_python_twin's (the same float32 paths).
    from sgbake.glsl.bundle import bundle_source
    from sgbake.render.gl import MAX_LOBES, GLRenderer, block_lobes

    light, _ = setup
    hook = ("#define SGBAKE_SHADE_VISIBILITY_PART(axis, sharpness, position, normal) "
            "vec4(normalize(axis + vec3(0.3, 0.0, 0.0)), 0.25 + 0.5 * clamp(axis.y, 0.0, 1.0))")
    # the renderer's own defines (it packs the lighting block for its SGBAKE_LIGHTING_MAX_LOBES)
    defines = {"SGBAKE_LIGHTING_MAX_LOBES": block_lobes(MAX_LOBES)}
    fragment = bundle_source(["examples/sgbake_example.frag"], "450", defines=defines, extra_header=[hook]).text
    renderer = GLRenderer("tokuyoshi", ctx=gl.ctx, fragment_source=fragment)

    def part(axis, sharpness):
        bent = axis + np.array([0.3, 0.0, 0.0])
        return bent / np.linalg.norm(bent, axis=-1, keepdims=True), 0.25 + 0.5 * np.clip(axis[..., 1], 0.0, 1.0)

    kd, f0, roughness = (0.05, 0.05, 0.05), (0.9, 0.7, 0.5), 0.3
    lut = brdf_lut(resolution=(16, 20))
    v, n, f = uv_sphere(rings=48, segments=96)
    cam = Camera.look_at((0, 0.4, 3.2), (0, 0, 0), fov_y_degrees=40)
    size = 48
    try:
        img, _ = renderer.render([(v, n, f, 0)], [dict(diffuseColor=kd, specularColor=f0, roughness=roughness,
                                                       useSpecularWorkflow=1)], light, lut, cam, size, size)
    finally:
        renderer.release()
    o, d = cam.rays(size, size)
    hits = intersect(scene_of((v, n, f, 0), materials=Materials.single()), o.reshape(-1, 3), d.reshape(-1, 3))
    sel = np.sum(hits.shading_normals * hits.wo, axis=1) > 0.3
    interior = hits.mask.copy()
    interior[hits.mask] = sel
    want = sg_shade(hits.shading_normals[sel], hits.wo[sel], kd, f0, roughness, light, lut, visible_part=part)
    plain = sg_shade(hits.shading_normals[sel], hits.wo[sel], kd, f0, roughness, light, lut)
    got = img.reshape(-1, 4)[interior, :3]
    assert interior.sum() > 500
    assert np.abs(want - plain).max() > 0.1 * np.abs(plain).max()  # the hook changes the picture
    np.testing.assert_allclose(got, want, rtol=1e-3, atol=1e-4)


#: Dynamic occluders for the parity tests, around the unit sphere: one between the camera's side
#: of it and the sharpest light lobe (towards (-0.5, 0.2, 0.84)), one above, two overlapping, one
#: touching it from below (below the horizon of most visible points: culled there).
SPHERES = np.array([[-0.8, 0.35, 1.35, 0.45], [0.0, 1.6, 0.3, 0.5], [1.2, 0.4, 0.8, 0.35],
                    [1.35, 0.7, 0.9, 0.3], [0.0, -1.4, 0.0, 0.4]])


def test_occluders_match_python_twin(setup, gl):
    # SGBAKE_SHADE_OCCLUDERS (sgOccluderVisibility of occluders.glsl times the static hook, for
    # the diffuse product lobes and each BRDF lobe) against sg_shade(position=, occluders=) with
    # sgbake.occluders.visibility.lobe_visibility, per pixel; the empty block must give the
    # static picture.
    from sgbake.render.gl import GLRenderer

    light, _ = setup
    kd, f0, roughness = (0.4, 0.35, 0.3), (0.9, 0.7, 0.5), 0.3
    lut = brdf_lut(resolution=(16, 20))
    v, n, f = uv_sphere(rings=48, segments=96)
    cam = Camera.look_at((0, 0.4, 3.2), (0, 0, 0), fov_y_degrees=40)
    size = 48
    mat = [dict(diffuseColor=kd, specularColor=f0, roughness=roughness, useSpecularWorkflow=1)]
    r = GLRenderer("tokuyoshi", ctx=gl.ctx)
    try:
        img, _ = r.render([(v, n, f, 0)], mat, light, lut, cam, size, size, spheres=SPHERES)
        empty, _ = r.render([(v, n, f, 0)], mat, light, lut, cam, size, size, spheres=np.zeros((0, 4)))
        static, _ = r.render([(v, n, f, 0)], mat, light, lut, cam, size, size)
    finally:
        r.release()
    o, d = cam.rays(size, size)
    hits = intersect(scene_of((v, n, f, 0), materials=Materials.single()), o.reshape(-1, 3), d.reshape(-1, 3))
    sel = np.sum(hits.shading_normals * hits.wo, axis=1) > 0.3
    interior = hits.mask.copy()
    interior[hits.mask] = sel
    args = (hits.shading_normals[sel], hits.wo[sel], kd, f0, roughness, light, lut)
    want = sg_shade(*args, position=hits.points[sel], occluders=SPHERES)
    plain = sg_shade(*args)
    got = img.reshape(-1, 4)[interior, :3]
    assert interior.sum() > 500
    assert np.abs(want - plain).sum() > 0.1 * np.abs(plain).sum()  # the spheres darken the picture
    np.testing.assert_allclose(empty, static, rtol=1e-6, atol=1e-7)
    err = np.abs(got - want) / (np.abs(want) + 1e-2 * np.abs(want).max())
    assert err.max() < OCCLUDER_PARITY, err.max()


#: Occluder parity bound, relative to a pixel's value plus 1 % of the image's maximum: measured
#: 8.0e-6 here (the spheres darken the image by 28 %) and 1.5e-6 with the volume SSDF
#: (test_gl.py); a union's float32 arc ends can move a sector of occluders.glsl's grid (1/1024 of
#: a lobe's energy), so the bound allows two such flips on a lobe that carries the whole pixel.
OCCLUDER_PARITY = 2e-3


def test_occluded_diffuse_against_ray_traced_spheres():
    # The diffuse term with occluders (each product lobe G_k x cosine SG asks the spheres,
    # eq. (17)) against the irradiance with the spheres ray-traced: sum over 40,000 Fibonacci
    # directions of L(w) max(0, n.w) [the ray from the point misses every sphere]. The lights are
    # the setup's three lobes (sharpness 0.5, 30, 200); no SSDF (nothing else occludes), so the
    # error is the SG irradiance fits' and lobe_visibility's product-lobe approximation. Measured
    # here 1.40 % relative RMSE (50 % without the spheres). With other lights (same spheres, 24 x
    # 24 views; test_gl's sky + sun / a sharpness-200 sun alone / sky + that sun): 1.5 / 0.7 /
    # 1.5 %, against 13 / 57 / 24 % when the spheres are asked once per point for the cosine lobe
    # about the normal instead of once per product lobe (docs/decisions/031).
    from sgbake.render.inputs import Lighting
    from sgbake.sphere import fibonacci_directions

    axis = np.array([[0.0, 1.0, 0.0], [0.6, 0.3, -0.74], [-0.5, 0.2, 0.84]])
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    eta = np.array([0.5, 30.0, 200.0])
    mu = np.array([[0.3, 0.35, 0.4], [5.0, 4.0, 3.0], [20.0, 30.0, 40.0]])
    light = Lighting(axis, eta, mu, None)
    v, n, f = uv_sphere(rings=48, segments=96)
    cam = Camera.look_at((0, 0.4, 3.2), (0, 0, 0), fov_y_degrees=40)
    o, d = cam.rays(24, 24)
    hits = intersect(scene_of((v, n, f, 0), materials=Materials.single()), o.reshape(-1, 3), d.reshape(-1, 3))
    p, nrm = hits.points, hits.shading_normals
    w = fibonacci_directions(40000)
    radiance = sum(m * np.exp(e * (w @ a - 1.0))[:, None] for a, e, m in zip(axis, eta, mu))  # (D, 3)
    truth = np.zeros((len(p), 3))
    for i, (x, nn) in enumerate(zip(p, nrm)):
        hit = np.zeros(len(w), bool)
        for c in SPHERES:
            oc = c[:3] - x
            b = w @ oc
            hit |= (b > 0) & (b * b - (oc @ oc - c[3] ** 2) > 0)
        truth[i] = (radiance * (np.maximum(w @ nn, 0.0) * ~hit)[:, None]).sum(0) * (4 * np.pi / len(w))
    truth *= 0.5 / np.pi  # kd / pi
    got = sg_shade(nrm, hits.wo, 0.5, 0.0, 0.5, light, position=p, occluders=SPHERES)
    free = sg_shade(nrm, hits.wo, 0.5, 0.0, 0.5, light)

    def rel(a):
        return float(np.sqrt(np.sum((a - truth) ** 2) / np.sum(truth ** 2)))

    assert len(p) > 300 and rel(free) > 0.2
    assert rel(got) < 0.03, rel(got)
