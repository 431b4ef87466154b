"""BRDF models against quadrature (sgbake.testing) and against their defining identities."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from sgbake.brdf import models as m
from sgbake.testing import integrate_sphere

N = np.array([0.0, 0.0, 1.0])


def _view(theta_deg):
    t = np.radians(theta_deg)
    return np.array([np.sin(t), 0.0, np.cos(t)]), np.array([-np.sin(t), 0.0, np.cos(t)])


def _hemisphere_integral(f, theta_deg, roughness, n_azimuth=256):
    """∫ f over the sphere in a frame about the mirror direction, graded by the lobe width, with
    breakpoints at the horizon (where every BRDF here has a kink)."""
    wo, r = _view(theta_deg)
    t = np.radians(theta_deg)
    alpha = m.alpha_from_roughness(roughness)
    kinks = [1.0 - np.cos(0.5 * np.pi - t), 1.0 - np.cos(0.5 * np.pi + t)]
    return float(integrate_sphere(lambda w: f(w, wo), r, 1.0 / alpha ** 2, n_azimuth=n_azimuth,
                                  breakpoints=kinks))


@pytest.mark.parametrize("roughness", [0.05, 0.1, 0.3, 0.6, 1.0])
def test_ggx_ndf_projected_area_is_one(roughness):
    # Walter 2007 eq. (4): ∫ D(h) (n.h) dh = 1. Quadrature about n converges to ~1e-12 here.
    a = m.alpha_from_roughness(roughness)
    value = integrate_sphere(lambda h: m.d_ggx(h[:, 2], a) * np.maximum(h[:, 2], 0.0), N,
                             2.0 / a ** 2, breakpoints=[1.0])
    assert value == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize("roughness", [0.05, 0.3, 1.0])
@pytest.mark.parametrize("theta", [0.0, 40.0, 80.0])
def test_vndf_pdf_integrates_to_one(roughness, theta):
    # Heitz 2018: the reflected visible-normal density is a probability density on the sphere.
    # 1e-3: the quadrature's own error at 80 degrees, where the lobe is cut by the horizon.
    value = _hemisphere_integral(lambda w, wo: m.pdf_ggx_vndf(w, wo, N, roughness), theta, roughness)
    assert value == pytest.approx(1.0, abs=1e-3)


@pytest.mark.parametrize("roughness", [0.2, 0.7])
def test_vndf_samples_match_pdf_histogram(roughness):
    # Chi-square-like check: counts of 200k samples in 12 x 16 bins of (cos theta, phi) about n
    # against the pdf integrated over each bin (midpoint rule on a 6 x 6 sub-grid). The bound
    # 4 sigma + 1 % of the bin mass covers Poisson noise and the sub-grid rule.
    rng = np.random.default_rng(7)
    wo, _ = _view(50.0)
    n_samples = 200_000
    wi = m.sample_ggx_vndf(N, wo, roughness, rng.random(n_samples), rng.random(n_samples))
    assert np.allclose(np.linalg.norm(wi, axis=-1), 1.0)
    nz, nphi, sub = 12, 16, 6
    z = np.clip(wi[:, 2], -1.0, 1.0)
    phi = np.mod(np.arctan2(wi[:, 1], wi[:, 0]), 2 * np.pi)
    zi = np.minimum(((z + 1.0) / 2.0 * nz).astype(int), nz - 1)
    pi_ = np.minimum((phi / (2 * np.pi) * nphi).astype(int), nphi - 1)
    counts = np.zeros((nz, nphi))
    np.add.at(counts, (zi, pi_), 1.0)
    # expected mass per bin: z uniform in [-1, 1] has dw = dz dphi
    zc = -1.0 + (np.arange(nz * sub) + 0.5) * (2.0 / (nz * sub))
    pc = (np.arange(nphi * sub) + 0.5) * (2 * np.pi / (nphi * sub))
    zz, pp = np.meshgrid(zc, pc, indexing="ij")
    s = np.sqrt(1.0 - zz ** 2)
    dirs = np.stack([s * np.cos(pp), s * np.sin(pp), zz], axis=-1)
    pdf = m.pdf_ggx_vndf(dirs, wo, N, roughness) * (2.0 / (nz * sub)) * (2 * np.pi / (nphi * sub))
    expected = pdf.reshape(nz, sub, nphi, sub).sum(axis=(1, 3)) * n_samples
    bound = 4.0 * np.sqrt(expected + 1.0) + 0.01 * expected + 2.0
    assert np.all(np.abs(counts - expected) <= bound)


@pytest.mark.parametrize("model, roughness, theta, expected, tol", [
    # Energy (white furnace) of each model, F = 1. Independent values: GGX with small roughness
    # loses almost nothing to masking (1 to 1e-3); Lambert is exactly 1; Blinn-Phong with the RTR
    # normalisation has albedo ≈ cos^2 theta_o for a sharp lobe (no 1/(4 n.v) term); Ward's
    # normalisation makes the albedo ≈ cos theta_o for small alpha (Ward 1992, section 4).
    ("ggx", 0.05, 0.0, 1.0, 1e-3),
    ("ggx", 0.1, 40.0, 1.0, 1e-3),
    ("lambert", 0.5, 30.0, 1.0, 1e-6),
    ("lambert", 0.5, 80.0, 1.0, 1e-6),
    ("blinn-phong", 0.05, 40.0, np.cos(np.radians(40.0)) ** 2, 2e-3),
    ("ward", 0.05, 40.0, np.cos(np.radians(40.0)), 2e-3),
])
def test_white_furnace(model, roughness, theta, expected, tol):
    value = _hemisphere_integral(
        lambda w, wo: m.evaluate(model, w, wo, N, roughness) * np.maximum(w[:, 2], 0.0), theta, roughness)
    assert value == pytest.approx(expected, abs=tol)


@pytest.mark.parametrize("roughness", [0.1, 0.5, 1.0])
@pytest.mark.parametrize("theta", [0.0, 60.0, 85.0])
def test_ggx_albedo_below_one(roughness, theta):
    # Single scattering loses energy, never creates it (Heitz 2014, section 5).
    value = _hemisphere_integral(
        lambda w, wo: m.ggx(w, wo, N, roughness) * np.maximum(w[:, 2], 0.0), theta, roughness)
    assert 0.0 < value <= 1.0 + 1e-3


def test_ggx_matches_textbook_form_and_is_reciprocal():
    # D G2 / (4 n.l n.v) with G2 = 1/(1 + Lambda(v) + Lambda(l)) written from Heitz 2014 directly.
    rng = np.random.default_rng(1)
    wi = rng.normal(size=(500, 3)); wi /= np.linalg.norm(wi, axis=-1, keepdims=True)
    wo = rng.normal(size=(500, 3)); wo /= np.linalg.norm(wo, axis=-1, keepdims=True)
    wi[:, 2] = np.abs(wi[:, 2]); wo[:, 2] = np.abs(wo[:, 2])
    rough = rng.uniform(0.05, 1.0, 500)
    a = rough ** 2
    h = (wi + wo) / np.linalg.norm(wi + wo, axis=-1, keepdims=True)
    cl, cv, ch = wi[:, 2], wo[:, 2], h[:, 2]
    theta_h = np.arccos(ch)
    d = 1.0 / (np.pi * a ** 2 * ch ** 4 * (1.0 + np.tan(theta_h) ** 2 / a ** 2) ** 2)

    def lam(c):
        return 0.5 * (-1.0 + np.sqrt(1.0 + a ** 2 * (1.0 - c ** 2) / c ** 2))

    expected = d / (1.0 + lam(cv) + lam(cl)) / (4.0 * cl * cv)
    assert np.allclose(m.ggx(wi, wo, N, rough), expected, rtol=1e-9)
    assert np.allclose(m.ggx(wi, wo, N, rough), m.ggx(wo, wi, N, rough), rtol=1e-12)


def test_fresnel_is_linear_in_f0_and_rgb_broadcasts():
    wi = np.array([0.3, 0.1, 0.9]); wi /= np.linalg.norm(wi)
    wo = np.array([-0.5, 0.2, 0.6]); wo /= np.linalg.norm(wo)
    f0 = np.array([0.9, 0.5, 0.04])
    rgb = m.ggx(wi, wo, N, 0.4, f0=f0)
    assert rgb.shape == (3,)
    a = m.ggx(wi, wo, N, 0.4, f0=1.0)
    b = m.ggx(wi, wo, N, 0.4, f0=0.0)
    assert np.allclose(rgb, f0 * a + (1 - f0) * b, rtol=1e-12)
    assert m.ggx(wi, wo, N, 0.4, f0=1.0) == pytest.approx(m.ggx(wi, wo, N, 0.4))


def test_below_horizon_is_zero():
    wo, _ = _view(30.0)
    wi = np.array([0.0, 0.6, -0.8])
    for name in m.MODELS:
        assert m.evaluate(name, wi, wo, N, 0.5) == 0.0
        assert m.evaluate(name, wo, wi, N, 0.5) == 0.0


@settings(max_examples=200, deadline=None)
@given(st.floats(0.0, 1.0), st.floats(0.0, 1.0), st.floats(-1.0, 1.0), st.floats(0.0, 2 * np.pi),
       st.floats(0.0, 1.0), st.floats(0.0, 0.999999), st.floats(0.0, 0.999999))
def test_no_nan_or_inf(roughness, cos_o, cos_i, phi, f0, u1, u2):
    # Over the full parameter range, including roughness 0, grazing and normal incidence.
    so = np.sqrt(1 - cos_o ** 2)
    si = np.sqrt(1 - cos_i ** 2)
    wo = np.array([so, 0.0, cos_o])
    wi = np.array([si * np.cos(phi), si * np.sin(phi), cos_i])
    for name in m.MODELS:
        v = m.evaluate(name, wi, wo, N, roughness, f0=f0)
        assert np.isfinite(v) and v >= 0.0
    s = m.sample_ggx_vndf(N, wo, roughness, u1, u2)
    assert np.all(np.isfinite(s)) and abs(np.linalg.norm(s) - 1.0) < 1e-9
    p = m.pdf_ggx_vndf(s, wo, N, roughness)
    assert np.isfinite(p) and p >= 0.0
