"""Spherical Gaussian algebra, float64, broadcasting over leading dimensions.

An SG is ``G(w; xi, eta, mu) = mu * exp(eta * (dot(w, xi) - 1))`` (Iwasaki 2013, eq. (1)) with a
unit ``axis`` xi of shape ``(..., 3)``, a ``sharpness`` eta > 0 of shape ``(...)`` and an
``amplitude`` mu of shape ``(...)`` or ``(..., C)`` (RGB: C = 3). The amplitude rule: an amplitude
with one more dimension than its sharpness carries colour channels in its last axis.

Every function here is the Python twin of a GLSL function of the same name in camelCase
(``inner_product`` ↔ ``sgInnerProduct``, in ``runtime_glsl/sgbake/sg.glsl``), and uses the
numerically stable forms of docs/method.md ("Stable forms"):

* ``exp(eta*(cos - 1))`` is evaluated as ``exp(-0.5 * eta * |w - xi|^2)``, which neither overflows
  nor cancels near the axis (Tokuyoshi 2025, "A numerically stable implementation of the vMF
  distribution on S2");
* ``r - eta1 - eta2 = -eta1 eta2 |xi1 - xi2|^2 / (r + eta1 + eta2)`` (Tokuyoshi, VSGL);
* ``(1 - exp(-2 eta)) / eta`` is written ``2 * expm1_over_x(-2 eta)``, finite at eta -> 0.

Exact forms (``evaluate``, ``product``, ``integral``, ``inner_product``) agree with quadrature
(``sgbake.testing``) within 1e-9 relative over sharpness 1e-6..1e6; the approximations state their
measured bound in their docstring and are checked in ``tests/sg``.
"""

from __future__ import annotations

import numpy as np
from scipy.special import erf, erfc

FOUR_PI = 4.0 * np.pi
TWO_PI = 2.0 * np.pi


# --------------------------------------------------------------------------------------------
# small helpers
# --------------------------------------------------------------------------------------------

def _f64(x):
    return np.asarray(x, dtype=np.float64)


def _scale(factor, amplitude, lobe_ndim: int):
    """Multiply a per-lobe factor by an amplitude that may carry a trailing colour axis.

    ``lobe_ndim`` is the number of dimensions of the sharpness argument; an amplitude with one
    dimension more has channels (the module's amplitude rule).
    """
    amplitude = _f64(amplitude)
    if amplitude.ndim == lobe_ndim + 1:
        return np.asarray(factor)[..., None] * amplitude
    return factor * amplitude


def _is_colour(amplitude, sharpness) -> bool:
    return np.ndim(amplitude) == np.ndim(sharpness) + 1


def _norm(v):
    return np.sqrt(np.sum(v * v, axis=-1))


def expm1_over_x(x):
    """``(exp(x) - 1) / x``, equal to 1 at x = 0, accurate to a few ulp everywhere.

    numpy's ``expm1`` is accurate for small ``|x|``; only x = 0 itself needs the limit.
    """
    x = _f64(x)
    safe = np.where(x == 0.0, 1.0, x)
    return np.where(x == 0.0, 1.0, np.expm1(safe) / safe)


def _chord2(a, b):
    """Squared chord ``|a - b|^2`` of unit vectors: ``2 (1 - a.b)`` without the cancellation."""
    d = a - b
    return np.sum(d * d, axis=-1)


# --------------------------------------------------------------------------------------------
# exact identities
# --------------------------------------------------------------------------------------------

def evaluate(directions, axis, sharpness, amplitude):
    """Value of an SG in ``directions`` (Iwasaki 2013, eq. (1)).

    Parameters
    ----------
    directions : ndarray of shape (..., 3)
        Unit directions.
    axis : ndarray of shape (..., 3)
        Unit lobe axes; broadcast against ``directions``.
    sharpness : ndarray of shape (...)
    amplitude : ndarray of shape (...) or (..., C)

    Returns
    -------
    ndarray of shape (...) or (..., C), float64

    Notes
    -----
    ``eta (w.xi - 1) = -eta |w - xi|^2 / 2`` for unit vectors; the right side has no cancellation
    near the axis and never overflows (the exponent is <= 0). Exact up to rounding.
    """
    directions, axis, sharpness = _f64(directions), _f64(axis), _f64(sharpness)
    factor = np.exp(-0.5 * sharpness * _chord2(directions, axis))
    return _scale(factor, amplitude, sharpness.ndim)


def product(axis1, sharpness1, amplitude1, axis2, sharpness2, amplitude2):
    """Product of two SGs, itself an SG (Iwasaki 2013, eq. (2)-(5), eq. (5) corrected).

    Returns
    -------
    axis : ndarray of shape (..., 3)
    sharpness : ndarray of shape (...)
    amplitude : ndarray of shape (...) or (..., C)

    Notes
    -----
    ``r = |eta1 xi1 + eta2 xi2|``, ``xi = (eta1 xi1 + eta2 xi2) / r``, ``eta = r`` and
    ``mu = mu1 mu2 exp(r - eta1 - eta2)`` with the exponent written
    ``-eta1 eta2 |xi1 - xi2|^2 / (r + eta1 + eta2)`` (no cancellation; Tokuyoshi, VSGL).
    Antipodal lobes of equal sharpness give r = 0: the product is the constant
    ``mu1 mu2 exp(-2 eta)``, returned as sharpness 0 with ``axis1`` as its (arbitrary) axis.
    Exact up to rounding.
    """
    axis1, axis2 = _f64(axis1), _f64(axis2)
    s1, s2 = _f64(sharpness1), _f64(sharpness2)
    v = s1[..., None] * axis1 + s2[..., None] * axis2
    r = _norm(v)
    safe_r = np.where(r > 0.0, r, 1.0)
    axis = np.where((r > 0.0)[..., None], v / safe_r[..., None], axis1 + 0.0 * v)
    exponent = -s1 * s2 * _chord2(axis1, axis2) / np.maximum(r + s1 + s2, np.finfo(float).tiny)
    amp = _mul_amplitudes(np.exp(exponent), amplitude1, s1, amplitude2, s2)
    return axis, r, amp


def integral(sharpness, amplitude):
    """Integral of an SG over the sphere (Iwasaki 2013, eq. (7), with the amplitude).

    ``mu 2 pi (1 - exp(-2 eta)) / eta = 4 pi mu expm1_over_x(-2 eta)``: exact for every
    eta >= 0 (4 pi mu at eta = 0). The shortcut ``2 pi mu / eta`` is not used: it exceeds 4 pi mu
    below eta = 0.5.
    """
    sharpness = _f64(sharpness)
    return _scale(FOUR_PI * expm1_over_x(-2.0 * sharpness), amplitude, sharpness.ndim)


def inner_product(axis1, sharpness1, amplitude1, axis2, sharpness2, amplitude2):
    """Integral of the product of two SGs over the sphere (Iwasaki 2013, eq. (8)-(9)).

    Notes
    -----
    ``4 pi mu1 mu2 exp(r - eta1 - eta2) expm1_over_x(-2 r)``: the same value as eq. (8)'s
    ``4 pi mu1 mu2 sinh(r) / (exp(eta1 + eta2) r)``, finite for antipodal lobes of equal sharpness
    (r = 0, where eq. (8) is 0/0) and for ``eta1 + eta2 > 700`` (where it overflows in float64; in
    float32 already past 88). Exact up to rounding.
    """
    axis1, axis2 = _f64(axis1), _f64(axis2)
    s1, s2 = _f64(sharpness1), _f64(sharpness2)
    r = _norm(s1[..., None] * axis1 + s2[..., None] * axis2)
    exponent = -s1 * s2 * _chord2(axis1, axis2) / np.maximum(r + s1 + s2, np.finfo(float).tiny)
    factor = FOUR_PI * np.exp(exponent) * expm1_over_x(-2.0 * r)
    return _mul_amplitudes(factor, amplitude1, s1, amplitude2, s2)


def _mul_amplitudes(factor, amplitude1, s1, amplitude2, s2):
    """``factor * mu1 * mu2`` where either amplitude may carry colour channels."""
    a1, a2 = _f64(amplitude1), _f64(amplitude2)
    c1, c2 = _is_colour(a1, s1), _is_colour(a2, s2)
    factor = np.asarray(factor)
    if c1 or c2:
        f = factor[..., None]
        a1 = a1 if c1 else a1[..., None]
        a2 = a2 if c2 else a2[..., None]
        return f * a1 * a2
    return factor * a1 * a2


def convolution_sg(sharpness1, amplitude1, sharpness2, amplitude2):
    """SG (in the angle between the two axes) that approximates the inner product (eq. (12)).

    ``inner_product(xi1, eta1, mu1, xi2, eta2, mu2) ≈ G(xi1; xi2, eta, mu)`` with
    ``eta = eta1 eta2 / (eta1 + eta2)`` and ``mu = 2 pi mu1 mu2 / (eta1 + eta2)`` (Iwasaki et al.
    2012, bi-scale editing; read as in docs/method.md).

    Returns
    -------
    sharpness, amplitude : ndarray

    Notes
    -----
    It drops ``exp(-r - eta1 - eta2)`` and linearises ``sqrt(1 + x)``, so it is only good for sharp
    lobes. Measured error, the largest absolute difference over all angles divided by the exact
    value at coincident axes (``tests/sg/test_sg_exact.py``, table in ``docs/numerics.md``):
    18 % at (1, 1), 7.4 % at (2, 2), 1.2 % at (10, 10), 0.12 % at (100, 100), 0.012 % at
    (1000, 1000); below ``0.26 / (eta1 + eta2)`` whenever ``eta1 + eta2 >= 10``. Below
    ``eta1 + eta2 ≈ 2`` it is off by more than the value itself: do not use it there.
    """
    s1, s2 = _f64(sharpness1), _f64(sharpness2)
    total = np.maximum(s1 + s2, np.finfo(float).tiny)
    sharpness = s1 * s2 / total
    return sharpness, _mul_amplitudes(TWO_PI / total, amplitude1, s1, amplitude2, s2)


# --------------------------------------------------------------------------------------------
# clamped cosine and irradiance
# --------------------------------------------------------------------------------------------

#: The L2-optimal single SG for ``max(0, n.w)``: sharpness 2.133, amplitude 1.170
#: (Wang et al. 2009, "All-frequency rendering of dynamic, spatially-varying reflectance",
#: section 4). Measured relative L2 error over the sphere: 17.7 % (tests/sg/test_irradiance.py).
#: The one definition in Python (GLSL: ``SGBAKE_COSINE_SHARPNESS`` / ``_AMPLITUDE`` of sg.glsl).
COSINE_SHARPNESS = 2.133
COSINE_AMPLITUDE = 1.170


def cosine_lobe():
    """The single-SG clamped cosine of Wang et al. 2009: ``(sharpness, amplitude)``.

    Its axis is the surface normal. Relative L2 error against ``max(0, n.w)``: 17.7 %.
    """
    return COSINE_SHARPNESS, COSINE_AMPLITUDE


def irradiance_inner_product(axis, sharpness, amplitude, normal):
    """Irradiance ``∫ G(w) max(0, n.w) dw`` as the inner product with the cosine SG (seed eq. 16).

    This is what Iwasaki 2013 does. Measured over single SG lights of sharpness 0.5..2048, largest
    error 0.17 of the SG's energy ``∫ G``; at normal incidence with a sharp light it is 16 % high,
    and it leaks light from below the horizon (tests/sg/test_irradiance.py).
    """
    eta_c, mu_c = cosine_lobe()
    s = _f64(sharpness)
    return inner_product(axis, s, amplitude, normal, np.full(s.shape, eta_c), np.full(s.shape, mu_c))


def irradiance_hill(axis, sharpness, amplitude, normal):
    """Hill's fitted SG irradiance (as used in BakingLab, MJP 2016 "SG Series part 3").

    ``scale = 1 + 2 e^{-2 eta} - 1/eta``, ``bias = (e^{-eta} - e^{-2 eta})/eta - e^{-2 eta}``,
    ``x = sqrt(1 - scale)``, ``x0 = 0.36 (n.xi)``, ``x1 = x / (4 * 0.36)``, then a smooth blend
    near the horizon, times BakingLab's approximate integral ``2 pi mu / eta``. Measured largest
    error 0.037 of the SG's energy for eta >= 1 (at eta = 1.3, light at the normal;
    the published figure is 0.020), 0.016 for eta >= 8. Below eta ≈ 0.7 the
    published fit turns negative; it is clamped at 0 here, and it should not be used there (0.34
    at eta = 0.5; ``irradiance_tokuyoshi`` is valid everywhere).
    """
    axis, normal, s = _f64(axis), _f64(normal), _f64(sharpness)
    s_safe = np.maximum(s, 1e-12)
    mu_dot_n = np.sum(axis * normal, axis=-1)
    e1 = np.exp(-s_safe)
    e2 = np.exp(-2.0 * s_safe)
    scale = 1.0 + 2.0 * e2 - 1.0 / s_safe
    bias = (e1 - e2) / s_safe - e2
    x = np.sqrt(np.maximum(1.0 - scale, 0.0))
    c0 = 0.36
    c1 = 1.0 / (4.0 * c0)
    x0 = c0 * mu_dot_n
    x1 = c1 * x
    n_ = x0 + x1
    safe_x = np.where(x > 0, x, 1.0)
    y = np.where(np.abs(x0) <= x1, n_ * n_ / safe_x, np.clip(mu_dot_n, 0.0, 1.0))
    # BakingLab multiplies by its approximate integral 2 pi / eta; the fit was made for that.
    result = np.maximum(scale * y + bias, 0.0) * (2.0 * np.pi / s_safe)
    return _scale(result, amplitude, s.ndim)


def _upper_lower_hemisphere(s):
    """Cosine-weighted hemispherical integrals of ``exp(s (cos - 1))`` about the pole, / 2 pi.

    ``upper = ∫_0^1 c e^{s(c-1)} dc = (1 - expm1_over_x(-s)) / s`` (axis at the pole) and
    ``lower = ∫_0^1 c e^{s(-c-1)} dc = e^{-s} (expm1_over_x(-s) - e^{-s}) / s`` (axis opposite).
    Both cancel for small ``s``: below 0.5 they are summed as Taylor series,
    ``upper = Σ_{n>=1} (-s)^{n-1} / (n+1)!``, ``lower = e^{-s} Σ_{n>=1} n (-s)^{n-1} / (n+1)!``
    (20 terms: truncation below 1e-22).
    """
    s = _f64(s)
    small = s <= 0.5
    s_big = np.where(small, 1.0, s)
    e = np.exp(-s_big)
    em = expm1_over_x(-s_big)
    upper_big = (1.0 - em) / s_big
    lower_big = e * (em - e) / s_big
    s_small = np.where(small, s, 0.0)
    upper_small = np.zeros_like(s_small)
    lower_small = np.zeros_like(s_small)
    fact = 1.0  # (n + 1)!
    power = np.ones_like(s_small)  # (-s)^(n-1)
    for n in range(1, 21):
        fact *= n + 1
        upper_small = upper_small + power / fact
        lower_small = lower_small + n * power / fact
        power = power * (-s_small)
    lower_small = lower_small * np.exp(-s_small)
    return np.where(small, upper_small, upper_big), np.where(small, lower_small, lower_big)


def irradiance_tokuyoshi(axis, sharpness, amplitude, normal):
    """SG times clamped cosine, Tokuyoshi et al. 2024 ("Hierarchical light sampling with accurate
    spherical Gaussian lighting", erf-based fit of the hemispherical cosine integral).

    ``t = eta sqrt(0.5 ((eta + 2.73608316) eta + 17.0212978) /
    (((eta + 4.01008267) eta + 15.2191563) eta + 76.0878963))``,
    ``lerp = 0.5 (c erfc(-t c) + erfc(t)) - 0.5/sqrt(pi) e^{-t^2 c^2} expm1(t^2 (c^2 - 1)) / t``
    with ``c = n.xi``, result ``2 pi mu mix(lower, upper, lerp)``.

    Measured largest error over single SG lights (sharpness 1e-6..1e6, every angle): 0.0013 of
    the SG's energy ``∫ G``, reached near eta = 8 (the paper quotes 0.001); below 5e-5 for
    eta < 1 and below 1e-5 for eta > 300 (tests/sg/test_irradiance.py).
    """
    axis, normal, s = _f64(axis), _f64(normal), _f64(sharpness)
    c = np.clip(np.sum(axis * normal, axis=-1), -1.0, 1.0)
    upper, lower = _upper_lower_hemisphere(s)
    t = s * np.sqrt(0.5 * ((s + 2.73608316) * s + 17.0212978)
                    / (((s + 4.01008267) * s + 15.2191563) * s + 76.0878963))
    t_safe = np.maximum(t, 1e-300)
    tail = np.exp(-t_safe * t_safe * c * c) * np.expm1(t_safe * t_safe * (c * c - 1.0)) / t_safe
    # t -> 0: tail -> t (c^2 - 1) -> 0 and lerp -> 0.5 (c + 1), the exact cosine-weighted limit.
    tail = np.where(t > 1e-150, tail, 0.0)
    lerp = 0.5 * (c * erfc(-t * c) + erfc(t)) - (0.5 / np.sqrt(np.pi)) * tail
    lerp = np.clip(lerp, 0.0, 1.0)
    result = TWO_PI * (lower + (upper - lower) * lerp)
    return _scale(result, amplitude, s.ndim)


# --------------------------------------------------------------------------------------------
# visibility: the SSDF lookup
# --------------------------------------------------------------------------------------------

def halfspace_fraction(sharpness, signed_distance):
    """Visible fraction ``T(eta, d)`` of a normalized SG cut by a great circle at distance ``d``.

    The SSDF lookup (Wang et al. 2009; docs/method.md, "Visibility"): the boundary near the lobe is taken as a great circle at signed
    angular distance ``d`` (radians, positive when the axis is visible), i.e. the visible region is
    the hemisphere whose pole makes the angle ``pi/2 - d`` with the axis. ``d`` is clamped to
    ``[-pi/2, pi/2]``.

    Notes
    -----
    Tokuyoshi 2022 (erf form of the normalized hemispherical SG integral):
    ``steepness = eta sqrt((0.5 eta + 0.65173288269) / ((eta + 1.34182800331) eta + 7.22166877990))``,
    ``lerp = clamp(0.5 + 0.5 erf(steepness sin d) / erf(steepness), 0, 1)`` and, dividing the
    hemispherical integral by the whole one, ``T = mix(e^{-eta}, 1, lerp) / (1 + e^{-eta})``.
    T(eta, 0) = 0.5 exactly, T is odd about 0.5 in d, and for large eta it tends to
    ``Phi(d sqrt(eta))``. Measured largest absolute error against quadrature over sharpness
    1e-6..1e6 and every d: 0.0050 (0.00493 on a dense grid, near eta = 7.7 and d = 41 degrees;
    the issue's requirement is 0.005, so this is at its limit); below 0.001 for eta > 50
    (tests/sg/test_halfspace.py).
    """
    s = _f64(sharpness)
    d = np.clip(_f64(signed_distance), -0.5 * np.pi, 0.5 * np.pi)
    steep = s * np.sqrt((0.5 * s + 0.65173288269) / ((s + 1.34182800331) * s + 7.22166877990))
    # erf(steep) -> steep * 2/sqrt(pi) for steep -> 0; the ratio then tends to sin d.
    denom = erf(steep)
    ratio = np.where(steep > 1e-8, erf(steep * np.sin(d)) / np.where(denom > 0, denom, 1.0), np.sin(d))
    lerp = np.clip(0.5 + 0.5 * ratio, 0.0, 1.0)
    e = np.exp(-s)
    return (e + (1.0 - e) * lerp) / (1.0 + e)


def normalized_amplitude(sharpness):
    """Amplitude that makes an SG integrate to 1: ``1 / (4 pi expm1_over_x(-2 eta))``.

    Equals ``eta / (2 pi (1 - e^{-2 eta}))`` (the von Mises-Fisher density) and ``1/(4 pi)`` at 0.
    """
    return 1.0 / (FOUR_PI * expm1_over_x(-2.0 * _f64(sharpness)))
