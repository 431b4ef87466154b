"""The compiled mixture kernel against the numpy reference algebra and a direct definition."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from benchmarks import sg_kernels as kernels
from sgbake import sg
from sgbake.errors import UsageError
from sgbake.sphere import fibonacci_directions, normalize


def _numpy_mixture(directions, axis, sharpness, amplitude):
    # sgbake.sg.evaluate broadcast over (N, K) and summed over lobes: the reference side.
    return sg.evaluate(directions[:, None], axis[None], sharpness[None], amplitude[None]).sum(axis=1)


def _long_double_mixture(directions, axis, sharpness, amplitude):
    """The definition ``mu exp(eta (w.xi - 1))`` in 80-bit extended precision: independent of
    both implementations (the cancellation in ``w.xi - 1`` costs ~1e-16 absolute in the exponent
    in long double, which is below the float64 rounding we test)."""
    d = directions.astype(np.longdouble)
    a = axis.astype(np.longdouble)
    cos = d @ a.T
    f = np.exp(sharpness.astype(np.longdouble)[None] * (cos - 1))
    return (f @ amplitude.astype(np.longdouble)).astype(np.float64)


def _mixture(rng, k, low=-4.0, high=5.0, channels=3):
    axis = normalize(rng.normal(size=(k, 3)))
    sharpness = 10.0 ** rng.uniform(low, high, k)
    amplitude = rng.uniform(0.0, 2.0, (k, channels))
    return axis, sharpness, amplitude


@pytest.mark.parametrize("threads", [1, 2])
def test_matches_numpy_sum_over_lobes(threads):
    rng = np.random.default_rng(1)
    directions = fibonacci_directions(4096)
    axis, sharpness, amplitude = _mixture(rng, 24)
    got = kernels.evaluate_mixture(directions, axis, sharpness, amplitude, threads=threads)
    want = _numpy_mixture(directions, axis, sharpness, amplitude)
    assert got.shape == (4096, 3) and got.dtype == np.float64
    # Same formula, same lobe order, only the summation differs: a few ulp of the largest term.
    scale = np.abs(amplitude).sum()
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-13 * scale)


def test_matches_extended_precision_definition():
    rng = np.random.default_rng(2)
    directions = fibonacci_directions(2000)
    # Moderate sharpness: here the textbook form in long double is accurate to ~1e-15 relative.
    axis, sharpness, amplitude = _mixture(rng, 16, low=-2.0, high=3.0)
    got = kernels.evaluate_mixture(directions, axis, sharpness, amplitude)
    want = _long_double_mixture(directions, axis, sharpness, amplitude)
    # float64 rounding of the exponent eta*|w-xi|^2/2 (<= 2e3 here): relative 2e3 * 2.2e-16 = 5e-13.
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-300)


def test_scalar_amplitude_and_near_axis_stability():
    # Directions 1e-8 rad from the axis of a lobe of sharpness 1e6: w.xi - 1 = -5e-17 cancels to
    # 0 or -1.1e-16 in float64 (a 100 % error in the exponent); the half chord keeps it.
    axis = np.array([[0.0, 0.0, 1.0]])
    theta = np.array([0.0, 1e-8, 1e-6, 1e-3])
    directions = np.stack([np.sin(theta), np.zeros_like(theta), np.cos(theta)], axis=-1)
    got = kernels.evaluate_mixture(directions, axis, np.array([1e6]), np.array([1.0]))
    assert got.shape == (4,)
    # exact: exp(-eta * 2 sin^2(theta/2)); relative rounding error <= eta*theta^2 * 1e-16.
    want = np.exp(-1e6 * 2.0 * np.sin(0.5 * theta) ** 2)
    np.testing.assert_allclose(got, want, rtol=1e-12)


@settings(max_examples=60, deadline=None)
@given(
    log_sharpness=st.floats(-4.0, 5.0),
    angle=st.sampled_from([0.0, 1e-8, 1e-4, 0.3, 1.5, 3.0, np.pi]),
    amplitude=st.floats(0.0, 65504.0),
)
def test_property_finite_nonnegative_and_equal_to_numpy(log_sharpness, angle, amplitude):
    eta = 10.0 ** log_sharpness
    axis = np.array([[0.0, 1.0, 0.0]])
    directions = np.array([[np.sin(angle), np.cos(angle), 0.0], [0.0, 1.0, 0.0], [0.0, -1.0, 0.0]])
    got = kernels.evaluate_mixture(directions, axis, np.array([eta]), np.array([[amplitude]]))
    assert np.all(np.isfinite(got)) and np.all(got >= 0.0)
    want = _numpy_mixture(directions, axis, np.array([eta]), np.array([[amplitude]]))
    # identical formula per lobe: bit-for-bit up to one rounding of the product.
    np.testing.assert_allclose(got, want, rtol=4e-16, atol=0)


def test_bad_shapes_are_usage_errors():
    d = np.zeros((4, 3))
    with pytest.raises(UsageError, match="directions"):
        kernels.evaluate_mixture(np.zeros((4, 2)), np.zeros((1, 3)), np.ones(1), np.ones((1, 3)))
    with pytest.raises(UsageError, match="same number of lobes"):
        kernels.evaluate_mixture(d, np.zeros((2, 3)), np.ones(1), np.ones((2, 3)))
    with pytest.raises(UsageError, match="sharpness"):
        kernels.evaluate_mixture(d, np.zeros((1, 3)), np.array([-1.0]), np.ones((1, 3)))
    with pytest.raises(UsageError, match="threads"):
        kernels.evaluate_mixture(d, np.zeros((1, 3)), np.ones(1), np.ones((1, 3)), threads=0)
