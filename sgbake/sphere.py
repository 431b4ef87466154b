"""Parameterizations of the sphere as inverse pairs, with exact texel solid angles.

Conventions (docs/conventions.md): right-handed world, +Y up.

* **Lat-long** (the OpenEXR convention shared by USD's DomeLight and OpenImageIO):
  ``u = 0.5`` is +Z, ``u = 0.25`` is +X, the top row (``v = 0``) is +Y. With
  ``a = 2 pi (0.5 - u)`` and ``theta = pi v``: ``w = (sin theta sin a, cos theta, sin theta cos a)``.
* **Cube**: faces in OpenGL order ``+X -X +Y -Y +Z -Z`` with the OpenGL face orientation
  (OpenGL 4.5 core, table 8.19); texel ``(i, j)`` of a face covers ``s`` in ``[i/N, (i+1)/N]`` and
  ``t`` in ``[j/N, (j+1)/N]``; row ``j = 0`` is the first row uploaded to the texture.
* **Octahedral** (equal-area, Clarberg 2008, "Fast equal-area mapping of the (hemi)sphere using
  SIMD"; the form of pbrt-v4's ``EqualAreaSquareToSphere``): the unit square onto the sphere, +Z at
  the centre, -Z at the corners; every texel of an N x N map covers exactly ``4 pi / N^2``.

Each map has ``X_to_direction`` / ``direction_to_X`` twins (round-trip tested), a ``*_directions``
function for texel centres and a ``*_solid_angles`` function with exact texel solid angles.
"""

from __future__ import annotations

import numpy as np

# --------------------------------------------------------------------------------------------
# lat-long
# --------------------------------------------------------------------------------------------


def latlong_to_direction(u, v):
    """Direction of lat-long coordinates ``(u, v)`` in [0, 1]^2. Returns ``(..., 3)`` float64."""
    u, v = np.asarray(u, np.float64), np.asarray(v, np.float64)
    a = 2.0 * np.pi * (0.5 - u)
    theta = np.pi * v
    st = np.sin(theta)
    return np.stack([st * np.sin(a), np.cos(theta), st * np.cos(a)], axis=-1)


def direction_to_latlong(directions):
    """Lat-long ``(u, v)`` of unit directions ``(..., 3)``; ``u`` in [0, 1), ``v`` in [0, 1]."""
    d = np.asarray(directions, np.float64)
    x, y, z = d[..., 0], d[..., 1], d[..., 2]
    u = np.mod(0.5 - np.arctan2(x, z) / (2.0 * np.pi), 1.0)
    # atan2 of the half chord keeps precision near the poles, where acos(y) does not.
    v = np.arctan2(np.hypot(x, z), y) / np.pi
    return u, v


def latlong_directions(width: int, height: int):
    """Texel-centre directions of a ``height x width`` lat-long map: ``(height, width, 3)``."""
    u = (np.arange(width) + 0.5) / width
    v = (np.arange(height) + 0.5) / height
    uu, vv = np.meshgrid(u, v)
    return latlong_to_direction(uu, vv)


def latlong_solid_angles(width: int, height: int):
    """Exact solid angle of every texel: ``(height, 1)``, broadcastable over the width.

    ``(2 pi / W) (cos theta0 - cos theta1)``; the sum over the map is 4 pi to rounding.
    """
    theta = np.pi * np.arange(height + 1) / height
    band = np.cos(theta[:-1]) - np.cos(theta[1:])
    return (2.0 * np.pi / width * band)[:, None]


# --------------------------------------------------------------------------------------------
# cube
# --------------------------------------------------------------------------------------------

CUBE_FACES = ("+X", "-X", "+Y", "-Y", "+Z", "-Z")

# For each face: (major axis index, major sign, sc axis, sc sign, tc axis, tc sign), after the
# OpenGL cube-map selection table: s = (sc/|ma| + 1)/2, t = (tc/|ma| + 1)/2.
_CUBE_TABLE = (
    (0, +1, 2, -1, 1, -1),  # +X: sc = -rz, tc = -ry
    (0, -1, 2, +1, 1, -1),  # -X: sc = +rz, tc = -ry
    (1, +1, 0, +1, 2, +1),  # +Y: sc = +rx, tc = +rz
    (1, -1, 0, +1, 2, -1),  # -Y: sc = +rx, tc = -rz
    (2, +1, 0, +1, 1, -1),  # +Z: sc = +rx, tc = -ry
    (2, -1, 0, -1, 1, -1),  # -Z: sc = -rx, tc = -ry
)


def cube_to_direction(face, s, t):
    """Unit direction of face index ``face`` (0..5) at face coordinates ``s, t`` in [0, 1]."""
    face = np.asarray(face)
    s, t = np.asarray(s, np.float64), np.asarray(t, np.float64)
    face, s, t = np.broadcast_arrays(face, s, t)
    sc, tc = 2.0 * s - 1.0, 2.0 * t - 1.0
    out = np.empty(face.shape + (3,))
    for f, (ma, ms, sa, ss, ta, ts) in enumerate(_CUBE_TABLE):
        m = face == f
        out[m, ma] = ms
        out[m, sa] = ss * sc[m]
        out[m, ta] = ts * tc[m]
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def direction_to_cube(directions):
    """Face index (0..5) and face coordinates ``(s, t)`` of directions ``(..., 3)``.

    Ties between faces go to the first face in OpenGL order with the largest ``|component|``
    (x before y before z), as OpenGL does.
    """
    d = np.asarray(directions, np.float64)
    a = np.abs(d)
    major = np.where((a[..., 0] >= a[..., 1]) & (a[..., 0] >= a[..., 2]), 0,
                     np.where(a[..., 1] >= a[..., 2], 1, 2))
    comp = np.take_along_axis(d, major[..., None], axis=-1)[..., 0]
    face = 2 * major + (comp < 0)
    s = np.empty(d.shape[:-1])
    t = np.empty(d.shape[:-1])
    for f, (ma, ms, sa, ss, ta, ts) in enumerate(_CUBE_TABLE):
        m = face == f
        inv = 1.0 / np.abs(d[m, ma])
        s[m] = 0.5 * (ss * d[m, sa] * inv + 1.0)
        t[m] = 0.5 * (ts * d[m, ta] * inv + 1.0)
    return face, s, t


def cube_directions(size: int):
    """Texel-centre directions of a cube map: ``(6, size, size, 3)``, indexed ``[face, t, s]``."""
    c = (np.arange(size) + 0.5) / size
    ss, tt = np.meshgrid(c, c)
    faces = np.arange(6)[:, None, None]
    return cube_to_direction(faces, ss[None], tt[None])


def _cube_area(x, y):
    # Solid angle of the face rectangle [0, x] x [0, y] on the plane at distance 1.
    return np.arctan2(x * y, np.sqrt(x * x + y * y + 1.0))


def cube_solid_angles(size: int):
    """Exact solid angle of every texel of one face: ``(size, size)`` (the same on all faces).

    Inclusion-exclusion of ``atan2(x y, sqrt(x^2 + y^2 + 1))`` over the texel's corners; the six
    faces sum to 4 pi to rounding.
    """
    edges = 2.0 * np.arange(size + 1) / size - 1.0
    x0, y0 = np.meshgrid(edges[:-1], edges[:-1])
    x1, y1 = np.meshgrid(edges[1:], edges[1:])
    return _cube_area(x0, y0) - _cube_area(x0, y1) - _cube_area(x1, y0) + _cube_area(x1, y1)


# --------------------------------------------------------------------------------------------
# equal-area octahedral
# --------------------------------------------------------------------------------------------


def octahedral_to_direction(u, v):
    """Direction of equal-area octahedral coordinates ``(u, v)`` in [0, 1]^2 (Clarberg 2008)."""
    u = 2.0 * np.asarray(u, np.float64) - 1.0
    v = 2.0 * np.asarray(v, np.float64) - 1.0
    u, v = np.broadcast_arrays(u, v)
    up, vp = np.abs(u), np.abs(v)
    signed_distance = 1.0 - (up + vp)
    r = 1.0 - np.abs(signed_distance)
    safe_r = np.where(r > 0.0, r, 1.0)
    phi = np.where(r > 0.0, (vp - up) / safe_r + 1.0, 1.0) * (np.pi / 4.0)
    z = np.copysign(1.0 - r * r, signed_distance)
    scale = r * np.sqrt(np.maximum(2.0 - r * r, 0.0))
    x = np.copysign(np.cos(phi), u) * scale
    y = np.copysign(np.sin(phi), v) * scale
    return np.stack([x, y, z], axis=-1)


def direction_to_octahedral(directions):
    """Equal-area octahedral ``(u, v)`` in [0, 1]^2 of unit directions ``(..., 3)``."""
    d = np.asarray(directions, np.float64)
    x, y, z = np.abs(d[..., 0]), np.abs(d[..., 1]), np.abs(d[..., 2])
    # r = sqrt(1 - |z|), written (x^2 + y^2) / (1 + |z|) to keep precision near the poles.
    r = np.sqrt((x * x + y * y) / (1.0 + z))
    a = np.maximum(x, y)
    b = np.minimum(x, y)
    safe_a = np.where(a > 0.0, a, 1.0)
    phi = np.where(a > 0.0, np.arctan(b / safe_a), 0.0) * (2.0 / np.pi)  # in [0, 1/2]
    phi = np.where(x < y, 1.0 - phi, phi)
    v = phi * r
    u = r - v
    neg_z = d[..., 2] < 0.0
    u, v = np.where(neg_z, 1.0 - v, u), np.where(neg_z, 1.0 - u, v)
    u = np.copysign(u, d[..., 0])
    v = np.copysign(v, d[..., 1])
    return 0.5 * (u + 1.0), 0.5 * (v + 1.0)


def octahedral_directions(size: int):
    """Texel-centre directions of a ``size x size`` octahedral map: ``(size, size, 3)`` [v, u]."""
    c = (np.arange(size) + 0.5) / size
    uu, vv = np.meshgrid(c, c)
    return octahedral_to_direction(uu, vv)


def octahedral_solid_angles(size: int):
    """Every texel of the equal-area map covers ``4 pi / size^2``: ``(size, size)``."""
    return np.full((size, size), 4.0 * np.pi / (size * size))


# --------------------------------------------------------------------------------------------
# point sets
# --------------------------------------------------------------------------------------------

_GOLDEN = (1.0 + 5.0 ** 0.5) / 2.0


def fibonacci_directions(n: int):
    """``n`` spherical-Fibonacci points, ``(n, 3)``; each stands for ``4 pi / n`` of solid angle.

    ``z_i = 1 - (2 i + 1)/n``, ``phi_i = 2 pi i / golden ratio`` (Marques et al. 2013, "Spherical
    Fibonacci point sets for illumination integrals"). Deterministic.
    """
    i = np.arange(n, dtype=np.float64)
    z = 1.0 - (2.0 * i + 1.0) / n
    phi = 2.0 * np.pi * np.mod(i / _GOLDEN, 1.0)
    rho = np.sqrt(np.maximum(1.0 - z * z, 0.0))
    return np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=-1)


def orthonormal_basis(n):
    """Two unit tangents ``(t, b)`` with ``(t, b, n)`` right-handed, continuous except at one point.

    Duff et al. 2017, "Building an orthonormal basis, revisited".
    """
    n = np.asarray(n, np.float64)
    sign = np.where(n[..., 2] >= 0.0, 1.0, -1.0)
    a = -1.0 / (sign + n[..., 2])
    b = n[..., 0] * n[..., 1] * a
    t = np.stack([1.0 + sign * n[..., 0] ** 2 * a, sign * b, -sign * n[..., 0]], axis=-1)
    bb = np.stack([b, sign + n[..., 1] ** 2 * a, -n[..., 1]], axis=-1)
    return t, bb


def normalize(v, axis=-1):
    """Unit vectors along ``axis``; zero vectors stay zero (no NaN)."""
    v = np.asarray(v, np.float64)
    n = np.linalg.norm(v, axis=axis, keepdims=True)
    return v / np.where(n > 0.0, n, 1.0)
