"""The occluder oracle (sgbake.occluders.reference) against closed forms and an independent
direction-by-direction Monte Carlo test (ray-sphere intersection, no cap geometry)."""

import numpy as np
import pytest

from sgbake import testing as T
from sgbake.occluders import reference as R


@pytest.mark.parametrize("eta", [1e-3, 0.5, 10.0, 1e4, 1e6])
@pytest.mark.parametrize("ratio", [1e-6, 1e-3, 0.3, 0.9, 0.999999])
def test_cap_on_the_axis_closed_form(eta, ratio):
    # A cap of half-angle a centred on the axis: (1 - exp(-eta (1 - cos a))) / (1 - exp(-2 eta)).
    a = np.arcsin(ratio)
    exact = np.expm1(-eta * 2 * np.sin(a / 2) ** 2) / np.expm1(-2 * eta)
    got = R.reference_blocked_fraction([0, 0, 0], [0, 0, 1], eta, [[0, 0, 2.0, 2.0 * ratio]])
    assert got == pytest.approx(exact, rel=1e-11, abs=1e-300)


@pytest.mark.parametrize("eta", [0.5, 10.0, 1e3])
@pytest.mark.parametrize("angle", [0.0, 0.1, 1.0, 1.5707963, 2.0, 3.1])
def test_touching_sphere_is_a_hemisphere(eta, angle):
    axis = [np.sin(angle), 0.0, np.cos(angle)]
    blocked = R.reference_blocked_fraction([0, 0, 0], axis, eta, [[0, 0, 1.0, 1.0]])
    assert 1.0 - blocked == pytest.approx(T.reference_halfspace_fraction(eta, angle - np.pi / 2), abs=1e-9)


def test_inside_and_empty():
    assert R.reference_blocked_fraction([0, 0, 0], [0, 0, 1], 3.0, [[0.1, 0, 0, 0.5]]) == 1.0
    assert R.reference_blocked_fraction([0, 0, 0], [0, 0, 1], 3.0, np.zeros((0, 4))) == 0.0
    assert R.reference_blocked_fraction([0, 0, 0], [0, 0, 1], 3.0, [[0, 0, 2, 0.0]]) == 0.0


def test_disjoint_caps_add():
    s = np.array([[0, 0, 3.0, 0.5], [3.0, 0, 0, 0.7], [0, -2.0, -2.0, 0.4]])
    one = [R.reference_blocked_fraction([0, 0, 0], [0.3, 0.1, 0.9], 2.0, s[k:k + 1]) for k in range(3)]
    assert R.reference_blocked_fraction([0, 0, 0], [0.3, 0.1, 0.9], 2.0, s) == pytest.approx(sum(one), abs=1e-12)


@pytest.mark.parametrize("m,eta,seed", [(2, 1.0, 0), (6, 10.0, 1), (16, 100.0, 2), (40, 30.0, 3)])
def test_against_monte_carlo(m, eta, seed):
    rng = np.random.default_rng(seed)
    s = np.c_[rng.normal(size=(m, 3)) * 0.6 + [0, 0, 2.0], rng.uniform(0.1, 0.5, m)]
    exact = R.reference_blocked_fraction([0, 0, 0], [0, 0, 1], eta, s)
    mc, se = R.monte_carlo_blocked_fraction([0, 0, 0], [0, 0, 1], eta, s, n=1 << 20, seed=seed)
    assert abs(exact - mc) <= 4 * se + 1e-6


def test_horizon_cull():
    below = [[0, -3.0, 0.5, 1.0]]  # wholly below the plane y = 0
    assert R.reference_blocked_fraction([0, 0, 0], [0, -1, 0.1], 2.0, below, normal=[0, 1, 0]) == 0.0
    assert R.reference_blocked_fraction([0, 0, 0], [0, -1, 0.1], 2.0, below) > 0.1
