"""The accuracy oracles themselves, against independent integrators, and the LUT against them."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from sgbake import sg
from sgbake.brdf import accuracy as acc
from sgbake.brdf import models
from sgbake.sphere import latlong_directions, latlong_solid_angles
from sgbake.testing import fibonacci_integral

N = np.array([0.0, 0.0, 1.0])


@pytest.mark.parametrize("rough, theta, eta_l", [(0.6, 30.0, 2.0), (0.8, 70.0, 8.0)])
def test_exact_response_matches_fibonacci(rough, theta, eta_l):
    # Two unrelated integrators of the same integrand: graded Gauss about a lobe, and 2^20
    # equal-weight Fibonacci points (error ~1/n for these broad integrands): 2e-3 relative.
    c = math.cos(math.radians(theta))
    wo, r = acc._frame(c)
    axis = r + np.array([0.1, 0.2, 0.0]); axis /= np.linalg.norm(axis)
    ref = fibonacci_integral(lambda w: models.ggx(w, wo, N, rough) * np.maximum(w[:, 2], 0)
                             * sg.evaluate(w, axis, eta_l, 1.0), 1 << 20)
    got = acc.exact_sg_response("ggx", c, rough, axis, eta_l)
    assert got == pytest.approx(float(ref), rel=2e-3)


def test_envmap_quadrature_matches_texel_sum(small_lut):
    # The reflected radiance of the LUT's lobes from a smooth 128 x 64 map: the graded quadrature
    # of the bilinear map against the brute-force sum over texels with exact solid angles
    # (sgbake.sphere.latlong_solid_angles). A broad lobe (roughness 0.6, 3 texels wide at least):
    # 1 % covers bilinear-versus-piecewise-constant differences.
    h, w = 64, 128
    d = latlong_directions(w, h)
    pixels = (1.0 + 0.8 * d[..., 0] + 0.5 * d[..., 1] ** 3 + np.exp(8.0 * (d[..., 2] - 1.0)))[..., None]
    pixels = np.repeat(pixels, 3, axis=-1)
    c = math.cos(math.radians(40.0))
    wo, _ = acc._frame(c)
    axis, eta, amp = small_lut.lobes(N, wo, 0.6)
    lobe = sum(sg.evaluate(d, axis[j], eta[j], amp[j]) for j in range(axis.shape[0]))
    brute = float(np.sum(lobe * pixels[..., 0] * latlong_solid_angles(w, h)))
    # the oracle's quadrature path, through envmap_errors' own integrand with orientation = identity
    from sgbake.testing import integrate_sphere

    luma = (pixels @ np.array([0.2126, 0.7152, 0.0722]))[..., None]
    quad = integrate_sphere(lambda x: sum(sg.evaluate(x, axis[j], eta[j], amp[j]) for j in range(3))
                            * acc.latlong_lookup(luma, x)[..., 0], acc._frame(c)[1],
                            acc.brdf_sharpness(0.6, c), n_azimuth=96)
    assert quad == pytest.approx(brute, rel=1e-2)


def test_lut_on_an_envmap_at_a_node(small_lut, shared_data):
    # A shared map, roughness at a node (0.05 * 20^(5/6) = 0.61), normal incidence: the measured
    # error is 1-2 %; 4 % leaves room for the map (tails of bright sources), not for a bug (a
    # wrong axis or sharpness gives tens of percent).
    from sgbake.io.images import read_image

    path = sorted((shared_data / "envmaps").glob("*.hdr"))[0]
    pixels, _ = read_image(path, channels=3)
    small = acc.downsample(pixels, 32)
    err = acc.envmap_error(small_lut, "ggx", small, 1.0, 0.05 * 20.0 ** (5.0 / 6.0), orientations=2)
    assert err < 0.04


def test_in_plane_floor_at_roughness_one_normal_incidence():
    # alpha = 1: D = 1/pi and, at normal incidence, height-correlated Smith gives G2 = 2u/(1+u), so
    # rho cos is proportional to 2u/(1+u) on every circle through the normal; its gap to the chord
    # from (0, 0) to (1, 1) peaks at u = sqrt 2 - 1 with (sqrt 2 - 1)^2: the floor is half of it.
    assert acc.in_plane_floor("ggx", 1.0, 1.0) == pytest.approx((math.sqrt(2.0) - 1.0) ** 2 / 2.0, abs=1e-5)
    # a narrow lobe has no measurable floor; a rough grazing one a large one (measured 37.9 %)
    assert acc.in_plane_floor("ggx", math.cos(math.radians(60.0)), 0.25) < 1e-3
    assert acc.in_plane_floor("ggx", math.cos(math.radians(80.0)), 1.0) > 0.3


def _circle_error(cos_o, roughness, phi, eta, mu):
    """Largest ``|g - f| / f(mirror)`` of the in-plane lobes (polar angles ``phi``, sharpness, amplitude)
    on the great circles and points :func:`sgbake.brdf.accuracy.in_plane_floor` uses."""
    wo, r = acc._frame(cos_o)
    f = acc._cosine_brdf("ggx", wo, roughness, None)
    f_r = float(f(r[None])[0])
    axes = np.stack([-np.sin(phi), np.zeros_like(phi), np.cos(phi)], axis=1)
    t = np.arccos(np.linspace(-1.0, 1.0, 1001))
    worst = 0.0
    for psi in np.linspace(-0.5 * math.pi, 0.5 * math.pi, 91):
        p = np.array([-math.sin(psi), 0.0, math.cos(psi)])
        w = np.cos(t)[:, None] * p + np.sin(t)[:, None] * np.array([0.0, 1.0, 0.0])
        g = np.sum(mu * np.exp(eta * (w @ axes.T - 1.0)), axis=1)
        worst = max(worst, float(np.max(np.abs(g - np.nan_to_num(f(w))))) / f_r)
    return worst, f_r


@settings(max_examples=25, deadline=None)
@given(st.integers(1, 6), st.integers(0, 2 ** 31 - 1), st.sampled_from([0.0, 30.0, 60.0, 80.0]))
def test_no_in_plane_lobe_set_beats_the_floor(j, seed, theta):
    # The floor is a bound for any in-plane lobe set: random sets (J up to 6, axes anywhere in
    # the plane, sharpness 0.1-100, amplitudes scaled to the slice's peak) must all have a pointwise
    # error, on the circles the bound uses, of at least the floor (the same grid of points, so the
    # comparison is exact up to rounding).
    rng = np.random.default_rng(seed)
    c = math.cos(math.radians(theta))
    _, f_r = _circle_error(c, 1.0, np.zeros(1), np.ones(1), np.zeros(1))
    phi = rng.uniform(-0.5 * math.pi, 0.5 * math.pi, j)
    eta = np.exp(rng.uniform(math.log(0.1), math.log(100.0), j))
    mu = rng.uniform(0.0, 1.5, j) * f_r
    worst, _ = _circle_error(c, 1.0, phi, eta, mu)
    assert worst >= acc.in_plane_floor("ggx", c, 1.0) - 1e-9


@pytest.mark.parametrize("theta, lobes", [(0.0, 3), (60.0, 3), (60.0, 4)])
def test_fitted_lobes_do_not_beat_the_floor(theta, lobes):
    # The fitted lobes of the LUT (the best sets sgbake finds) at roughness 1: their pointwise error
    # on the bound's circles must be at least the floor, and not far above it (the fit is close
    # to what the in-plane family allows: measured 19.4 / 33.3 / 33.3 % against 8.6 / 17.9 / 17.9 %).
    from sgbake.brdf import fit

    c = math.cos(math.radians(theta))
    res = fit.fit_slice("ggx", c, 1.0, lobes)
    worst, _ = _circle_error(c, 1.0, math.acos(c) + res.delta, res.sharpness, res.a + res.b)
    floor = acc.in_plane_floor("ggx", c, 1.0)
    assert floor - 1e-9 <= worst < 3.0 * floor, (worst, floor)
