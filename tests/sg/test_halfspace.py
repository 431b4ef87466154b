"""``halfspace_fraction`` (the SSDF lookup) against the exact integral of a normalized SG over a
hemisphere (sgbake.testing.reference_halfspace_fraction). Required bound: 0.005 absolute."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from sgbake import sg
from sgbake import testing as T

BOUND = 0.0050  # measured largest error 0.00493 (docstring); the issue requires 0.005


def test_bound_over_grid():
    worst = 0.0
    for eta in np.geomspace(1e-6, 1e6, 37):
        for d in np.linspace(-np.pi / 2, np.pi / 2, 37):
            worst = max(worst, abs(sg.halfspace_fraction(eta, d) - T.reference_halfspace_fraction(eta, d)))
    assert worst <= BOUND


@settings(max_examples=150, deadline=None)
@given(e=st.floats(-6, 6).map(lambda x: 10 ** x), d=st.floats(-4.0, 4.0))
def test_bound_random(e, d):
    val = sg.halfspace_fraction(e, d)
    assert np.isfinite(val) and 0.0 <= val <= 1.0
    assert abs(val - T.reference_halfspace_fraction(e, d)) <= BOUND


def test_symmetry_and_limits():
    for eta in [1e-4, 1.0, 64.0, 1e5]:
        assert sg.halfspace_fraction(eta, 0.0) == pytest.approx(0.5, abs=1e-15)
        for d in [0.01, 0.3, 1.2]:
            assert sg.halfspace_fraction(eta, d) + sg.halfspace_fraction(eta, -d) == pytest.approx(1.0, abs=1e-14)
    # Sharp lobes: Phi(d sqrt(eta)); REFERENCES.md: eta = 64, d = 5 degrees -> 0.756 (exact 0.75609).
    assert T.reference_halfspace_fraction(64.0, np.radians(5.0)) == pytest.approx(0.75609, abs=1e-5)
    assert sg.halfspace_fraction(64.0, np.radians(5.0)) == pytest.approx(0.75609, abs=0.001)
    # A very broad lobe is uniform: any great circle cuts it in half, whatever d (to O(eta)).
    assert sg.halfspace_fraction(1e-6, np.pi / 2) == pytest.approx(0.5, abs=1e-6)
    assert T.reference_halfspace_fraction(1e-6, np.pi / 2) == pytest.approx(0.5, abs=1e-6)


def test_monotone_in_distance():
    d = np.linspace(-np.pi / 2, np.pi / 2, 401)
    for eta in [0.01, 1.0, 10.0, 1000.0]:
        assert np.all(np.diff(sg.halfspace_fraction(eta, d)) >= -1e-15)
