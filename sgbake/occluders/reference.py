"""Reference visibility of an SG lobe against a set of spheres: the oracle of the occluder tests.

It shares no formula with :mod:`sgbake.occluders.visibility`. In the lobe's frame (pole at the
axis, ``t = 1 - cos(theta)`` in [0, 2]) every sphere blocks a cap, and the cap meets the circle of
radius ``theta`` in one arc, known in closed form. The blocked part of each circle is the exact
length of the union of those arcs (intervals sorted and merged); only the radial integral of
``exp(-eta t)`` times that length is numeric: Gauss-Legendre on panels graded geometrically in
``1/eta`` (as :mod:`sgbake.testing`), with breakpoints where the union's length is not smooth:
the circles tangent to each cap (square-root behaviour, so the panels are also graded towards
them) and the circles through the points where two cap boundaries cross (kinks).

Measured accuracy (tests/occluders/test_reference.py): 1e-11 (relative) against the closed form of a cap
centred on the axis, 1e-9 against ``sgbake.testing.reference_halfspace_fraction`` for a touching
sphere (a hemisphere), and within the Monte Carlo error (4 sigma, about 1e-3) of an independent
direction-by-direction test on random clusters.
"""

from __future__ import annotations

import numpy as np

from sgbake.sphere import orthonormal_basis

_NODES, _WEIGHTS = np.polynomial.legendre.leggauss(16)
#: Panels graded towards a tangent circle down to 2^-24 of the gap (square-root singularity).
_GRADING = np.ldexp(1.0, -np.arange(1, 25))


def caps(point, spheres):
    """Caps blocked by ``spheres`` (M, 4) seen from ``point`` (3,).

    Returns ``(directions (M, 3), half_angles (M,), inside)``: unit directions to the centres,
    the half-angles ``asin(r / |c - x|)`` (``pi/2`` when the point touches the sphere), and whether
    the point is strictly inside any sphere. Spheres of radius 0 block nothing.
    """
    s = np.asarray(spheres, np.float64).reshape(-1, 4)
    v = s[:, :3] - np.asarray(point, np.float64)
    dist = np.linalg.norm(v, axis=1)
    r = np.maximum(s[:, 3], 0.0)
    inside = bool(np.any(dist < r))
    keep = (r > 0) & (dist >= r)
    u = v[keep] / dist[keep, None]
    alpha = np.arcsin(np.clip(r[keep] / dist[keep], 0.0, 1.0))
    return u, alpha, inside


def _crossing_t(u, alpha, axis):
    """``t`` of the points where two cap boundaries cross (breakpoints of the union's length)."""
    m = len(alpha)
    if m < 2:
        return np.zeros(0)
    i, j = np.triu_indices(m, 1)
    g = np.clip(np.sum(u[i] * u[j], axis=1), -1.0, 1.0)
    ca, cb = np.cos(alpha[i]), np.cos(alpha[j])
    den = np.maximum(1.0 - g * g, 1e-300)
    a = (ca - g * cb) / den
    b = (cb - g * ca) / den
    c2 = (1.0 - a * a - b * b - 2.0 * a * b * g) / den
    ok = (c2 >= 0) & (1.0 - g * g > 1e-14)
    cross = np.cross(u[i], u[j])
    base = a[:, None] * u[i] + b[:, None] * u[j]
    c = np.sqrt(np.maximum(c2, 0.0))[:, None]
    out = []
    for sgn in (1.0, -1.0):
        w = base + sgn * c * cross
        out.append(1.0 - np.clip(w @ axis, -1.0, 1.0))
    return np.concatenate(out)[np.concatenate([ok, ok])]


def _panels(sharpness, tangents, kinks):
    edges = [0.0, 2.0]
    k = np.ldexp(1.0, np.arange(-8, 80)) / max(sharpness, 1e-300)
    edges.extend(k[k < 2.0].tolist())
    for b in tangents:
        if 0.0 < b < 2.0:
            edges.append(b)
            edges.extend((b - _GRADING * b).tolist())
            edges.extend((b + _GRADING * (2.0 - b)).tolist())
    edges.extend(kk for kk in kinks if 0.0 < kk < 2.0)
    return np.unique(np.asarray(edges))


def _union_length(lo, hi):
    """Length of the union of arcs ``[lo, hi]`` on the circle (rows of (T, M); ``hi - lo`` in
    [0, 2 pi]); each arc is cut at 2 pi into at most two intervals of [0, 2 pi]."""
    two_pi = 2.0 * np.pi
    length = hi - lo
    start = np.mod(lo, two_pi)
    end = start + length
    first_end = np.minimum(end, two_pi)
    second_end = np.maximum(end - two_pi, 0.0)
    starts = np.concatenate([start, np.zeros_like(start)], axis=1)
    ends = np.concatenate([first_end, second_end], axis=1)
    order = np.argsort(starts, axis=1)
    starts = np.take_along_axis(starts, order, axis=1)
    ends = np.take_along_axis(ends, order, axis=1)
    reach = np.maximum.accumulate(ends, axis=1)
    before = np.concatenate([np.zeros((len(starts), 1)), reach[:, :-1]], axis=1)
    return np.sum(np.maximum(ends - np.maximum(starts, before), 0.0), axis=1)


def reference_blocked_fraction(point, axis, sharpness, spheres, normal=None):
    """Fraction of the unit SG ``exp(eta (w.axis - 1))``'s integral that the spheres block.

    ``normal``: when given, spheres entirely below the plane through ``point`` with that normal
    (``n.(c - x) <= -r``) are left out, as :func:`sgbake.occluders.visibility.lobe_visibility`
    does. The horizon itself is never included. Returns a float64 in [0, 1].
    """
    s = np.asarray(spheres, np.float64).reshape(-1, 4)
    x = np.asarray(point, np.float64)
    if normal is not None and len(s):
        n = np.asarray(normal, np.float64)
        s = s[(s[:, :3] - x) @ n > -s[:, 3]]
    u, alpha, inside = caps(x, s)
    if inside:
        return 1.0
    if len(alpha) == 0:
        return 0.0
    z = np.asarray(axis, np.float64)
    z = z / np.linalg.norm(z)
    tx, ty = orthonormal_basis(z)
    cos_b = np.clip(u @ z, -1.0, 1.0)
    beta = np.arctan2(np.linalg.norm(np.cross(u, z), axis=1), cos_b)
    phi_c = np.arctan2(u @ ty, u @ tx)
    tangents = 2.0 * np.sin(0.5 * np.concatenate([np.abs(beta - alpha),
                                                   np.minimum(beta + alpha, 2 * np.pi - beta - alpha)])) ** 2
    edges = _panels(float(sharpness), tangents, _crossing_t(u, alpha, z))
    lo_e, hi_e = edges[:-1, None], edges[1:, None]
    t = (0.5 * (hi_e - lo_e) * _NODES + 0.5 * (hi_e + lo_e)).ravel()
    wt = (0.5 * (hi_e - lo_e) * _WEIGHTS).ravel()
    sin_t = np.sqrt(np.maximum(t * (2.0 - t), 0.0))
    # The circle at theta meets cap k where cos(b) cos(t) + sin(b) sin(t) cos(phi - phi_k) >= cos(a);
    # cos(b) cos(t) - cos(a), written with the versines, keeps its digits for tiny angles.
    vers_a, vers_b = 2.0 * np.sin(0.5 * alpha) ** 2, 2.0 * np.sin(0.5 * beta) ** 2
    a = (vers_a - vers_b)[None, :] - t[:, None] * (1.0 - vers_b)[None, :]
    b = np.sin(beta)[None, :] * sin_t[:, None]
    half = np.where(a >= b, np.pi, np.where(a <= -b, 0.0,
                    np.arccos(np.clip(-a / np.where(b > 0, b, 1.0), -1.0, 1.0))))
    length = np.zeros(len(t))
    chunk = max(1, 400000 // max(len(alpha), 1))
    for k in range(0, len(t), chunk):
        sl = slice(k, k + chunk)
        length[sl] = _union_length(phi_c[None, :] - half[sl], phi_c[None, :] + half[sl])
    weight = np.exp(-float(sharpness) * t) * wt
    whole = 2.0 * np.pi * np.sum(weight)
    return float(np.clip(np.sum(weight * length) / whole, 0.0, 1.0))


def reference_visibility(points, axes, sharpness, spheres, normals=None) -> np.ndarray:
    """Row-wise ``1 - reference_blocked_fraction``: the oracle of ``lobe_visibility``, (N,)."""
    points = np.asarray(points, np.float64).reshape(-1, 3)
    axes = np.asarray(axes, np.float64).reshape(-1, 3)
    eta = np.broadcast_to(np.asarray(sharpness, np.float64), (len(points),))
    out = np.empty(len(points))
    for i in range(len(points)):
        n = None if normals is None else np.asarray(normals, np.float64).reshape(-1, 3)[i]
        out[i] = 1.0 - reference_blocked_fraction(points[i], axes[i], eta[i], spheres, n)
    return out


def monte_carlo_blocked_fraction(point, axis, sharpness, spheres, n: int = 1 << 18, seed: int = 0):
    """``(estimate, standard error)`` of the blocked fraction from ``n`` directions drawn from the
    normalized lobe (the vMF distribution), each tested against every sphere by ray-sphere
    intersection: independent of the cap geometry above."""
    rng = np.random.default_rng(seed)
    z = np.asarray(axis, np.float64)
    z = z / np.linalg.norm(z)
    tx, ty = orthonormal_basis(z)
    eta = float(sharpness)
    xi = rng.random(n)
    t = -np.log1p(xi * np.expm1(-2.0 * eta)) / eta
    phi = 2.0 * np.pi * rng.random(n)
    sin_t = np.sqrt(np.maximum(t * (2.0 - t), 0.0))
    w = (sin_t[:, None] * (np.cos(phi)[:, None] * tx + np.sin(phi)[:, None] * ty)
         + (1.0 - t)[:, None] * z)
    s = np.asarray(spheres, np.float64).reshape(-1, 4)
    hit = np.zeros(n, bool)
    for c in s:
        oc = c[:3] - np.asarray(point, np.float64)
        proj = w @ oc
        dist2 = oc @ oc - proj * proj
        hit |= ((proj > 0) & (dist2 <= c[3] ** 2)) | (oc @ oc < c[3] ** 2)
    p = hit.mean()
    return float(p), float(np.sqrt(max(p * (1 - p), 1.0 / n) / n))
