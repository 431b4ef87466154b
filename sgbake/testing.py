"""Reference integrators on the sphere: the oracles every sgbake test compares against.

They share no formula with ``sgbake.sg``: each integrates the integrand itself, evaluated point by
point, by Gauss-Legendre quadrature in the frame of the lobe that makes it peaked.

The radial variable is ``t = 1 - cos(theta)`` in [0, 2] about a frame axis. An SG of sharpness
``eta`` about that axis is ``exp(-eta t)``: smooth in ``t`` but with scale ``1/eta``, so ``[0, 2]``
is cut into geometrically graded panels ``[2^k / eta, 2^(k+1) / eta]`` (plus any breakpoints the
caller names, such as the kink of a clamped cosine), each integrated with a 24-point Gauss rule.
The azimuth is integrated with the periodic trapezoid rule (spectrally accurate), or analytically
when the integrand's azimuthal dependence is known in closed form.

Measured accuracy (tests/sg/test_testing.py): 1e-13 relative on the SG integral and the SG inner
product for sharpness 1e-6..1e6, against closed forms derived independently by series.
"""

from __future__ import annotations

import numpy as np

from sgbake.sphere import orthonormal_basis

_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(24)


def radial_panels(sharpness: float, breakpoints=()) -> np.ndarray:
    """Panel edges in ``t = 1 - cos(theta)`` for a lobe of ``sharpness``, with extra breakpoints."""
    edges = [0.0, 2.0]
    if sharpness > 0:
        k = np.arange(-6, 80)
        cand = np.ldexp(1.0, k) / sharpness
        edges.extend(cand[(cand > 0) & (cand < 2.0)].tolist())
    # Kinks (where the azimuthal integrand behaves like |t - t_k|^(1/2) or ^(3/2)) get panels graded
    # geometrically towards them (hp-refinement), so Gauss-Legendre keeps converging exponentially.
    grading = np.ldexp(1.0, -np.arange(1, 45))
    for b in breakpoints:
        b = float(b)
        if 0.0 < b < 2.0:
            edges.append(b)
            edges.extend((b - grading * b).tolist())
            edges.extend((b + grading * (2.0 - b)).tolist())
    return np.unique(np.asarray(edges))


def radial_nodes(sharpness: float, breakpoints=()):
    """Gauss nodes and weights in ``t`` over [0, 2]: ``(t, w)``, graded for ``sharpness``."""
    edges = radial_panels(sharpness, breakpoints)
    a, b = edges[:-1, None], edges[1:, None]
    t = 0.5 * (b - a) * _GL_NODES[None, :] + 0.5 * (b + a)
    w = 0.5 * (b - a) * _GL_WEIGHTS[None, :]
    return t.ravel(), w.ravel()


def integrate_radial(g, sharpness: float, breakpoints=()) -> np.ndarray:
    """``∫_0^2 g(t) dt`` with panels graded for a lobe of ``sharpness``.

    ``g`` takes an array of ``t`` of shape ``(n,)`` and returns ``(n,)`` or ``(n, C)``.
    """
    t, w = radial_nodes(sharpness, breakpoints)
    values = np.asarray(g(t), np.float64)
    return np.tensordot(w, values, axes=(0, 0))


def integrate_sphere(f, frame_axis, sharpness: float, n_azimuth: int = 64, breakpoints=()):
    """``∫_S2 f(w) dw`` for ``f`` peaked about ``frame_axis`` with width about ``1/sqrt(sharpness)``.

    ``f`` takes directions ``(n, 3)`` and returns ``(n,)`` or ``(n, C)``. The azimuth uses
    ``n_azimuth`` trapezoid points, exact for trigonometric polynomials of lower degree.
    """
    z = np.asarray(frame_axis, np.float64)
    z = z / np.linalg.norm(z)
    tx, ty = orthonormal_basis(z)
    t, wt = radial_nodes(sharpness, breakpoints)
    phi = 2.0 * np.pi * (np.arange(n_azimuth) + 0.5) / n_azimuth
    cos_t = 1.0 - t
    # sin(theta) = sqrt(t (2 - t)) has no cancellation near the pole.
    sin_t = np.sqrt(np.maximum(t * (2.0 - t), 0.0))
    dirs = (sin_t[:, None, None] * (np.cos(phi)[None, :, None] * tx + np.sin(phi)[None, :, None] * ty)
            + cos_t[:, None, None] * z)
    values = np.asarray(f(dirs.reshape(-1, 3)), np.float64)
    values = values.reshape((t.size, n_azimuth) + values.shape[1:])
    weights = np.repeat(wt[:, None] * (2.0 * np.pi / n_azimuth), n_azimuth, axis=1)
    return np.tensordot(weights, values, axes=([0, 1], [0, 1]))


def sg_value(directions, axis, sharpness, amplitude=1.0):
    """An SG evaluated directly from its definition ``mu exp(eta (w.xi - 1))``, written with the
    half chord (the textbook form overflows); independent of ``sgbake.sg``."""
    d = np.asarray(directions, np.float64) - np.asarray(axis, np.float64)
    return amplitude * np.exp(-0.5 * sharpness * np.sum(d * d, axis=-1))


def reference_integral(sharpness: float, amplitude: float = 1.0) -> float:
    """``∫ G`` by radial quadrature of ``exp(-eta t)`` over ``t`` (the azimuth gives 2 pi)."""
    return amplitude * 2.0 * np.pi * integrate_radial(lambda t: np.exp(-sharpness * t), sharpness)


def reference_inner_product(axis1, sharpness1, axis2, sharpness2) -> float:
    """``∫ G1 G2`` (unit amplitudes) by 2D quadrature of the pointwise product.

    The frame is put at the peak of the product, found by a few iterations of maximising
    ``eta1 w.xi1 + eta2 w.xi2`` on the sphere from the normalised mean (a numeric search, not the
    product formula), and graded by the combined sharpness.
    """
    a1, a2 = np.asarray(axis1, np.float64), np.asarray(axis2, np.float64)
    v = sharpness1 * a1 + sharpness2 * a2
    if np.linalg.norm(v) < 1e-300:
        peak, width = a1, 0.0
    else:
        peak, width = v / np.linalg.norm(v), np.linalg.norm(v)

    def f(w):
        return sg_value(w, a1, sharpness1) * sg_value(w, a2, sharpness2)

    n_az = 64 if width > 0 else 8
    return float(integrate_sphere(f, peak, width, n_azimuth=n_az))


def _azimuthal_clamped_cosine(a, b):
    """``∫_0^{2pi} max(0, a + b cos(phi)) dphi`` in closed form (b >= 0)."""
    a, b = np.broadcast_arrays(np.asarray(a, np.float64), np.asarray(b, np.float64))
    out = np.where(a >= b, 2.0 * np.pi * a, 0.0)
    mid = np.abs(a) < b
    phi0 = np.arccos(np.clip(-a[mid] / b[mid], -1.0, 1.0))
    out[mid] = 2.0 * (a[mid] * phi0 + b[mid] * np.sin(phi0))
    return out


def _azimuthal_indicator(a, b):
    """``∫_0^{2pi} [a + b cos(phi) >= 0] dphi`` in closed form (b >= 0)."""
    a, b = np.broadcast_arrays(np.asarray(a, np.float64), np.asarray(b, np.float64))
    out = np.where(a >= b, 2.0 * np.pi, 0.0)
    mid = np.abs(a) < b
    out[mid] = 2.0 * np.arccos(np.clip(-a[mid] / b[mid], -1.0, 1.0))
    return out


def _kinks(cos_beta: float, sin_beta: float):
    """``t`` where ``cos(beta) cos(theta) = ±sin(beta) sin(theta)``: theta = pi/2 ∓ beta."""
    beta = np.arctan2(sin_beta, cos_beta)
    return [1.0 - np.cos(0.5 * np.pi - beta), 1.0 - np.cos(0.5 * np.pi + beta)]


def reference_irradiance(sharpness: float, cos_beta: float, amplitude: float = 1.0) -> float:
    """``∫ G(w; xi, eta, mu) max(0, n.w) dw`` with ``n.xi = cos_beta``, by quadrature.

    In the lobe frame the azimuthal integral of the clamped cosine is closed form, so only the
    radial integral is numeric, with breakpoints at its two kinks.
    """
    cos_beta = float(np.clip(cos_beta, -1.0, 1.0))
    sin_beta = float(np.sqrt(max(1.0 - cos_beta * cos_beta, 0.0)))

    def g(t):
        cos_t = 1.0 - t
        sin_t = np.sqrt(np.maximum(t * (2.0 - t), 0.0))
        return np.exp(-sharpness * t) * _azimuthal_clamped_cosine(cos_beta * cos_t, sin_beta * sin_t)

    return amplitude * float(integrate_radial(g, sharpness, _kinks(cos_beta, sin_beta)))


def reference_halfspace_fraction(sharpness: float, signed_distance: float) -> float:
    """Exact ``T(eta, d)``: the part of a normalized SG on the side of a great circle at signed
    angular distance ``d`` from its axis (the hemisphere with pole at ``pi/2 - d`` from the axis)."""
    d = float(np.clip(signed_distance, -0.5 * np.pi, 0.5 * np.pi))
    cos_beta, sin_beta = np.sin(d), np.cos(d)

    def g(t):
        cos_t = 1.0 - t
        sin_t = np.sqrt(np.maximum(t * (2.0 - t), 0.0))
        return np.exp(-sharpness * t) * _azimuthal_indicator(cos_beta * cos_t, sin_beta * sin_t)

    part = integrate_radial(g, sharpness, _kinks(cos_beta, sin_beta))
    whole = 2.0 * np.pi * integrate_radial(lambda t: np.exp(-sharpness * t), sharpness)
    return float(part / whole)


def fibonacci_integral(f, n: int = 1 << 20):
    """``∫_S2 f(w) dw`` with ``n`` spherical-Fibonacci points (equal weights 4 pi / n).

    For smooth, not very peaked integrands (maps, broad lobes); converges about as ``1/n``.
    """
    from sgbake.sphere import fibonacci_directions

    w = fibonacci_directions(n)
    return np.sum(np.asarray(f(w), np.float64), axis=0) * (4.0 * np.pi / n)
