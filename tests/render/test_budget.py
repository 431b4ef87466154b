"""The error budget's noise-free reference (sgbake.render.budget) against independent oracles."""

from __future__ import annotations

import numpy as np

from render_helpers import sg_environment, texel_quadrature
from sgbake import sg
from sgbake.render import budget
from sgbake.render.reference import ggx_brdf


def _points(count=5, seed=1):
    rng = np.random.default_rng(seed)
    n = rng.normal(size=(count, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    wo = n + 0.8 * rng.normal(size=(count, 3))
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    wo[np.sum(wo * n, axis=1) < 0.05] = n[np.sum(wo * n, axis=1) < 0.05]
    return n, wo


def test_quadrature_matches_numpy_texel_sum():
    # Same integral, two codes: the numba loops against render_helpers.texel_quadrature over the
    # reference's own ggx_brdf (numpy). Only summation order differs: 1e-9.
    px = sg_environment()
    cells = budget.cells(px, 4)
    n, wo = _points()
    kd, f0 = np.array([0.2, 0.3, 0.1]), np.array([0.9, 0.6, 0.3])
    for rough in (0.2, 0.5):
        got = kd / np.pi * budget.exact_irradiance(n, *cells) + budget.exact_specular(n, wo, rough, f0, *cells)
        for p in range(len(n)):
            def integrand(w, p=p):
                cos = np.maximum(w @ n[p], 0.0)[:, None]
                return (kd / np.pi + ggx_brdf(w, wo[p], n[p], rough, f0)) * cos
            want = texel_quadrature(px, integrand, sub=4)
            np.testing.assert_allclose(got[p], want, rtol=1e-9)


def test_lobe_convolution_of_a_constant_map():
    # A constant map: the discrete normaliser makes P = 1 to rounding, and the quadrature of
    # the lobe matches the closed-form integral (Iwasaki 2013, eq. (7)) to 2e-3 for sharpness
    # 1 to 400 on a 64 x 128 map with 4 x 4 cells (cells of 0.7 degrees, lobe width >= 2.9 degrees).
    px = np.full((64, 128, 3), 2.0)
    cells = budget.cells(px, 4)
    n, _ = _points(4)
    axis = np.broadcast_to(n, (3,) + n.shape).copy()
    eta = np.array([[1.0] * 4, [30.0] * 4, [400.0] * 4])
    conv, gint, hemi = budget.lobe_convolutions(n, axis, eta, *cells)
    np.testing.assert_allclose(conv / gint[..., None], 2.0, rtol=1e-12)
    np.testing.assert_allclose(gint, sg.integral(eta, np.ones_like(eta)), rtol=2e-3)
    # The lobe about the normal: its upper-hemisphere part is at least half of it, all of it
    # for sharp lobes.
    assert np.all(hemi[..., 0] >= 0.5 * conv[..., 0] - 1e-12) and np.all(hemi <= conv + 1e-12)
    np.testing.assert_allclose(hemi[2], conv[2], rtol=1e-6)


def test_uniform_irradiance_is_pi_times_radiance():
    px = np.full((32, 64, 3), 1.5)
    n, _ = _points(6)
    e = budget.exact_irradiance(n, *budget.cells(px, 4))
    # The texel cells straddling a normal's horizon are counted whole or not at all: 1e-3.
    np.testing.assert_allclose(e, 1.5 * np.pi, rtol=1e-3)
    assert np.all(np.isfinite(e))
