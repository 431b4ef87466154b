"""The runtime's visible-fraction estimator (``sgbake.visibility.runtime.lobe_visible_fraction``)
on analytic signed distances, against dense quadrature of the same visibility."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sgbake.sg import halfspace_fraction
from sgbake.visibility.reference import vmf_directions
from sgbake.visibility.runtime import LOBE_TAPS, TAP_SHARPNESS, lobe_taps, lobe_visible_fraction, lobe_visible_part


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


def _visible_mean(dirs, visible, fallback):
    total = np.sum(dirs * visible[..., None], axis=1)
    length = np.linalg.norm(total, axis=1, keepdims=True)
    return np.where(length > 1e-9, total / np.maximum(length, 1e-300), fallback)


def _angle(a, b):
    return np.arccos(np.clip(np.sum(a * b, axis=-1), -1.0, 1.0))


def test_bent_axis_follows_the_visible_part_of_the_lobe():
    # The bent lookup's direction (lobe_visible_part) against the mean direction of the visible
    # part by 20 000 vMF points, on two visibility fields with exact SSDFs: a great circle at a
    # random distance and orientation (the model's own case: narrow lobes should land on it) and
    # the upper hemisphere minus a cap of radius 0.35 rad near the lobe (not a great circle).
    # Lobes that are partly visible (10-90 %) only: elsewhere there is little to bend.
    rng = np.random.default_rng(4)
    k = 400
    n = np.array([0.0, 0.0, 1.0])
    axis, eta = _lobes(rng, k, n, 2.0, 2000.0)
    axis = np.where((axis @ n < 0.3)[:, None], n, axis)
    pole = rng.normal(size=(k, 3))
    pole /= np.linalg.norm(pole, axis=1, keepdims=True)
    sigma = 1.0 / np.sqrt(eta)
    # a boundary within about 1.5 sigma of the axis: pole . axis = sin d
    d_axis = rng.uniform(-1.5, 1.5, k) * np.minimum(sigma, 0.6)
    pole = pole - np.sum(pole * axis, axis=1, keepdims=True) * axis
    pole /= np.linalg.norm(pole, axis=1, keepdims=True)
    pole = np.cos(d_axis)[:, None] * pole + np.sin(d_axis)[:, None] * axis
    centre = axis + rng.normal(size=(k, 3)) * 0.5
    centre /= np.linalg.norm(centre, axis=1, keepdims=True)

    def great_circle(w):
        p = pole.reshape(pole.shape[:1] + (1,) * (w.ndim - 2) + (3,))
        return np.arcsin(np.clip(np.sum(w * p, axis=-1), -1, 1))

    def cap(w):
        c = centre.reshape(centre.shape[:1] + (1,) * (w.ndim - 2) + (3,))
        rim = np.arccos(np.clip(np.sum(w * c, axis=-1), -1, 1)) - 0.35
        return np.minimum(np.arcsin(np.clip(w @ n, -1, 1)), rim)

    dirs = vmf_directions(axis, eta, 20000)
    measured = {}
    for name, field in (("great circle", great_circle), ("cap", cap)):
        visible = field(dirs) > 0
        frac = visible.mean(axis=1)
        truth = _visible_mean(dirs, visible, axis)
        bent, fraction = lobe_visible_part(field, axis, eta)
        np.testing.assert_array_equal(fraction, lobe_visible_fraction(field, axis, eta))
        assert np.isfinite(bent).all()
        np.testing.assert_allclose(np.linalg.norm(bent, axis=1), 1.0, atol=1e-12)
        sel = (frac > 0.1) & (frac < 0.9)
        measured[name] = (np.median(_angle(bent, truth)[sel]), np.median(_angle(axis, truth)[sel]), sel.sum())
    # measured (median angle to the visible part's mean, bent / axis, rad; lobes): great circle
    # 0.0056 / 0.104 (351), cap 0.016 / 0.090 (171)
    for name, (bent_err, axis_err, count) in measured.items():
        assert count > 50, name
        assert bent_err < 0.5 * axis_err, (name, measured)
    assert measured["great circle"][0] < 0.2 * measured["great circle"][1], measured


@settings(max_examples=200, deadline=None)
@given(log_eta=st.floats(np.log(1e-4), np.log(1e5)), d=st.floats(-4.0, 4.0),
       gt=st.one_of(st.just(0.0), st.floats(-20.0, 20.0)), gb=st.one_of(st.just(0.0), st.floats(-20.0, 20.0)),
       seed=st.integers(0, 2**31 - 1))
def test_bend_axis_is_a_unit_turn_of_at_most_a_right_angle(log_eta, d, gt, gb, seed):
    # Over the sharpness users hit, distances past +-pi/2 (clamped), saturated and steep
    # gradients and none at all: a unit vector within pi/2 of the axis, in the plane of the axis
    # and the gradient, turned towards the gradient (never away), and the axis itself without one.
    from sgbake.sphere import orthonormal_basis
    from sgbake.visibility.runtime import bend_axis

    rng = np.random.default_rng(seed)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    t, b = orthonormal_basis(axis)
    bent = bend_axis(axis, np.exp(log_eta), d, gt, gb, t, b)
    assert np.all(np.isfinite(bent))
    assert abs(np.linalg.norm(bent) - 1.0) < 1e-12
    assert bent @ axis >= -1e-12
    g = gt * t + gb * b
    if np.hypot(gt, gb) < 1e-4:
        np.testing.assert_array_equal(bent, axis)
    else:
        assert bent @ g >= -1e-9
        assert abs(bent @ np.cross(axis, g)) < 1e-9 * np.linalg.norm(g)
