"""The oracles themselves, against closed forms derived independently (series, not sgbake.sg)."""

import math

import numpy as np
import pytest

from sgbake import testing as T


def integral_series(eta):
    # ∫ exp(eta (cos - 1)) = 2 pi ∫_0^2 e^{-eta t} dt = 2 pi (1 - e^{-2 eta}) / eta; by series for
    # small eta so that nothing here shares code with sgbake.sg.
    if eta < 1e-3:
        return 2 * math.pi * sum((-2 * eta) ** k / math.factorial(k + 1) for k in range(12)) * 2
    return 2 * math.pi * (1 - math.exp(-2 * eta)) / eta


@pytest.mark.parametrize("eta", [1e-6, 1e-3, 0.1, 1.0, 42.0, 1e4, 1e6])
def test_reference_integral(eta):
    assert T.reference_integral(eta) == pytest.approx(integral_series(eta), rel=1e-13)


def test_reference_inner_product_coincident_is_integral_of_sum():
    z = np.array([0.0, 0.0, 1.0])
    for e1, e2 in [(1e-6, 3.0), (5.0, 5.0), (1e5, 2e5)]:
        assert T.reference_inner_product(z, e1, z, e2) == pytest.approx(integral_series(e1 + e2), rel=1e-12)


def test_reference_irradiance_limits():
    # eta -> 0: ∫ max(0, n.w) = pi. Axis at the normal with eta large: ≈ 2 pi / eta (1 - 1/eta).
    assert T.reference_irradiance(1e-9, 0.3) == pytest.approx(math.pi, rel=1e-8)
    eta = 1e3
    exact = 2 * math.pi * (1 / eta - (1 - math.exp(-eta)) / eta ** 2)
    assert T.reference_irradiance(eta, 1.0) == pytest.approx(exact, rel=1e-12)
    assert T.reference_irradiance(1e3, -1.0) == pytest.approx(0.0, abs=1e-300)


def test_reference_halfspace_fraction_limits():
    assert T.reference_halfspace_fraction(10.0, 0.0) == pytest.approx(0.5, abs=1e-14)
    # Whole hemisphere about the axis: (1 - e^{-eta}) / (1 - e^{-2 eta}) = 1 / (1 + e^{-eta}).
    for eta in [0.1, 2.0, 30.0]:
        assert T.reference_halfspace_fraction(eta, np.pi / 2) == pytest.approx(1 / (1 + math.exp(-eta)), rel=1e-12)
