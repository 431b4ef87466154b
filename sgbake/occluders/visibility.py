"""Visibility of SG lobes against sphere-set occluders (float64 twin of
``runtime_glsl/sgbake/occluders.glsl``).

Seen from a point ``x``, a sphere (centre ``c``, radius ``r``) blocks the cap of directions within
``alpha = asin(r / |c - x|)`` of ``(c - x) / |c - x|`` (Iwasaki et al. 2012a, "Real-time rendering
of dynamic scenes under all-frequency lighting using integral spherical Gaussian", and Iwasaki
2013 on dynamic scenes, take the same caps and integrate each over a rectangle of pre-integrated
SGs; docs/decisions/010-occluder-visibility.md says why this module does not). Here the blocked
fraction of a normalized lobe ``G(w) = exp(eta (w.xi - 1)) / ∫ G`` is computed in the lobe's own
frame (pole at ``xi``, ``t = 1 - cos(theta)``, azimuth ``phi`` about
:func:`sgbake.sphere.orthonormal_basis`):

* **one cap** (:func:`cap_blocked_fraction`): the circle ``t`` meets the cap in one arc of
  half-angle ``acos(-(cos b cos theta - cos a) / (sin b sin theta))`` (``b`` the angle from the axis
  to the cap's centre). The circles wholly inside the cap are integrated in closed form; over the
  band of circles that the cap's boundary crosses, the radial variable is ``u = exp(-eta t)`` (the
  lobe's radial CDF: equal steps of ``u`` carry equal energy, whatever the sharpness), written as
  ``u = u2 + (u1 - u2) (1 - cos s) / 2`` so that the square-root ends of the arc length at the
  two tangent circles become smooth in ``s``; then ``CAP_NODES`` Gauss-Legendre nodes in ``s``.
* **a union of caps**: ``RINGS`` circles at equal shares of the lobe's energy, each split into
  ``SECTORS`` sectors; a cap sets the bits of the sectors whose centres its arc covers, so the
  union is the OR of the masks and overlaps are never counted twice. That grid alone errs by up
  to 0.027 on one small cap centred on the axis (a radial step sampled at ``RINGS`` circles), so
  each cap's own grid share is replaced by its exact integral wherever the cap is exposed:
  ``blocked = U_grid + sum_k s_k (B_k - B_k,grid)``, ``s_k`` the share of cap ``k``'s bits that no
  other cap covers. One cap, or caps that do not overlap, get the exact sum; the result is
  clamped to ``[max_k B_k, min(1, sum_k B_k)]``, bounds every union obeys.

Measured bounds (docs/decisions/010-occluder-visibility.md; tests/occluders/test_visibility.py
against :mod:`sgbake.occluders.reference`), absolute error of the visible fraction over sharpness
0.5..1e4: one sphere <= 4e-4 (radius 1e-6..1e6 of the distance, touching, inside); a 6-sphere limb
of overlapping spheres <= 0.006; random clusters of 2..64 spheres <= 0.014.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from sgbake._jit import duff_basis
from sgbake.errors import UsageError

#: Circles of the union's grid, at the centres of equal shares of the lobe's energy.
RINGS = 16
#: Sectors per circle (one bit each of a 64-bit mask).
SECTORS = 64
#: Gauss-Legendre nodes of one cap's band integral.
CAP_NODES = 6
#: Lobe-extent cull: a cap whose nearest direction makes ``eta (1 - cos theta) > CULL_EXPONENT``
#: with the axis lies where the lobe has at most ``exp(-CULL_EXPONENT) = 1e-4`` of its energy, all
#: culled caps together included (they all lie outside that circle).
CULL_EXPONENT = math.log(1e4)

_S_NODES, _S_WEIGHTS = np.polynomial.legendre.leggauss(CAP_NODES)
_S = 0.5 * np.pi * (_S_NODES + 1.0)
#: ``(1 - cos s_j) / 2`` of the Gauss-Legendre nodes ``s_j`` in [0, pi] (where the band's
#: ``u = u2 + (u1 - u2) (1 - cos s) / 2`` is taken) and the weights of ``∫ f du / (u1 - u2)``
#: there, ``du = (u1 - u2) sin(s) / 2 ds``.
CAP_S = 0.5 * (1.0 - np.cos(_S))
CAP_W = 0.25 * np.pi * _S_WEIGHTS * np.sin(_S)

_TWO_PI = 2.0 * math.pi
_FULL = np.uint64(0xFFFFFFFFFFFFFFFF)


@numba.njit(cache=True, inline="always")
def _arc_half(t, va, vb, sb):
    """Half-angle of the arc of the circle ``1 - cos(theta) = t`` inside a cap: ``va = 1 - cos a``,
    ``vb = 1 - cos b``, ``sb = sin b``. The circle meets the cap where ``A + B cos(phi) >= 0``,
    ``A = cos b cos theta - cos a = va - vb - t + vb t`` (the versines keep the digits that cancel
    for small angles) and ``B = sin b sin theta``: half-angle ``acos(-A / B) =
    atan2(sqrt((B - A)(B + A)), -A)``, scaled by ``max(|A|, B)`` against underflow (and written
    with atan2 because float32 acos, llvmpipe's at least, errs by 1.6e-4)."""
    sin_t = math.sqrt(max(t * (2.0 - t), 0.0))
    a = va - vb - t + vb * t
    b = sb * sin_t
    if a >= b:
        return math.pi
    if a <= -b:
        return 0.0
    scale = max(abs(a), b)
    a /= scale
    b /= scale
    return math.atan2(math.sqrt(max((b - a) * (b + a), 0.0)), -a)


@numba.njit(cache=True, inline="always")
def _gap_versine(va, sa, vb, sb):
    """``(1 - cos(b - a), b > a)`` from the versines and sines of ``a`` and ``b`` (no angles: the
    float32 twin's asin/atan would cost 3e-6 rad, a visible error for lobes of sharpness 1e4 on a
    cap's edge). ``cos(b - a) = cos a cos b + sin a sin b``; near 1, ``sin^2 / (1 + cos)`` with
    ``sin(b - a) = sin b cos a - cos b sin a``."""
    ca, cb = 1.0 - va, 1.0 - vb
    cg = ca * cb + sa * sb
    sg = sb * ca - cb * sa
    t = 1.0 - cg if cg < 0.5 else sg * sg / (1.0 + cg)
    return max(t, 0.0), (sg > 0.0 or cg < 0.0)


@numba.njit(cache=True)
def _cap_blocked(va, sa, vb, sb, eta, cap_s, cap_w):
    """Blocked fraction of a normalized lobe by one cap (see the module docstring): half-angle
    ``a`` (``va = 1 - cos a``, ``sa = sin a``), centre at ``b`` from the axis (``vb``, ``sb``)."""
    norm = -math.expm1(-2.0 * eta)
    t1, outside = _gap_versine(va, sa, vb, sb)  # the circle through the cap's nearest point
    # 1 - cos(b + a): the farthest point's circle (cos(2 pi - b - a) = cos(b + a) past the antipode)
    t2 = min(va + vb - va * vb + sa * sb, 2.0)
    full = 0.0
    if not outside:  # circles about the axis inside the cap
        full += -math.expm1(-eta * t1) / norm
    if sb * (1.0 - va) + (1.0 - vb) * sa < 0.0:  # b + a > pi: circles about the antipode inside
        full += (math.exp(-eta * t2) - math.exp(-2.0 * eta)) / norm
    gap = t2 - t1
    if gap <= 0.0:
        return min(max(full, 0.0), 1.0)
    q = -math.expm1(-eta * gap)
    part = 0.0
    for j in range(cap_s.size):
        t = t1 - math.log1p(-q * cap_s[j]) / eta
        t = min(max(t, t1), t2)
        part += cap_w[j] * _arc_half(t, va, vb, sb)
    band = math.exp(-eta * t1) * q / norm * part / math.pi
    return min(max(full + band, 0.0), 1.0)


@numba.njit(cache=True, inline="always")
def _popcount(m):
    m = m - ((m >> np.uint64(1)) & np.uint64(0x5555555555555555))
    m = (m & np.uint64(0x3333333333333333)) + ((m >> np.uint64(2)) & np.uint64(0x3333333333333333))
    m = (m + (m >> np.uint64(4))) & np.uint64(0x0F0F0F0F0F0F0F0F)
    return (m * np.uint64(0x0101010101010101)) >> np.uint64(56)


@numba.njit(cache=True, inline="always")
def _arc_mask(phi, h, sectors):
    """Bits of the sectors (of ``sectors`` <= 64) whose centres lie within ``h`` of ``phi``."""
    if h >= math.pi:
        return _FULL if sectors == 64 else (np.uint64(1) << np.uint64(sectors)) - np.uint64(1)
    width = _TWO_PI / sectors
    first = math.ceil((phi - h) / width - 0.5)
    last = math.floor((phi + h) / width - 0.5)
    count = last - first + 1
    if count <= 0:
        return np.uint64(0)
    if count >= sectors:
        return _FULL if sectors == 64 else (np.uint64(1) << np.uint64(sectors)) - np.uint64(1)
    base = (np.uint64(1) << np.uint64(count)) - np.uint64(1)
    shift = int(first) % sectors
    if shift == 0:
        return base
    full = _FULL if sectors == 64 else (np.uint64(1) << np.uint64(sectors)) - np.uint64(1)
    return ((base << np.uint64(shift)) | (base >> np.uint64(sectors - shift))) & full


@numba.njit(cache=True, parallel=True)
def _visibility_kernel(points, axes, eta, spheres, normals, use_normals, rings, sectors,
                       cap_s, cap_w, cull):
    n = points.shape[0]
    m = spheres.shape[0]
    out = np.empty(n)
    block = 256
    for c in numba.prange((n + block - 1) // block):
        # scratch per block of rows: each kept cap's geometry and ring masks
        geo = np.empty((m, 4))  # 1 - cos a, sin a, 1 - cos b, sin b
        masks = np.empty((m, rings), np.uint64)
        once = np.empty(rings, np.uint64)
        twice = np.empty(rings, np.uint64)
        ring_t = np.empty(rings)
        for i in range(c * block, min(n, (c + 1) * block)):
            em = math.expm1(-2.0 * eta[i])
            for j in range(rings):  # centres of equal energy shares: t_j = -log1p(x_j expm1(-2 eta)) / eta
                ring_t[j] = min(max(-math.log1p((j + 0.5) / rings * em) / eta[i], 0.0), 2.0)
            out[i] = _visibility_row(points[i], axes[i], eta[i], spheres, normals[i if use_normals else 0],
                                     use_normals, ring_t, sectors, cap_s, cap_w, cull, geo, masks,
                                     once, twice)
    return out


@numba.njit(cache=True)
def _visibility_row(x, z, e, spheres, normal, use_normals, ring_t, sectors, cap_s, cap_w, cull,
                    geo, masks, once, twice):
    rings = ring_t.size
    tx, ty = duff_basis(z[0], z[1], z[2])
    has_n = use_normals and (normal[0] ** 2 + normal[1] ** 2 + normal[2] ** 2) > 0.25
    once[:] = 0
    twice[:] = 0
    kept = 0
    for k in range(spheres.shape[0]):
        r = spheres[k, 3]
        if not r > 0.0:
            continue
        v0, v1, v2 = spheres[k, 0] - x[0], spheres[k, 1] - x[1], spheres[k, 2] - x[2]
        d2 = v0 * v0 + v1 * v1 + v2 * v2
        if d2 < r * r:
            return 0.0  # inside a sphere
        if has_n and v0 * normal[0] + v1 * normal[1] + v2 * normal[2] <= -r:
            continue  # wholly below the horizon plane
        dist = math.sqrt(d2)
        sa = min(r / dist, 1.0)
        va = sa * sa / (1.0 + math.sqrt(max(1.0 - sa * sa, 0.0)))
        u0, u1, u2 = v0 / dist, v1 / dist, v2 / dist
        vb = 0.5 * ((u0 - z[0]) ** 2 + (u1 - z[1]) ** 2 + (u2 - z[2]) ** 2)
        c0, c1, c2 = u1 * z[2] - u2 * z[1], u2 * z[0] - u0 * z[2], u0 * z[1] - u1 * z[0]
        sb = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
        t1, outside = _gap_versine(va, sa, vb, sb)
        if outside and e * t1 > cull:
            continue  # where the lobe has no energy
        phi = math.atan2(u0 * ty[0] + u1 * ty[1] + u2 * ty[2], u0 * tx[0] + u1 * tx[1] + u2 * tx[2])
        if phi < 0.0:
            phi += _TWO_PI
        geo[kept, 0], geo[kept, 1], geo[kept, 2], geo[kept, 3] = va, sa, vb, sb
        for j in range(rings):
            mask = _arc_mask(phi, _arc_half(ring_t[j], va, vb, sb), sectors)
            masks[kept, j] = mask
            twice[j] |= once[j] & mask
            once[j] |= mask
        kept += 1
    if kept == 0:
        return 1.0
    if kept == 1:  # one cap: the grid terms cancel exactly
        return 1.0 - _cap_blocked(geo[0, 0], geo[0, 1], geo[0, 2], geo[0, 3], e, cap_s, cap_w)
    total = float(rings * sectors)
    union = 0.0
    for j in range(rings):
        union += float(_popcount(once[j]))
    union /= total
    correction = 0.0
    largest = 0.0
    summed = 0.0
    for q in range(kept):
        bits = 0.0
        alone = 0.0
        for j in range(rings):
            bits += float(_popcount(masks[q, j]))
            alone += float(_popcount(masks[q, j] & ~twice[j]))
        exact = _cap_blocked(geo[q, 0], geo[q, 1], geo[q, 2], geo[q, 3], e, cap_s, cap_w)
        share = alone / bits if bits > 0.0 else 1.0
        correction += share * (exact - bits / total)
        largest = max(largest, exact)
        summed += exact
    blocked = min(max(union + correction, largest), min(summed, 1.0))
    return 1.0 - blocked


def cap_blocked_fraction(axis_angle, half_angle, sharpness) -> np.ndarray:
    """Fraction of a normalized SG's integral inside one cap: float64, broadcast shape.

    Parameters
    ----------
    axis_angle : array_like
        Angle ``b`` in [0, pi] between the lobe axis and the cap's centre.
    half_angle : array_like
        The cap's half-angle ``a`` in [0, pi/2] (``asin(r / |c - x|)`` for a sphere).
    sharpness : array_like
        ``eta > 0``.

    Notes
    -----
    The band integral described in the module docstring, ``CAP_NODES`` = 6 nodes. Measured
    largest absolute error against :func:`sgbake.occluders.reference.reference_blocked_fraction`:
    4e-4 over sharpness 0.5..1e4, ``a`` from 1e-6 to pi/2 and ``b`` across the cap's edge
    (tests/occluders/test_visibility.py); the closed-form parts are exact.
    """
    b, a, e = np.broadcast_arrays(np.asarray(axis_angle, np.float64), np.asarray(half_angle, np.float64),
                                  np.asarray(sharpness, np.float64))
    out = _cap_kernel(b.ravel(), a.ravel(), e.ravel(), CAP_S, CAP_W)
    return out.reshape(b.shape)


@numba.njit(cache=True)
def _cap_kernel(beta, alpha, eta, cap_s, cap_w):
    out = np.empty(beta.size)
    for i in range(beta.size):
        a, b = alpha[i], beta[i]
        va = 2.0 * math.sin(0.5 * a) ** 2
        vb = 2.0 * math.sin(0.5 * b) ** 2
        out[i] = _cap_blocked(va, math.sin(a), vb, math.sin(b), eta[i], cap_s, cap_w)
    return out


def lobe_visibility(points, axes, sharpness, spheres, normals=None) -> np.ndarray:
    """Fraction of each unit SG's integral that a set of spheres leaves unblocked: (N,) float64.

    Parameters
    ----------
    points : ndarray of shape (N, 3)
        Receiver positions, world space.
    axes : ndarray of shape (N, 3)
        Lobe axes (normalized here).
    sharpness : ndarray of shape (N,) or float
        ``eta > 0`` of ``G(w) = exp(eta (w.axis - 1))``.
    spheres : ndarray of shape (M, 4)
        Occluders: centre xyz and radius, world space. Radius 0 blocks nothing.
    normals : ndarray of shape (N, 3), optional
        Receiver normals. Spheres wholly below a receiver's horizon plane
        (``n.(c - x) <= -r``) are left out for that receiver; zero normals cull nothing.

    Returns
    -------
    ndarray of shape (N,)
        ``1 - ∫_{union of caps} G / ∫_{S^2} G`` in [0, 1]. The horizon is not included. A point
        inside a sphere sees 0; a point on a sphere's surface sees that sphere's cap as a
        hemisphere.

    Notes
    -----
    Culling with ``normals``: a culled sphere's cap lies wholly in the lower hemisphere, so the
    value rises by exactly the lobe energy (normalized) in the culled caps not covered by kept
    caps, all of it below the horizon: multiplied with a visibility that includes the horizon
    (an SSDF), it removes the double count of directions the horizon already blocks. Spheres
    that cross the horizon plane are kept whole. Caps beyond the lobe's extent (``CULL_EXPONENT``)
    are also skipped: the value rises by at most 1e-4.

    Error bounds (measured against :mod:`sgbake.occluders.reference`, sharpness 0.5..1e4): one
    sphere <= 4e-4; unions (a 6-sphere limb, random clusters of 2..64 spheres) <= 0.014; never NaN
    or Inf. Cost per lobe and kept sphere: ``2 RINGS + CAP_NODES + 1`` = 39 ``atan2`` (docs/occluders.md).
    """
    points = _rows(points, "points")
    axes = _rows(axes, "axes")
    if len(axes) != len(points):
        raise UsageError(f"axes must have as many rows as points ({len(points)}), got {len(axes)}")
    length = np.linalg.norm(axes, axis=1)
    if np.any(length == 0.0):
        raise UsageError("axes must be non-zero vectors")
    axes = axes / length[:, None]
    eta = np.broadcast_to(np.asarray(sharpness, np.float64), (len(points),)).copy() \
        if np.ndim(sharpness) == 0 else np.asarray(sharpness, np.float64).reshape(-1)
    if len(eta) != len(points):
        raise UsageError(f"sharpness must be a scalar or have {len(points)} values, got {len(eta)}")
    if not np.all(np.isfinite(eta) & (eta > 0.0)):
        raise UsageError("sharpness must be finite and > 0")
    spheres = np.asarray(spheres, np.float64)
    if spheres.ndim != 2 or spheres.shape[1] != 4:
        raise UsageError(f"spheres must have shape (M, 4), got {spheres.shape}")
    if not np.all(np.isfinite(spheres)) or np.any(spheres[:, 3] < 0.0):
        raise UsageError("spheres must be finite with radii >= 0")
    if normals is None:
        normals_arr, use = np.zeros((1, 3)), False
    else:
        normals_arr, use = _rows(normals, "normals"), True
        if len(normals_arr) != len(points):
            raise UsageError(f"normals must have as many rows as points ({len(points)}), got {len(normals_arr)}")
    return _visibility_kernel(points, axes, eta, np.ascontiguousarray(spheres), normals_arr, use,
                              RINGS, SECTORS, CAP_S, CAP_W, CULL_EXPONENT)


def _rows(a, name):
    a = np.asarray(a, np.float64)
    if a.ndim == 1 and a.shape[0] == 3:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != 3:
        raise UsageError(f"{name} must have shape (N, 3), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise UsageError(f"{name} must be finite")
    return np.ascontiguousarray(a)
