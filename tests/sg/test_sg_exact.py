"""The exact SG identities against quadrature (sgbake.testing), over sharpness 1e-6..1e6.

Tolerance: 1e-9 relative. The quadrature itself is good to about 1e-13 (test_testing.py); what
remains is the rounding that float64 inputs carry into ``eta (cos - 1)``: an axis known to 1 ulp
moves the exponent by about ``eta * 1e-16 * angle``, at most 1e-10 at eta = 1e6.
"""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from sgbake import sg
from sgbake import testing as T

RTOL = 1e-9


def unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def random_unit(rng):
    return unit(rng.normal(size=3))


sharpness_st = st.floats(-6.0, 6.0).map(lambda e: 10.0 ** e)
angle_kind = st.sampled_from(["identical", "near", "generic", "antipodal", "near_antipodal"])
vector_st = st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)).filter(
    lambda v: np.linalg.norm(v) > 0.1).map(unit)


def second_axis(a1, kind, v):
    if kind == "identical":
        return a1.copy()
    if kind == "near":
        return unit(a1 + 1e-7 * v)
    if kind == "antipodal":
        return -a1
    if kind == "near_antipodal":
        return unit(-a1 + 1e-5 * v)
    return v


@settings(max_examples=150, deadline=None)
@given(a1=vector_st, v=vector_st, kind=angle_kind, e1=sharpness_st, e2=sharpness_st,
       equal=st.booleans())
def test_inner_product_matches_quadrature(a1, v, kind, e1, e2, equal):
    if equal:
        e2 = e1
    a2 = second_axis(a1, kind, v)
    ref = T.reference_inner_product(a1, e1, a2, e2)
    val = sg.inner_product(a1, e1, 1.0, a2, e2, 1.0)
    assert np.isfinite(val) and val >= 0.0
    if ref < 1e-290:  # underflows in the reference too: both must be ~0
        assert val < 1e-280
        return
    assert val == pytest.approx(ref, rel=RTOL)


@pytest.mark.parametrize("eta", [1e-6, 1e-4, 1e-2, 0.3, 0.5, 1.0, 7.0, 88.0, 1e3, 1e5, 1e6])
def test_integral_matches_quadrature(eta):
    assert sg.integral(eta, 1.0) == pytest.approx(T.reference_integral(eta), rel=RTOL)


def test_integral_limits_and_colour():
    # eta -> 0: the whole sphere, 4 pi; never the 2 pi/eta shortcut (which exceeds 4 pi below 0.5).
    assert sg.integral(0.0, 1.0) == pytest.approx(4 * np.pi, rel=1e-15)
    assert sg.integral(0.25, 1.0) < 4 * np.pi
    rgb = sg.integral(np.array([1.0, 10.0]), np.array([[1.0, 2.0, 3.0], [0.0, 1.0, 0.5]]))
    assert rgb.shape == (2, 3)
    assert rgb[0, 1] == pytest.approx(2 * sg.integral(1.0, 1.0), rel=1e-15)


@settings(max_examples=100, deadline=None)
@given(a1=vector_st, v=vector_st, kind=angle_kind, e1=sharpness_st, e2=sharpness_st,
       w=vector_st)
def test_product_is_pointwise_product(a1, v, kind, e1, e2, w):
    a2 = second_axis(a1, kind, v)
    axis, eta, mu = sg.product(a1, e1, 1.0, a2, e2, 1.0)
    assert np.all(np.isfinite(axis)) and np.isfinite(eta) and np.isfinite(mu)
    assert eta >= 0 and mu >= 0
    # Check at the product's peak and at a generic direction (independent: direct evaluation).
    for d in (axis, w):
        direct = T.sg_value(d, a1, e1) * T.sg_value(d, a2, e2)
        got = sg.evaluate(d, axis, eta, mu)
        if direct < 1e-280:
            assert got < 1e-270
        else:
            # Direct evaluation itself carries rounding ~ eta * 1e-16 in each exponent.
            tol = RTOL + 4e-16 * (e1 + e2)
            assert got == pytest.approx(direct, rel=tol)


def test_product_antipodal_equal_sharpness_is_constant():
    z = np.array([0.0, 0.0, 1.0])
    axis, eta, mu = sg.product(z, 5.0, 2.0, -z, 5.0, 3.0)
    assert eta == 0.0 and np.all(np.isfinite(axis))
    assert mu == pytest.approx(6.0 * np.exp(-10.0), rel=1e-14)


@settings(max_examples=100, deadline=None)
@given(a=vector_st, w=vector_st, e=sharpness_st, amp=st.floats(0.0, 1e30))
def test_evaluate_finite_and_exact(a, w, e, amp):
    val = sg.evaluate(w, a, e, amp)
    assert np.isfinite(val) and val >= 0
    ref = amp * np.exp(e * (np.dot(w, a) - 1.0))  # textbook form: fine in float64 for |e| <= 1e6
    assert val == pytest.approx(ref, rel=1e-9 + 1e-15 * e, abs=1e-300)


def test_evaluate_near_axis_no_cancellation():
    # 1e-9 rad off the axis at eta = 1e6: exponent -5e-13; the textbook form rounds w.xi to 1.
    a = np.array([0.0, 0.0, 1.0])
    w = np.array([np.sin(1e-9), 0.0, np.cos(1e-9)])
    got = sg.evaluate(w, a, 1e6, 1.0)
    assert got == pytest.approx(np.exp(-0.5 * 1e6 * 1e-18), rel=1e-15)


def test_inner_product_stable_where_textbook_form_fails():
    z = np.array([0.0, 0.0, 1.0])
    # Antipodal, equal sharpness: the sinh(r)/r form is 0/0.
    val = sg.inner_product(z, 3.0, 1.0, -z, 3.0, 1.0)
    assert val == pytest.approx(4 * np.pi * np.exp(-6.0), rel=1e-14)
    # eta1 + eta2 = 2000: exp(eta1 + eta2) overflows in float64.
    val = sg.inner_product(z, 1000.0, 1.0, z, 1000.0, 1.0)
    assert val == pytest.approx(2 * np.pi / 2000.0, rel=1e-12)


def test_broadcasting_and_colour_shapes():
    rng = np.random.default_rng(1)
    dirs = np.stack([random_unit(rng) for _ in range(7)])[:, None, :]      # (7, 1, 3)
    axes = np.stack([random_unit(rng) for _ in range(4)])                  # (4, 3)
    eta = rng.uniform(1, 50, 4)
    amp = rng.uniform(0, 2, (4, 3))
    assert sg.evaluate(dirs, axes, eta, amp).shape == (7, 4, 3)
    assert sg.evaluate(dirs, axes, eta, amp[:, 0]).shape == (7, 4)
    ip = sg.inner_product(axes, eta, amp, axes[::-1], eta[::-1], 1.0)
    assert ip.shape == (4, 3)
    ax, s, mu = sg.product(axes, eta, amp, axes[::-1], eta[::-1], amp[::-1])
    assert ax.shape == (4, 3) and s.shape == (4,) and mu.shape == (4, 3)


def convolution_error(e1, e2):
    """Largest |eq. (12) - exact| over the angle, divided by the exact value at 0 angle."""
    z = np.array([0.0, 0.0, 1.0])
    ang = np.linspace(0.0, np.pi, 4001)
    ax = np.stack([np.sin(ang), 0 * ang, np.cos(ang)], -1)
    exact = sg.inner_product(z, e1, 1.0, ax, e2, 1.0)
    s, m = sg.convolution_sg(e1, 1.0, e2, 1.0)
    return np.max(np.abs(sg.evaluate(ax, z, s, m) - exact)) / exact[0]


@pytest.mark.parametrize("e1,e2,bound", [
    (1, 1, 0.18), (2, 2, 0.075), (10, 10, 0.0121), (100, 100, 0.00117), (1000, 1000, 1.17e-4)])
def test_convolution_sg_documented_error(e1, e2, bound):
    # The docstring's table; checked against the exact inner product (itself checked above).
    err = convolution_error(e1, e2)
    assert err <= bound
    assert err >= 0.9 * bound  # the table is a measurement, not a loose upper bound


@pytest.mark.parametrize("e1,e2", [(5, 5), (1, 100), (10, 1000), (3, 30), (1e4, 1e4), (50, 7)])
def test_convolution_sg_general_bound(e1, e2):
    assert convolution_error(e1, e2) <= 0.26 / (e1 + e2)


def test_expm1_over_x():
    x = np.array([-1e3, -1.0, -1e-10, 0.0, 1e-300, 1e-8, 1.0, 50.0])
    got = sg.expm1_over_x(x)
    assert np.all(np.isfinite(got))
    assert got[3] == 1.0
    assert got[2] == pytest.approx(1.0 - 5e-11, rel=1e-15)
    assert got[6] == pytest.approx(np.e - 1.0, rel=1e-15)


def test_normalized_amplitude_integrates_to_one():
    for eta in [0.0, 1e-6, 0.5, 3.0, 1e5]:
        assert sg.integral(eta, sg.normalized_amplitude(eta)) == pytest.approx(1.0, rel=1e-14)
