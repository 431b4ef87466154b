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
    out = {k: GLRenderer(k, ctx=gl.ctx) for k in ("tokuyoshi", "cosine")}
    yield light, out
    for r in out.values():
        r.release()


@pytest.mark.parametrize("irradiance, kd, f0, roughness", [
    ("tokuyoshi", (0.8, 0.6, 0.4), (0, 0, 0), 0.5),
    ("cosine", (0.05, 0.05, 0.05), (0.9, 0.7, 0.5), 0.3),   # both irradiance forms, and specular
])
def test_gl_matches_python_twin(setup, irradiance, kd, f0, roughness):
    light, renderers = setup
    lut = brdf_lut(resolution=(16, 20)) if max(f0) > 0 else None
    v, n, f = uv_sphere(rings=48, segments=96)
    cam = Camera.look_at((0, 0.4, 3.2), (0, 0, 0), fov_y_degrees=40)
    size = 48
    img, _ = renderers[irradiance].render([(v, n, f, 0)], [dict(diffuseColor=kd, specularColor=f0, roughness=roughness,
                                                                useSpecularWorkflow=1)], light, lut, cam, size, size)
    o, d = cam.rays(size, size)
    hits = intersect(scene_of((v, n, f, 0), materials=Materials.single()), o.reshape(-1, 3), d.reshape(-1, 3))
    # Pixels well inside the silhouette: the rasterizer interpolates vertex normals across the
    # triangle as the ray tracer does, so both shade the same point with the same normal.
    interior = hits.mask.copy()
    interior[hits.mask] = np.sum(hits.shading_normals * hits.wo, axis=1) > 0.3
    py = np.zeros((size * size, 3))
    sel = np.sum(hits.shading_normals * hits.wo, axis=1) > 0.3
    py[interior] = sg_shade(hits.shading_normals[sel], hits.wo[sel], kd, f0, roughness, light, lut,
                            irradiance=irradiance)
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
