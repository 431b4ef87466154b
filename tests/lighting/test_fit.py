"""SG mixture fit: gradients against finite differences, recovery of known lobes, determinism,
and the error report against independent quadrature (sgbake.testing)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from sgbake import sg, sphere, testing
from sgbake.errors import UsageError
from sgbake.lighting import _kernels, metrics
from sgbake.lighting.fit import fit_mixture, fixed_layout_fit, uniform_samples

from .conftest import sg_map


def test_gradient_matches_finite_differences():
    rng = np.random.default_rng(0)
    n, k = 400, 3
    dirs = sphere.fibonacci_directions(n)
    om = np.full(n, 4 * np.pi / n)
    target = rng.random((n, 3))
    axis = sphere.normalize(rng.normal(size=(k, 3)))
    eta = np.array([0.7, 5.0, 40.0])
    mu = rng.random((k, 3)) + 0.1

    def loss(ax, et, m):
        f = _kernels.mixture_evaluate(dirs, ax, et, m)
        return np.sum(om[:, None] * (f - target) ** 2)

    f = _kernels.mixture_evaluate(dirs, axis, eta, mu)
    d_axis, d_eta, d_mu = _kernels.mixture_grad(dirs, 2 * om[:, None] * (f - target), axis, eta, mu, 2)
    h = 1e-6
    for i in range(k):
        e2 = eta.copy(); e2[i] += h
        e1 = eta.copy(); e1[i] -= h
        # central differences: truncation O(h^2) and rounding 1e-16/h
        assert np.isclose((loss(axis, e2, mu) - loss(axis, e1, mu)) / (2 * h), d_eta[i], rtol=1e-5, atol=1e-9)
        for c in range(3):
            m2 = mu.copy(); m2[i, c] += h
            m1 = mu.copy(); m1[i, c] -= h
            assert np.isclose((loss(axis, eta, m2) - loss(axis, eta, m1)) / (2 * h), d_mu[i, c], rtol=1e-5, atol=1e-9)
            # the axis stays a unit vector: compare the tangential part, the only one the fit
            # uses (d/dh loss(normalize(xi + h e_c)) = ((I - xi xi^T) g)_c)
            a2 = axis.copy(); a2[i, c] += h; a2 = sphere.normalize(a2)
            a1 = axis.copy(); a1[i, c] -= h; a1 = sphere.normalize(a1)
            tangential = d_axis[i] - (d_axis[i] @ axis[i]) * axis[i]
            assert np.isclose((loss(a2, eta, mu) - loss(a1, eta, mu)) / (2 * h), tangential[c], rtol=1e-5, atol=1e-9)


def test_recovers_known_lobes_and_is_deterministic():
    axes = [sphere.normalize([0.2, 0.9, 0.3]), sphere.normalize([-0.7, 0.1, 0.7]), [0.0, -1.0, 0.0]]
    img = sg_map(64, axes, [40.0, 8.0, 1.5], [[5.0, 4.0, 3.0], [0.5, 1.0, 2.0], [0.3, 0.3, 0.2]])
    a = fit_mixture(img, lobes=3)
    b = fit_mixture(img, lobes=3)
    np.testing.assert_array_equal(a.amplitude, b.amplitude)   # no randomness anywhere
    err = metrics.radiance_error(img, a)
    # the map is exactly a 3-lobe mixture, sampled on 64 x 32 texels: the fit finds it to well
    # under 1 % (measured 2e-3; the blur term of the loss and the evaluation cap keep it from 0)
    assert err < 0.02, err
    assert a.stages and all(s["evaluations"] > 0 for s in a.stages)


def test_more_lobes_do_not_fit_worse(sun_map):
    img = sun_map
    errs = [metrics.radiance_error(img, fit_mixture(img, lobes=k)) for k in (2, 8)]
    assert errs[1] <= errs[0] * 1.001
    # and the free fit beats the fixed-layout baseline at equal K on a sun map
    base = fixed_layout_fit(uniform_samples(img, 128), 8)
    assert errs[1] < 0.5 * metrics.radiance_error(img, base)


def test_max_error_picks_a_lobe_count():
    axes = [sphere.normalize([0.2, 0.9, 0.3]), sphere.normalize([-0.7, 0.1, 0.7])]
    img = sg_map(64, axes, [30.0, 5.0], [[5.0, 4.0, 3.0], [0.5, 1.0, 2.0]], 0.0)
    res = fit_mixture(img, max_error=0.05)
    assert metrics.radiance_error(img, res) <= 0.05 and 1 <= res.lobes <= 4


def test_irradiance_reference_matches_quadrature():
    """The SH irradiance of a one-lobe map against sgbake.testing's radial quadrature."""
    axis = sphere.normalize([0.3, 0.5, -0.8])
    eta = 6.0
    img = sg_map(256, [axis], [eta], [[1.0, 1.0, 1.0]])
    e = metrics.irradiance_map(img)[..., 0]
    normals = sphere.latlong_directions(metrics.REPORT_GRID, metrics.REPORT_GRID // 2)
    idx = [(5, 7), (20, 40), (32, 64), (50, 100), (60, 3)]
    for r, c in idx:
        ref = testing.reference_irradiance(eta, float(normals[r, c] @ axis))
        # texel quadrature of a 256 x 128 map (midpoint rule, texels of 0.025 rad on a lobe of
        # width 0.4 rad) and the degree-128 truncation: 2e-3 of the lobe's energy
        assert abs(e[r, c] - ref) < 2e-3 * testing.reference_integral(eta), (r, c, e[r, c], ref)


def test_error_report_of_an_exact_fit_is_small():
    axis = sphere.normalize([0.3, 0.5, -0.8])
    img = sg_map(256, [axis], [6.0], [[1.0, 2.0, 3.0]])
    from sgbake.lighting.fit import FitResult
    exact = FitResult(axis[None], np.array([6.0]), np.array([[1.0, 2.0, 3.0]]))
    errs = metrics.fit_errors(img, exact)
    # the map is the mixture sampled at its texels (float32 storage): the texel figures are rounding
    assert errs["radiance"] < 1e-6 and errs["irradiance_texels"] < 1e-6
    # the mixture's own irradiance and Γ are exact, the map's are the midpoint rule on 256 x 128
    # texels of a lobe 0.4 rad wide (measured 2.0e-5; Γ at sharpness 1000, a lobe of 2.4 texels,
    # 1.2e-4): a figure that measured the quadrature and not the fit would be 10x larger
    assert errs["irradiance"] < 1e-4
    assert all(v < 1e-3 for v in errs["gamma"].values()), errs["gamma"]
    # the runtime irradiance adds Tokuyoshi 2024's fit error (<= 0.0013 of the lobe energy)
    assert errs["irradiance_runtime"] < 0.01


def test_mixture_irradiance_matches_quadrature_and_the_energy_of_a_point_light():
    """The report's irradiance of a mixture (Funk-Hecke series, degree 128) against brute-force
    quadrature for broad lobes, and against ``energy * max(0, n.xi)`` for a lobe far narrower than
    any texel (a sun of sharpness 1e5, 0.2 degrees), where a texel-sampled figure fails."""
    rng = np.random.default_rng(3)
    axes = sphere.normalize(rng.normal(size=(4, 3)))
    eta = np.array([0.01, 1.0, 10.0, 100.0])
    mu = rng.random((4, 3)) + 0.1
    normals = sphere.normalize(rng.normal(size=(40, 3)))
    got = metrics.mixture_irradiance(axes, eta, mu, normals)
    w = 1024
    dirs = sphere.latlong_directions(w, w // 2).reshape(-1, 3)
    om = np.broadcast_to(sphere.latlong_solid_angles(w, w // 2), (w // 2, w)).reshape(-1)
    f = np.exp(eta[None] * (dirs @ axes.T - 1.0)) @ mu
    ref = (np.maximum(normals @ dirs.T, 0.0) * om[None]) @ f
    # midpoint rule of a 1024 x 512 map on lobes >= 0.1 rad wide, and the degree-128 truncation
    # of the clamped cosine (3e-4 of the figure): measured 5e-7 relative
    np.testing.assert_allclose(got, ref, rtol=2e-3, atol=2e-3 * np.abs(ref).max())
    sun = sphere.normalize(np.array([[0.2, 0.7, -0.4]]))
    e_sun = metrics.mixture_irradiance(sun, np.array([1e5]), np.array([[65000.0, 60000.0, 50000.0]]), normals)
    energy = sg.integral(1e5, 1.0) * np.array([65000.0, 60000.0, 50000.0])
    expect = np.maximum(normals @ sun[0], 0.0)[:, None] * energy[None]
    # a lobe of width 3e-3 rad against a point: the cosine varies by 3e-3 across it, and the
    # degree-128 truncation smooths the terminator (normals within ~1/128 rad of it)
    far = np.abs(normals @ sun[0]) > 0.05
    np.testing.assert_allclose(e_sun[far], expect[far], rtol=5e-3, atol=5e-3 * energy.max())
    # behind the terminator the truncated series rings (measured -5e-4 of the energy; the map's
    # reference carries the same truncation, so the figure compares like with like)
    assert np.all(np.isfinite(e_sun)) and np.all(e_sun >= -1e-3 * energy.max())


@settings(max_examples=10, deadline=None)
@given(st.floats(1e-4, 1e5), st.floats(1e-6, 6.5e4))
def test_fit_never_returns_nan(eta, peak):
    img = sg_map(32, [[0.0, 0.6, 0.8]], [eta], [[peak, peak, peak]], 1e-3)
    res = fit_mixture(img, lobes=2, evaluations=(30, 10))
    for arr in (res.axis, res.sharpness, res.amplitude):
        assert np.all(np.isfinite(arr))
    assert np.all(res.sharpness > 0) and np.all(res.amplitude > 0)


def test_bad_arguments():
    img = np.ones((16, 32, 3), np.float32)
    with pytest.raises(UsageError):
        fit_mixture(img)
    with pytest.raises(UsageError):
        fit_mixture(img, lobes=0)
    with pytest.raises(UsageError):
        fit_mixture(np.ones((16, 16, 3)), lobes=2)


def test_amplitude_resolve_recovers_amplitudes_and_estimates_irradiance():
    """The re-solve on a map that is exactly a mixture: with the true axes and sharpness and wrong
    amplitudes it finds the true ones at every weight (both terms vanish there), and its
    irradiance loss estimate agrees with the error report's exact convolution."""
    from sgbake.lighting.fit import FitResult, adaptive_samples, resolve_amplitudes

    axes = sphere.normalize(np.array([[0.2, 0.9, 0.3], [-0.7, 0.1, 0.7], [0.0, -1.0, 0.0]]))
    eta = np.array([40.0, 8.0, 1.5])
    mu = np.array([[5.0, 4.0, 3.0], [0.5, 1.0, 2.0], [0.3, 0.3, 0.2]])
    img = sg_map(256, axes, eta, mu)
    samples = adaptive_samples(img, 64, dilate=True)
    wrong = mu * np.array([[2.0], [0.5], [3.0]])
    for m, lr, le in resolve_amplitudes(samples, axes, eta, wrong, (0.0, 10.0)):
        # float32 storage of the map (rel. 6e-8) and the block averages of the sample set (the
        # lobes vary inside a 4x4-texel block): amplitudes to 1e-3 relative
        np.testing.assert_allclose(m, mu, rtol=1e-3)
        # the same block averages against the lobes at block centres: measured 1.1e-6
        assert lr < 1e-5
    # a 2-lobe fit of the 3-lobe map: the estimate on 32 x 16 normals and 64 x 32 cells against
    # the report's degree-128 SH convolution on 128 x 64 normals, within 20 % of the figure
    ((m, lr, le),) = resolve_amplitudes(samples, axes[:2], eta[:2], mu[:2], (3.0,))
    report = metrics.fit_errors(img, FitResult(axes[:2], eta[:2], m), gamma_sharpness=())
    est = np.sqrt(le)
    assert abs(est - report["irradiance"]) < 0.2 * report["irradiance"], (est, report["irradiance"])
    assert abs(np.sqrt(lr) - report["radiance"]) < 0.05 * report["radiance"]


def test_a_moon_and_a_sky_both_get_lobes(shared_data):
    """moonless_golf: a moon of two texels holds 90 % of the map's squared radiance, the dim sky
    all of its irradiance. The greedy start alone spent its lobes on the moon and lost to the
    fixed layout, which has none there (radiance error 0.66, as bad as the baseline's 1.0); the
    hybrid start keeps both."""
    from sgbake.lighting.environment import load_environment, resample_latlong
    from sgbake.lighting.fit import adaptive_samples

    path = shared_data / "envmaps" / "moonless_golf_1k.hdr"
    if not path.exists():
        pytest.skip("moonless_golf_1k.hdr is not in the shared data")
    img = resample_latlong(load_environment(path)[0], 512)
    fit = fit_mixture(img, lobes=32)
    errs = metrics.fit_errors(img, fit, gamma_sharpness=())
    base = metrics.radiance_error(img, fixed_layout_fit(adaptive_samples(img, 128, dilate=True), 32))
    # measured at 512 x 256: radiance 0.139 against the baseline's 0.999, irradiance 0.94 %
    assert errs["radiance"] < 0.5 * base, (errs["radiance"], base)
    assert errs["irradiance"] < 0.03, errs["irradiance"]


def test_a_sun_of_one_texel_keeps_its_energy():
    """A sun of one texel on a 64 x 32 sky (1e4 times the sky's radiance): a lobe sharper than the
    texel could match the texel's centre while carrying a fraction of its energy (measured with the
    earlier quarter-texel sharpness bound: radiance 0.008 but irradiance 50.8 %). The exact
    irradiance of the fitted mixture against the map's: measured 0.67 %."""
    img = sg_map(64, [[0.0, 1.0, 0.0], sphere.normalize([0.6, -0.2, 0.7])], [1.5, 3.0],
                 [[0.3, 0.4, 0.6], [0.1, 0.1, 0.08]]).astype(np.float64)
    img[9, 40] += 1e4
    fit = fit_mixture(img, lobes=8)
    errs = metrics.fit_errors(img, fit, gamma_sharpness=())
    assert errs["irradiance"] < 0.03, errs
    # the lobe on the sun spreads over about one texel: its centre value is not the texel's, so the
    # radiance error is that texel's (measured 0.245), bounded well below "no sun at all" (1.0)
    assert errs["radiance"] < 0.4, errs


def _example_sky(width):
    from sgbake.scene import procedural as proc

    sun = sphere.normalize(np.array([-0.4, 0.5, 0.6]))
    return proc.sky_map(width, width // 2, sun_direction=tuple(sun)), sun


def test_sky_beside_a_sun_keeps_its_energy(monkeypatch):
    # A sun's lobe is broader than its disk: its skirt overshoots the map a few degrees out, and
    # plain L2 pays for that by starving every neighbouring lobe, so the sky around the sun (what a
    # shadow takes away) loses energy. The sharpness-32 blur term (fit.LOCAL_BLUR) must keep the
    # mixture's Γ_L at sharpness 32 (the sky seen through a lobe 10 degrees wide) within 3.2 % of the
    # map's, where without it the error is above 3.5 % (measured on the `diffuse` example's sky,
    # 256x128, K = 32: 2.4 % with the term, 4.0 % without); and the energy 6-40 degrees from the sun
    # must be closer to the map's.
    from sgbake.lighting import fit as fit_module

    img, sun = _example_sky(256)
    d = sphere.latlong_directions(256, 128).reshape(-1, 3)
    om = np.broadcast_to(sphere.latlong_solid_angles(256, 128), (128, 256)).reshape(-1)
    ring = (d @ sun < np.cos(np.radians(6.0))) & (d @ sun > np.cos(np.radians(40.0)))
    luma = np.array([0.2126, 0.7152, 0.0722])

    def score():
        res = fit_mixture(img, lobes=32)
        g32 = metrics.fit_errors(img, res, gamma_sharpness=(32.0,))["gamma"]["32"]
        ring_ratio = np.sum((res.evaluate(d) @ luma * om)[ring]) / np.sum((img.reshape(-1, 3) @ luma * om)[ring])
        return g32, ring_ratio

    with_term = score()
    monkeypatch.setattr(fit_module, "LOCAL_BLUR", (32.0, 384, 0.0))
    without = score()
    assert with_term[0] < 0.032 < 0.035 < without[0], (with_term, without)
    assert abs(with_term[1] - 1.0) < abs(without[1] - 1.0), (with_term, without)
