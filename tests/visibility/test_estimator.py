"""The runtime's visible-fraction estimator (``sgbake.visibility.runtime.lobe_visible_fraction``)
on analytic signed distances, against dense quadrature of the same visibility."""

from __future__ import annotations

import numpy as np

from sgbake.sg import halfspace_fraction
from sgbake.visibility.reference import vmf_directions
from sgbake.visibility.runtime import LOBE_TAPS, TAP_SHARPNESS, lobe_taps, lobe_visible_fraction


def _lobes(rng, k, normal, lo=2.0, hi=2000.0):
    axis = rng.normal(size=(k, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    axis = np.where((axis @ normal < 0)[:, None], -axis, axis)
    return axis, np.exp(rng.uniform(np.log(lo), np.log(hi), k))


def test_taps_are_unit_and_follow_the_lobe():
    rng = np.random.default_rng(0)
    axis, eta = _lobes(rng, 200, np.array([0.0, 0.0, 1.0]), 0.5, 50.0)
    taps = lobe_taps(axis, eta)
    assert taps.shape == (200, LOBE_TAPS, 3)
    np.testing.assert_allclose(np.linalg.norm(taps, axis=-1), 1.0, atol=1e-12)
    # the taps' mean cosine is the quantile rule's midpoint sum of the lobe's mean cosine
    # E[cos] = coth(eta) - 1/eta: 16 midpoints of a smooth quantile function, within 0.02
    mean_cos = np.einsum("knj,kj->kn", taps, axis).mean(axis=1)
    assert np.abs(mean_cos - (1.0 / np.tanh(eta) - 1.0 / eta)).max() < 0.02


def test_horizon_alone_is_the_closed_form():
    # with the normal given, a lobe that only the horizon cuts gets T(eta, asin(n . axis)) exactly
    rng = np.random.default_rng(1)
    n = np.array([0.0, 1.0, 0.0])
    axis, eta = _lobes(rng, 500, n)
    normal = np.tile(n, (500, 1))

    def horizon(w):
        return np.arcsin(np.clip(w @ n, -1, 1))

    got = lobe_visible_fraction(horizon, axis, eta, normal)
    np.testing.assert_allclose(got, halfspace_fraction(eta, horizon(axis)), atol=1e-12)


def test_taps_follow_a_small_occluder_that_one_great_circle_cannot():
    # visibility: the upper hemisphere minus a circular cap of radius 0.35 rad near the lobe
    # (exact SSDF: min(horizon, angle to the cap's rim)); reference: 20 000 vMF quadrature points
    # of the same indicator (integration error below 0.001 at this count)
    rng = np.random.default_rng(2)
    n = np.array([0.0, 0.0, 1.0])
    k = 300
    axis, eta = _lobes(rng, k, n, 2.0, TAP_SHARPNESS)
    axis = np.where((axis @ n < 0.3)[:, None], n, axis)  # lobes well above the horizon
    offset = rng.normal(size=(k, 3)) * 0.5
    centre = axis + offset
    centre /= np.linalg.norm(centre, axis=1, keepdims=True)
    radius = 0.35

    def ssdf(w):
        c = centre.reshape(centre.shape[:1] + (1,) * (w.ndim - 2) + (3,))
        rim = np.arccos(np.clip(np.sum(w * c, axis=-1), -1, 1)) - radius
        return np.minimum(np.arcsin(np.clip(w @ n, -1, 1)), rim)

    dirs = vmf_directions(axis, eta, 20000)
    ref = (ssdf(dirs) > 0).mean(axis=1)
    normal = np.tile(n, (k, 1))
    single = np.abs(halfspace_fraction(eta, ssdf(axis)) - ref)
    taps = np.abs(lobe_visible_fraction(ssdf, axis, eta, normal) - ref)
    # measured: single direction mean 0.102, 32 taps 0.0070 (p95 0.019)
    assert taps.mean() < 0.5 * single.mean()
    assert taps.mean() < 0.025
    assert np.isfinite(taps).all()


def test_narrow_lobes_keep_the_single_direction():
    rng = np.random.default_rng(3)
    axis, eta = _lobes(rng, 100, np.array([0.0, 0.0, 1.0]), TAP_SHARPNESS, 2000.0)

    def d(w):
        return w[..., 0] - 0.2  # any distance field

    np.testing.assert_array_equal(lobe_visible_fraction(d, axis, eta), halfspace_fraction(eta, d(axis)))
