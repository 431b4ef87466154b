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


def _objective_case(k=4, seed=3):
    """A fine adaptive set of a small sun map with its blur rows, and lobes near a start."""
    from sgbake.lighting import fit as F

    rng = np.random.default_rng(seed)
    img = np.full((64, 128, 3), 0.3) + 0.2 * rng.random((64, 128, 3))
    img[20:22, 40:42] = 500.0
    samples = F.adaptive_samples(img, 32, dilate=True)
    x0, _, _ = F._start_and_bounds(samples, *F.layout_init(samples, k))
    return F, samples, x0 + 0.05 * rng.standard_normal(x0.shape)


def _objective(F, samples, x, grad):
    cell, (dense, dc, sparse, sc) = F._derived_blur(samples)
    g = np.empty((samples.dirs.shape[0], x.size // 7))
    return _kernels.fit_objective(x, samples.dirs, samples.radiance, samples.omega, cell, dense, dc, sparse.indptr,
                                  sparse.indices, sparse.data, sc, samples.energy, g, grad)


def test_fit_objective_is_the_loss_written_in_numpy():
    F, samples, x = _objective_case()
    k = x.size // 7
    p = x.reshape(k, 7)
    axis = p[:, :3] / np.linalg.norm(p[:, :3], axis=1, keepdims=True)
    f = _kernels.mixture_evaluate(samples.dirs, axis, np.exp(p[:, 3]), np.exp(p[:, 4:]))
    r = f - samples.radiance
    om = samples.omega[:, None]
    want_rad = np.sum(om * r * r) / samples.energy
    # the blur terms as the fit defines them: cells of the solid-angle-weighted residual, each
    # scale's dense matrix, weight over the blurred map's norm
    terms, cell = F._blur_terms(samples)
    rc = np.stack([np.bincount(cell, weights=(om * r)[:, c], minlength=2048) for c in range(3)], axis=1)
    want = want_rad + sum(w * np.sum((np.asarray(m.todense() if hasattr(m, "todense") else m) @ rc) ** 2) / nb
                          for m, w, nb in terms)
    assert len(terms) == 2
    loss, rad = _objective(F, samples, x, np.empty(0))
    assert np.isclose(rad, want_rad, rtol=1e-12) and np.isclose(loss, want, rtol=1e-12)


def test_fit_objective_gradient_matches_finite_differences():
    F, samples, x = _objective_case()
    grad = np.empty_like(x)
    _objective(F, samples, x, grad)
    assert np.all(np.isfinite(grad))
    h = 1e-5
    for i in range(x.size):
        xp, xm = x.copy(), x.copy()
        xp[i] += h
        xm[i] -= h
        fd = (_objective(F, samples, xp, np.empty(0))[0] - _objective(F, samples, xm, np.empty(0))[0]) / (2 * h)
        # central differences: truncation O(h^2); rounding: the loss (order 1) is a sum over ~1e4
        # samples in fastmath order, about 1e-14 of it, so 1e-9 in the quotient
        assert np.isclose(fd, grad[i], rtol=1e-5, atol=1e-8), (i, fd, grad[i])
