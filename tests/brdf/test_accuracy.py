"""The accuracy oracles themselves, against independent integrators, and the LUT against them."""

from __future__ import annotations

import math

import numpy as np
import pytest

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
