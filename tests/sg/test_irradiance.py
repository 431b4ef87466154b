"""Clamped cosine and the irradiance family against quadrature of ``∫ G max(0, n.w)``.

Errors are absolute, as a fraction of the SG's energy ``∫ G`` (the measure of REFERENCES.md),
over single SG lights of sharpness 1e-6..1e6 and the whole range of ``n.xi``.
"""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from sgbake import sg
from sgbake import testing as T
from sgbake.sphere import fibonacci_directions

Z = np.array([0.0, 0.0, 1.0])


def axis_at(c):
    return np.array([np.sqrt(max(1 - c * c, 0.0)), 0.0, c])


def worst_error(fn, etas, cosines=np.linspace(-1, 1, 41)):
    worst = 0.0
    for eta in etas:
        energy = sg.integral(eta, 1.0)
        for c in cosines:
            err = abs(fn(axis_at(c), eta, 1.0, Z) - T.reference_irradiance(eta, c)) / energy
            worst = max(worst, err)
    return worst


def test_cosine_lobe_l2_error():
    # Relative L2 error of the single cosine SG against max(0, n.w): 17.7 % (DESIGN.md).
    eta, mu = sg.cosine_lobe()
    w = fibonacci_directions(200_000)
    cosine = np.maximum(w[:, 2], 0.0)
    approx = sg.evaluate(w, Z, eta, mu)
    rel = np.sqrt(np.sum((approx - cosine) ** 2) / np.sum(cosine ** 2))
    assert rel == pytest.approx(0.177, abs=0.002)


def test_tokuyoshi_bound():
    etas = np.geomspace(1e-6, 1e6, 37)
    assert worst_error(sg.irradiance_tokuyoshi, etas) <= 0.0013


def test_tokuyoshi_tight_at_small_and_large_sharpness():
    assert worst_error(sg.irradiance_tokuyoshi, np.geomspace(1e-6, 0.9, 9)) <= 5e-5
    assert worst_error(sg.irradiance_tokuyoshi, np.geomspace(300, 1e6, 9)) <= 1e-5


def test_hill_bound():
    etas = np.concatenate([np.linspace(1.0, 2.0, 11), np.geomspace(2.0, 1e5, 15)])
    assert worst_error(sg.irradiance_hill, etas) <= 0.037  # worst: eta = 1.3 at normal incidence
    assert worst_error(sg.irradiance_hill, np.geomspace(8.0, 1e5, 15)) <= 0.016


def test_inner_product_irradiance_is_the_worst():
    err = worst_error(sg.irradiance_inner_product, np.geomspace(0.5, 2048, 13))
    assert 0.15 <= err <= 0.17
    # It leaks light from below the horizon: a sharp light straight below still gives irradiance.
    assert sg.irradiance_inner_product(-Z, 100.0, 1.0, Z) > 0
    # And it is 16 % high at normal incidence for a sharp light (DESIGN.md).
    ratio = sg.irradiance_inner_product(Z, 1e4, 1.0, Z) / T.reference_irradiance(1e4, 1.0)
    assert ratio == pytest.approx(1.16, abs=0.01)


@settings(max_examples=200, deadline=None)
@given(e=st.floats(-6, 6).map(lambda x: 10 ** x), c=st.floats(-1, 1),
       amp=st.floats(0, 1e30))
def test_irradiance_family_finite_non_negative(e, c, amp):
    for fn in (sg.irradiance_tokuyoshi, sg.irradiance_hill, sg.irradiance_inner_product):
        val = fn(axis_at(c), e, amp, Z)
        assert np.isfinite(val) and val >= 0.0


def test_irradiance_colour_shape():
    axes = np.stack([axis_at(c) for c in (0.3, -0.2)])
    out = sg.irradiance_tokuyoshi(axes, np.array([2.0, 30.0]), np.ones((2, 3)), Z)
    assert out.shape == (2, 3)
