"""The chain-against-source oracle: its ring quadrature against the direct texel sum, and both
against the closed form of an SG environment (Iwasaki 2013, eq. (8)-(9))."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings, strategies as st

from sgbake import sg, sphere
from sgbake.lighting import chain_error
from sgbake.lighting.prefilter import PrefilteredChain, brute_force_prefiltered

from tests.lighting.conftest import sg_map

AXIS = sphere.normalize(np.array([0.3, 0.8, -0.5]))


def _closed_form(dirs, eta, axis, lam, amp):
    """``∫ L G(.; xi, eta) / ∫ G(.; xi, eta)`` for ``L = amp G(.; axis, lam)``, exact."""
    ip = sg.inner_product(dirs, eta, 1.0, np.asarray(axis, np.float64), lam, 1.0)
    return (ip / sg.integral(eta, 1.0))[:, None] * np.asarray(amp, np.float64)


def _analytic_chain(eta_levels, sizes, axis, lam, amp):
    levels = []
    for eta, s in zip(eta_levels, sizes):
        d = sphere.cube_directions(s).reshape(-1, 3)
        levels.append(_closed_form(d, eta, axis, lam, amp).reshape(6, s, s, 3).astype(np.float32))
    return PrefilteredChain(levels, np.asarray(eta_levels, np.float64))


@settings(max_examples=25, deadline=None)
@given(eta=st.floats(0.05, 5000.0), z=st.floats(-1.0, 1.0), shift=st.floats(0.0, 0.2),
       seed=st.integers(0, 1000))
def test_ring_quadrature_is_the_direct_texel_sum(eta, z, shift, seed):
    rng = np.random.default_rng(seed)
    img = rng.random((24, 48, 3)) ** 6 * 1e3          # heavy-tailed: a few bright texels
    dirs = chain_error.ring_directions(48, z, shift)
    got = chain_error.ring_quadrature(chain_error._row_spectra(img), 48, z, shift, eta)
    ref = brute_force_prefiltered(img, dirs, eta)
    assert np.all(np.isfinite(got))
    # the same sum, reordered through an FFT: float64 rounding of the ring's largest term
    np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-11 * np.abs(ref).max())


@settings(max_examples=20, deadline=None)
@given(lam=st.floats(1.0, 60.0), eta=st.floats(0.25, 400.0), z=st.floats(-0.999, 0.999))
def test_ring_quadrature_matches_the_closed_form_of_an_sg_map(lam, eta, z):
    amp = np.array([2.0, 1.0, 0.5])
    img = sg_map(512, [AXIS], [lam], [amp]).astype(np.float64)
    got = chain_error.ring_quadrature(chain_error._row_spectra(img), 512, z, 0.0, eta)
    ref = _closed_form(chain_error.ring_directions(512, z, 0.0), eta, AXIS, lam, amp)
    # texel-centre quadrature of a lobe of sharpness lam + eta on 0.7-degree texels: midpoint
    # rule, relative h^2 (lam + eta) / 24 <= 3e-3 of the peak at these sharpness values
    peak = float(np.abs(ref).max())
    assert np.abs(got - ref).max() <= 3e-3 * peak + 1e-12


def test_chain_of_the_closed_form_scores_near_zero_and_a_scaled_one_its_scale():
    lam, amp = 30.0, np.array([3.0, 2.0, 1.0])
    img = sg_map(512, [AXIS], [lam], [amp], floor=0.1).astype(np.float64)
    eta = [64.0, 16.0, 4.0]
    chain = _analytic_chain(eta, [128, 64, 32], AXIS, lam, amp)
    # the floor's P is the floor itself: add it to every level
    chain.levels = [lv + np.float32(0.1) for lv in chain.levels]
    errs = chain_error.chain_source_errors(img, chain, rings=16, per_ring=48, peak_rings=4)
    for row in errs:
        for name in ("sphere", "peak"):
            # bilinear reconstruction at 8 texels per lobe width (h^2 eta / 8 <= 1e-3) plus the
            # source's midpoint-rule error (<= 2e-3, as above)
            assert row[name]["rmse"] < 4e-3, (row, name)
    scaled = PrefilteredChain([lv * np.float32(1.02) for lv in chain.levels], chain.sharpness)
    for row in chain_error.chain_source_errors(img, scaled, rings=16, per_ring=48, peak_rings=4):
        for name in ("sphere", "peak"):
            assert abs(row[name]["bias"] - 0.02) < 4e-3
            assert abs(row[name]["median_bias"] - 0.02) < 4e-3
            assert abs(row[name]["rmse"] - 0.02) < 4e-3
    assert chain_error.worst_level_error(errs) < 4e-3


@settings(max_examples=10, deadline=None)
@given(scale=st.floats(1e-4, 1e5), seed=st.integers(0, 100))
def test_figures_do_not_depend_on_the_map_scale_and_stay_finite(scale, seed):
    rng = np.random.default_rng(seed)
    img = rng.random((16, 32, 3)) ** 4
    chain = PrefilteredChain([np.full((6, 4, 4, 3), float(img.mean()), np.float32)], np.array([1.0]))
    a = chain_error.chain_source_errors(img, chain, rings=6, per_ring=16, peak_rings=2)[0]
    big = PrefilteredChain([chain.levels[0] * np.float32(scale)], chain.sharpness)
    b = chain_error.chain_source_errors(img * scale, big, rings=6, per_ring=16, peak_rings=2)[0]
    for name in ("sphere", "peak"):
        for key in ("rmse", "bias", "median_bias", "max_rel"):
            assert np.isfinite(b[name][key])
            assert abs(a[name][key] - b[name][key]) <= 1e-5 * max(1.0, abs(a[name][key]))


def test_brightest_directions_find_a_sun():
    sun = sphere.normalize(np.array([0.5, 0.6, 0.35]))
    img = sg_map(256, [sun], [2e4], [[1e4, 1e4, 1e4]], floor=1.0)
    d = chain_error.brightest_directions(img, 4)
    assert np.all(d @ sun > np.cos(np.radians(3.0)))
