"""The fit's vectorised kernels against numba's libm ``exp`` and the reference kernels."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings, strategies as st

from sgbake import sphere
from sgbake.lighting import _kernels


@settings(max_examples=200, deadline=None)
@given(st.floats(0.0, _kernels._CUT))
def test_exp_neg_is_exp_to_2e_14(e):
    # Taylor degree 15 of exp(-e/64), squared six times: the squarings multiply the rounding
    # error by 64 (measured at most 1.5e-14 on a grid of [0, 40])
    got = _kernels.exp_neg(e)
    assert np.isfinite(got)
    assert abs(got / math.exp(-e) - 1.0) < 2e-14


def test_exp_neg_on_a_dense_grid():
    e = np.linspace(0.0, _kernels._CUT, 20001)
    got = np.array([_kernels.exp_neg(v) for v in e])
    assert np.max(np.abs(got / np.exp(-e) - 1.0)) < 2e-14


def _lobes(rng, k, n):
    dirs = sphere.fibonacci_directions(n)
    axis = sphere.normalize(rng.normal(size=(k, 3)))
    # sharpness over the fit's whole range, incl. lobes antipodal to samples and past _CUT
    eta = np.geomspace(0.05, 1.4e5, k)
    axis[-1] = -dirs[0]
    mu = rng.random((k, 3)) + 0.01
    return dirs, axis, eta, mu


def test_stored_kernels_match_the_reference_kernels():
    rng = np.random.default_rng(5)
    dirs, axis, eta, mu = _lobes(rng, 32, 5000)
    sens = rng.normal(size=(dirs.shape[0], 3))
    g = np.empty((dirs.shape[0], 32))
    f = _kernels.mixture_evaluate_store(dirs, np.ascontiguousarray(axis.T), eta, np.ascontiguousarray(mu.T), g)
    f_ref = _kernels.mixture_evaluate(dirs, axis, eta, mu)
    # exp_neg's 2e-14 and a different summation order (fastmath): 1e-13 of the largest value
    np.testing.assert_allclose(f, f_ref, rtol=1e-12, atol=1e-13 * np.abs(f_ref).max())
    e = 0.5 * eta[None] * np.sum((dirs[:, None] - axis[None]) ** 2, axis=2)
    np.testing.assert_array_equal(g == 0.0, e > _kernels._CUT)   # skipped exactly where past the cut
    got = _kernels.mixture_grad_stored(dirs, sens, np.ascontiguousarray(axis.T), eta, np.ascontiguousarray(mu.T), g)
    want = _kernels.mixture_grad(dirs, sens, axis, eta, mu, 4)
    for a, b in zip(got, want):
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12 * np.abs(b).max())
        assert np.all(np.isfinite(a))
