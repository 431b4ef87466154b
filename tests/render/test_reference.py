"""The Monte Carlo reference against closed forms, quadrature and its own convergence rate."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from render_helpers import box, quad, scene_of, sg_environment, texel_quadrature, uv_sphere
from sgbake.errors import UsageError
from sgbake.render.camera import Camera
from sgbake.render.reference import (
    Environment, Materials, ggx_brdf, render_reference, shade_points,
)


def _points(n, normal, wo):
    normal = np.asarray(normal, float) / np.linalg.norm(normal)
    wo = np.asarray(wo, float) / np.linalg.norm(wo)
    return (np.zeros((n, 3)), np.tile(normal, (n, 1)), np.tile(normal, (n, 1)), np.tile(wo, (n, 1)),
            np.zeros(n, int))


def test_white_furnace_lambert():
    # Uniform environment L, unoccluded Lambert: L_o = kd L exactly (the cosine integrates to pi).
    kd = np.array([0.5, 0.7, 0.9])
    sc = scene_of(quad(), materials=Materials.single(kd=kd))
    env = Environment.uniform(2.0)
    pts, ng, ns, wo, mat = _points(4000, (0, 1, 0), (0, 0.6, 0.8))
    r = shade_points(sc, env, pts, ng, ns, wo, mat, spp=4, seed=1)
    mean, sem = r.mean(0), r.std(0) / np.sqrt(len(r))
    # 5 standard errors of the mean: a false failure has probability below 1e-6.
    assert np.all(np.abs(mean - 2.0 * kd) < 5 * sem + 1e-12)
    assert np.all(sem / mean < 0.01)  # the estimator is not wildly noisy


def test_white_furnace_rotated_environment():
    # A rotated uniform map is still uniform: the result must not depend on env_to_world.
    c, s = np.cos(0.7), np.sin(0.7)
    rot = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]) @ np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    env = Environment.from_latlong(np.full((16, 32, 3), 1.5), rot)
    sc = scene_of(quad(), materials=Materials.single(kd=(0.8, 0.8, 0.8)))
    r = shade_points(sc, env, *_points(4000, (0, 1, 0), (0.3, 0.9, 0.1)), spp=4, seed=2)
    assert abs(r.mean() - 1.2) < 5 * r.std() / np.sqrt(r.size / 3)


@pytest.mark.parametrize("roughness, fresnel", [(0.2, False), (0.5, True), (1.0, False)])
def test_glossy_matches_texel_quadrature(roughness, fresnel):
    # Non-uniform map, unoccluded GGX + Lambert, against a deterministic quadrature of the same
    # piecewise-constant map (8x8 cells per texel; its own error is below 0.3 % for these lobes,
    # measured by going to 16x16). Bound: 5 standard errors of the MC mean plus that 0.3 %.
    pixels = sg_environment()
    to_world = np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]], float)  # 90 degrees about +Y
    env = Environment.from_latlong(pixels, to_world)
    kd, f0 = np.array([0.2, 0.3, 0.1]), np.array([0.9, 0.6, 0.3])
    sc = scene_of(quad(), materials=Materials.single(kd=kd, f0=f0, roughness=roughness))
    n = np.array([0.2, 0.9, 0.3]); n /= np.linalg.norm(n)
    wo = np.array([-0.5, 0.6, 0.2]); wo /= np.linalg.norm(wo)
    r = shade_points(sc, env, *_points(3000, n, wo), spp=4, seed=3, fresnel=fresnel)

    def integrand(w):
        cos = np.maximum(w @ n, 0.0)[:, None]
        f = kd / np.pi + ggx_brdf(w, wo, n, roughness, f0, fresnel=fresnel)
        return f * cos

    exact = texel_quadrature(pixels, integrand, sub=8, to_world=to_world)
    mean, sem = r.mean(0), r.std(0) / np.sqrt(len(r))
    assert np.all(np.abs(mean - exact) < 5 * sem + 3e-3 * exact), (mean, exact, sem)


def test_error_falls_as_inverse_sqrt_spp():
    # 2000 independent estimates at 4, 16 and 64 spp: the RMS error about the quadrature value
    # must fall at least as 1/sqrt(spp), by 2 per 4x samples (Latin hypercube stratification
    # makes the variance at most N/(N-1) that of independent sampling, Owen 1997, and usually
    # smaller); 1.7 allows the sampling noise of the RMS itself (about 3 % for 2000 estimates)
    # and the small bias of the quadrature; above 8 would mean the estimate ignores the samples.
    pixels = sg_environment(sharpness=30.0, peak=20.0)
    env = Environment.from_latlong(pixels)
    sc = scene_of(quad(), materials=Materials.single(kd=(0.5, 0.5, 0.5), f0=(0.5, 0.5, 0.5), roughness=0.4))
    n = np.array([0.0, 1.0, 0.0])
    wo = np.array([0.3, 0.8, 0.5]) / np.linalg.norm([0.3, 0.8, 0.5])
    exact = texel_quadrature(pixels, lambda w: (0.5 / np.pi + ggx_brdf(w, wo, n, 0.4, 0.5)) * np.maximum(w @ n, 0)[:, None], sub=8)
    errs = []
    for spp in (4, 16, 64):
        r = shade_points(sc, env, *_points(2000, n, wo), spp=spp, seed=10 + spp)
        errs.append(np.sqrt(np.mean((r - exact) ** 2)))
    ratios = errs[0] / errs[1], errs[1] / errs[2]
    assert all(1.7 < q < 8.0 for q in ratios), (errs, ratios)


def test_sealed_surface_receives_nothing():
    # A sphere inside a closed box: every shadow ray hits the box, so the result is exactly 0.
    v, nrm, f = uv_sphere(radius=0.5, rings=12, segments=24)
    sc = scene_of((v, nrm, f, 0), (*box(), 0), materials=Materials.single(kd=(0.8, 0.8, 0.8), f0=(1, 1, 1), roughness=0.3))
    env = Environment.from_latlong(sg_environment(peak=100.0))
    pick = np.arange(0, len(v), 7)
    r = shade_points(sc, env, v[pick], nrm[pick], nrm[pick], nrm[pick], np.zeros(len(pick), int), spp=16)
    assert np.all(r == 0.0)
    # and the same sphere without the box is lit (the test above is not vacuous)
    alone = scene_of((v, nrm, f, 0), materials=sc.materials)
    r = shade_points(alone, env, v[pick], nrm[pick], nrm[pick], nrm[pick], np.zeros(len(pick), int), spp=16)
    assert np.mean(r) > 0.1


def test_ggx_brdf_against_textbook_formula():
    # Independent numpy transcription: Walter et al. 2007 eq. 33 (D), Heitz 2014 eq. 99 (G2),
    # Schlick F with cos = v.h; then the same through sgbake.brdf.models when it is present.
    rng = np.random.default_rng(0)
    n = np.array([0.0, 0.0, 1.0])
    wi = rng.normal(size=(200, 3)); wi[:, 2] = np.abs(wi[:, 2]); wi /= np.linalg.norm(wi, axis=1, keepdims=True)
    wo = rng.normal(size=(200, 3)); wo[:, 2] = np.abs(wo[:, 2]); wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    rough = rng.uniform(0.05, 1.0, 200)
    a2 = rough ** 4
    h = wi + wo; h /= np.linalg.norm(h, axis=1, keepdims=True)
    D = a2 / (np.pi * (h[:, 2] ** 2 * (a2 - 1) + 1) ** 2)
    lam = lambda c: 0.5 * (-1 + np.sqrt(1 + a2 * (1 - c * c) / (c * c)))
    G = 1 / (1 + lam(wi[:, 2]) + lam(wo[:, 2]))
    F = 0.04 + 0.96 * (1 - np.sum(wo * h, 1)) ** 5
    expect = D * G * F / (4 * wi[:, 2] * wo[:, 2])
    got = ggx_brdf(wi, wo, n, rough, 0.04)[:, 0]
    np.testing.assert_allclose(got, expect, rtol=1e-10)
    try:
        from sgbake.brdf.models import ggx
    except ImportError:
        return
    np.testing.assert_allclose(got, np.asarray(ggx(wi, wo, n, rough, 0.04)).reshape(-1), rtol=1e-9)


def test_render_is_deterministic_and_covers_the_sphere():
    v, nrm, f = uv_sphere(rings=16, segments=32)
    sc = scene_of((v, nrm, f, 0), materials=Materials.single(kd=(0.6, 0.6, 0.6), f0=(0.04,) * 3, roughness=0.3))
    env = Environment.from_latlong(sg_environment())
    cam = Camera.look_at((0, 0, 4), (0, 0, 0), fov_y_degrees=40)
    a = render_reference(sc, env, cam, 32, 24, spp=2, seed=5)
    b = render_reference(sc, env, cam, 32, 24, spp=2, seed=5)
    assert a.dtype == np.float32 and a.shape == (24, 32, 4)
    assert np.array_equal(a, b)
    # coverage: pixels whose centre ray passes within the sphere's radius (minus the tessellation
    # gap of a 16x32 UV sphere, about 2 % of the radius) are covered, those clearly outside not.
    o, d = cam.rays(32, 24)
    dist = np.linalg.norm(np.cross(d, -o), axis=-1)
    assert np.all(a[..., 3][dist < 0.97] == 1) and np.all(a[..., 3][dist > 1.01] == 0)


def test_bad_parameters():
    sc = scene_of(quad(), materials=Materials.single(kd=(1, 1, 1)))
    env = Environment.uniform(1.0)
    with pytest.raises(UsageError):
        shade_points(sc, env, *_points(2, (0, 1, 0), (0, 1, 0)), spp=0)
    with pytest.raises(UsageError):
        shade_points(sc, env, *_points(2, (0, 1, 0), (0, 1, 0)), masking="bogus")
    with pytest.raises(UsageError):
        Materials.single(roughness=1.5)


@settings(max_examples=25, deadline=None)
@given(rough=st.floats(0.0, 1.0), f0=st.floats(0.0, 1.0), kd=st.floats(0.0, 1.0),
       nz=st.floats(-1.0, 1.0), vz=st.floats(1e-4, 1.0), sharp=st.floats(1e-4, 1e5))
def test_no_nan_or_inf(rough, f0, kd, nz, vz, sharp):
    # Any material, grazing view, any lighting sharpness: finite and non-negative.
    pixels = sg_environment(height=16, width=32, sharpness=sharp, peak=1e3)
    env = Environment.from_latlong(pixels)
    sc = scene_of(quad(), materials=Materials.single(kd=(kd,) * 3, f0=(f0,) * 3, roughness=rough))
    n = np.array([np.sqrt(max(1 - nz * nz, 0)), nz, 0.0])
    t = np.cross(n, [0, 0, 1.0])
    wo = vz * n + np.sqrt(1 - vz * vz) * t / np.linalg.norm(t)
    r = shade_points(sc, env, *_points(8, n, wo), spp=2, seed=0)
    assert np.all(np.isfinite(r)) and np.all(r >= 0)
