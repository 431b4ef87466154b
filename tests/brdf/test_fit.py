"""One slice's fit: the analytic gradient, the Fresnel pair, the quadrature, bounded lobes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from sgbake import sg
from sgbake.brdf import fit, models
from sgbake.testing import integrate_sphere



def _assert_gradient(loss, p):
    """``loss(x, g)``'s analytic gradient at ``p`` against central differences (step 1e-6)."""
    g, tmp, num = np.empty_like(p), np.empty_like(p), np.empty_like(p)
    assert np.isfinite(loss(p, g))
    for k in range(p.size):
        pp, pm = p.copy(), p.copy()
        pp[k] += 1e-6
        pm[k] -= 1e-6
        num[k] = (loss(pp, tmp) - loss(pm, tmp)) / 2e-6
    assert np.allclose(g, num, rtol=1e-5, atol=1e-8)

def test_gradient_matches_finite_differences():
    cos_o, rough = 0.6, 0.3
    wi, w = fit.slice_nodes(cos_o, rough ** 2)
    target = sum(fit.slice_targets("ggx", cos_o, rough, wi, "cosine-weighted"))
    theta = math.acos(cos_o)
    p = np.array([0.05, math.log(20.0), math.log(2.0), -0.1, math.log(60.0), math.log(1.0)])
    g = np.empty_like(p)
    scale, et = float(np.sum(w * target ** 2)), float(np.sum(w * target))
    f0 = fit._loss_grad(p, theta, wi, w, w, target, scale, 4.0, et, g)
    num = np.empty_like(p)
    tmp = np.empty_like(p)
    for k in range(p.size):
        h = 1e-6
        pp, pm = p.copy(), p.copy()
        pp[k] += h
        pm[k] -= h
        num[k] = (fit._loss_grad(pp, theta, wi, w, w, target, scale, 4.0, et, tmp)
                  - fit._loss_grad(pm, theta, wi, w, w, target, scale, 4.0, et, tmp)) / (2 * h)
    # central differences with h = 1e-6 on an O(1) loss: 1e-6 relative is their truncation
    assert np.allclose(g, num, rtol=1e-5, atol=1e-8)
    assert np.isfinite(f0)


@pytest.mark.parametrize("cos_o, rough", [(1.0, 0.1), (0.5, 0.4), (0.2, 0.8)])
def test_slice_quadrature_integrates_the_albedo(cos_o, rough):
    # The fit's half-vector grid against sgbake.testing's graded quadrature in wi: the directional
    # albedo ∫ rho cos of GGX. 1 %: the fit grid is deliberately coarse (4 nodes per panel).
    wi, w = fit.slice_nodes(cos_o, rough ** 2)
    fa, fb = fit.slice_targets("ggx", cos_o, rough, wi, "cosine-weighted")
    wo = fit.view_vector(cos_o)
    r = np.array([-wo[0], 0.0, wo[2]])
    n = np.array([0.0, 0.0, 1.0])
    ref = integrate_sphere(lambda x: models.ggx(x, wo, n, rough) * np.maximum(x[:, 2], 0), r,
                           1.0 / (2 * rough ** 4 * max(cos_o, 0.1)), n_azimuth=256)
    assert float(np.sum(w * (fa + fb))) == pytest.approx(float(ref), rel=1e-2)


def test_fresnel_pair_reproduces_coloured_f0():
    # amplitude = f0 A + B must be (nearly) as good for f0 = 0.04 as refitting the amplitudes to
    # the f0 = 0.04 target with the same shapes: the two least-squares problems differ only in the
    # normalisation of the energy row, so within 0.01 of relative L2 error.
    cos_o, rough = 0.4, 0.3
    res = fit.fit_slice("ggx", cos_o, rough, 2)
    wi, w = fit.slice_nodes(cos_o, rough ** 2)
    fa, fb = fit.slice_targets("ggx", cos_o, rough, wi, "cosine-weighted")
    theta = math.acos(cos_o)
    basis = fit._lobe_basis(res.shape_params, theta, wi)
    target = 0.04 * fa + fb
    a, b = fit.fresnel_pair(res.shape_params, theta, wi, w, 0.04 * fa, fb)

    def rel(g):
        return math.sqrt(np.sum(w * (g - target) ** 2) / np.sum(w * target ** 2))

    assert rel(basis @ (0.04 * res.a + res.b)) <= rel(basis @ (a + b)) + 0.01
    # and the F = 1 lobes' exact energy is close to the slice's albedo (the loss's energy term,
    # lambda = 16, against the worst-case term; measured 1.5 % here): 5 %
    energy = float(np.sum(sg.integral(res.sharpness, res.a + res.b)))
    assert energy == pytest.approx(float(np.sum(w * (fa + fb))), rel=0.05)


@settings(max_examples=25, deadline=None)
@given(st.floats(0.0, 1.0), st.floats(0.0, 1.0), st.sampled_from(["ggx", "blinn-phong", "ward", "lambert"]),
       st.integers(1, 4), st.sampled_from(["cosine-weighted", "seed"]))
def test_fit_is_finite_and_bounded(cos_o, rough, model, lobes, variant):
    # Every model, every lobe count and variant, grazing to normal view, roughness 0 to 1: finite
    # lobes with positive sharpness, non-negative Fresnel pairs, axes above the horizon, and an
    # energy no larger than 1.2x the slice's albedo (the energy term keeps it near 1x).
    cos_o = max(cos_o, 0.01)
    res = fit.fit_slice(model, cos_o, rough, lobes, variant)
    for arr in (res.delta, res.sharpness, res.a, res.b):
        assert np.all(np.isfinite(arr))
    assert np.all(res.sharpness > 0) and np.all(res.a >= 0) and np.all(res.b >= 0)
    assert np.all(math.acos(cos_o) + res.delta <= 0.5 * math.pi + 1e-9)
    if variant == "cosine-weighted":
        wi, w = fit.slice_nodes(cos_o, float(models.alpha_from_roughness(rough)))
        albedo = float(np.sum(w * sum(fit.slice_targets(model, cos_o, rough, wi, variant))))
        energy = float(np.sum(sg.integral(res.sharpness, res.a + res.b)))
        assert energy <= 1.2 * albedo + 1e-12


def _worst_case_setup(cos_o, rough):
    """The GGX slice's nodes and targets and its :class:`fit.WorstCase`, as ``fit_slice`` builds
    them: ``(theta, wi, w, target, r, wc)`` with ``r`` the mirror direction ``(1, 3)``."""
    theta, alpha = math.acos(cos_o), rough ** 2
    wi, w = fit.slice_nodes(cos_o, alpha)
    target = sum(fit.slice_targets("ggx", cos_o, rough, wi, "cosine-weighted"))
    r = np.array([[-math.sin(theta), 0.0, cos_o]])
    wc = fit.WorstCase(theta, cos_o, alpha, wi, w, target,
                       float(sum(fit.slice_targets("ggx", cos_o, rough, r, "cosine-weighted"))[0]))
    return theta, wi, w, target, r, wc


@pytest.mark.parametrize("cos_o, rough", [(0.6, 0.3), (1.0, 0.8), (0.2, 0.1)])
def test_worst_case_gradient_matches_finite_differences(cos_o, rough):
    # The fused loss with the worst-case term (pointwise residuals and exact SG responses to the
    # test lights) against central differences; 1e-5 relative as above.
    theta, wi, w, target, r, wc = _worst_case_setup(cos_o, rough)
    p = fit.fit_slice("ggx", cos_o, rough, 2).shape_params + np.array([0.01, 0.1, -0.1, -0.02, 0.2, 0.1])
    scale, et = float(np.sum(w * target ** 2)), float(np.sum(w * target))

    def loss(x, g):
        return fit._loss_grad_worst(x, theta, wi, w, target, scale, 16.0, et, 10.0, 8, wc.fpk, wc.dirs,
                                    wc.light_eta, wc.light_scale, wc.light_target, wc.light_u, wc.point_u, g,
                                    np.ones(w.size), False)

    _assert_gradient(loss, p)


def test_worst_case_light_targets_match_independent_quadrature():
    # The test lights' target responses (sums over the fit's half-space nodes, mirrored lights)
    # against sgbake.accuracy's graded quadrature of the exact BRDF over the whole sphere. At
    # normal incidence every ring direction must see the same response (the bug this guards
    # against: off-plane lights on the half-space nodes without their mirror). 1.5 %: the fit's
    # grid has 4 nodes per panel and 16 azimuths (its albedo is within 1 %).
    from sgbake.brdf import accuracy as acc

    for cos_o, rough in [(1.0, 0.6), (0.5, 0.3)]:
        theta, wi, w, target, r, wc = _worst_case_setup(cos_o, rough)
        ref = acc.exact_sg_response("ggx", cos_o, rough, r[0], 1.0)
        for d in range(0, 26, 5):
            exact = acc.exact_sg_response("ggx", cos_o, rough, wc.dirs[d], wc.light_eta[d])
            assert wc.light_target[d] * ref == pytest.approx(exact, rel=1.5e-2, abs=1e-3 * ref)


@pytest.mark.parametrize("cos_o, rough", [(0.6, 0.3), (1.0, 1.0)])
def test_exact_cosine_gradient_matches_finite_differences(cos_o, rough):
    # The exact-cosine loss (lobes times max(0, n.wi), energy on the nodes, pointwise worst case)
    # against central differences, with one lobe pointing below the horizon; 1e-5 relative.
    theta, wi, w, target, r, wc = _worst_case_setup(cos_o, rough)
    p = np.array([0.05, math.log(20.0), math.log(2.0), 2.5, math.log(0.6), math.log(1.0)])
    scale, et = float(np.sum(w * target ** 2)), float(np.sum(w * target))
    cosw = np.maximum(wi[:, 2], 0.0)
    empty = np.zeros(0)

    def loss(x, g):
        return fit._loss_grad_worst(x, theta, wi, w, target, scale, 16.0, et, 10.0, 8, wc.fpk, np.zeros((0, 3)),
                                    empty, empty, empty, empty, wc.point_u * wc.points_share, g, cosw, True)

    _assert_gradient(loss, p)


def test_exact_cosine_lobes_beat_the_in_plane_floor_at_roughness_one():
    # GGX at roughness 1: in-plane SG sums cannot come within 8.6 % (normal incidence) / 17.9 %
    # (60 degrees) of the slice under sharp lights (accuracy.in_plane_floor). Two lobes times
    # the exact clamped cosine, measured against quadrature of the BRDF itself under SG lights of
    # sharpness 1 and 1e4 (the response as Lut.response computes it: product SG, Tokuyoshi's
    # cosine), stay below a quarter of it.
    from sgbake.brdf import accuracy as acc

    n = np.array([0.0, 0.0, 1.0])
    for cos_o in (1.0, 0.5):
        res = fit.fit_slice("ggx", cos_o, 1.0, 2, "exact-cosine")
        phi = math.acos(cos_o) + res.delta
        axes = np.stack([-np.sin(phi), np.zeros_like(phi), np.cos(phi)], axis=-1)
        floor = acc.in_plane_floor("ggx", cos_o, 1.0, n_points=201, n_circles=31)
        for eta_l in (1.0, 1e4):
            dirs = acc.light_directions(cos_o, 1.0, eta_l)
            exact = np.array([acc.exact_sg_response("ggx", cos_o, 1.0, d, eta_l, n_azimuth=48) for d in dirs])
            pa, ps, pm = sg.product(axes[:, None], res.sharpness[:, None], (res.a + res.b)[:, None],
                                    dirs[None], np.full((1, len(dirs)), eta_l), np.ones((1, len(dirs))))
            approx = sg.irradiance_tokuyoshi(pa, ps, pm, n).sum(0)
            assert np.max(np.abs(approx - exact)) / exact[0] < 0.25 * floor
