"""Ray-traced reference of the visible fraction ``∫ G V / ∫ G``, independent of the SSDF.

Directions are drawn from the normalized SG itself (a von Mises-Fisher density) on a
low-discrepancy set: ``cos theta = 1 + log(1 - xi (1 - e^{-2 eta})) / eta`` (the inverse CDF of the
vMF polar angle, written with ``log1p``/``expm1`` so it is exact for small and large eta), with
``xi = (i + 0.5)/n`` and golden-ratio azimuths. Every direction then has the same weight, so the
visible fraction is the share of directions that are visible: above the horizon
(``dot(n, w) > 0``) and unoccluded by a real Embree ray. Measured on a lone plane against the
exact hemispherical integral (``sgbake.testing.reference_halfspace_fraction``), sharpness
2..2000: largest error 0.0015 with n = 4096 rays, 0.0048 with 1024
(tests/visibility/test_reference.py).
"""

from __future__ import annotations

import numpy as np

from sgbake.sphere import orthonormal_basis

_GOLDEN = (1.0 + 5.0 ** 0.5) / 2.0


def vmf_directions(axis, sharpness, n: int):
    """``n`` equal-weight directions of the normalized SG about each axis: ``(..., n, 3)``."""
    axis = np.asarray(axis, np.float64)
    s = np.asarray(sharpness, np.float64)[..., None]
    i = np.arange(n, dtype=np.float64)
    xi = (i + 0.5) / n
    # 1 - cos theta = -log(1 - xi (1 - e^{-2 s})) / s = -log1p(xi expm1(-2 s)) / s
    one_minus_cos = -np.log1p(xi * np.expm1(-2.0 * s)) / s
    one_minus_cos = np.clip(one_minus_cos, 0.0, 2.0)
    cos_t = 1.0 - one_minus_cos
    sin_t = np.sqrt(np.maximum(one_minus_cos * (2.0 - one_minus_cos), 0.0))
    phi = 2.0 * np.pi * np.mod(i / _GOLDEN, 1.0)
    t, b = orthonormal_basis(axis)
    return (sin_t[..., None] * (np.cos(phi)[:, None] * t[..., None, :] + np.sin(phi)[:, None] * b[..., None, :])
            + cos_t[..., None] * axis[..., None, :])


def reference_visible_fraction(scene, positions, normals, axis, sharpness, *, n: int = 4096,
                               threads=None):
    """Ray-traced ``∫ G V / ∫ G`` at points ``(K, 3)`` for lobes ``axis (K, 3)``, ``sharpness (K,)``.

    ``normals`` ``(K, 3)`` give the horizon and the origin offset (``scene.epsilon`` along n, as in
    the bake); ``None`` for free points (probes): no horizon, no offset. Returns ``(K,)`` float64.
    """
    positions = np.asarray(positions, np.float64)
    k = positions.shape[0]
    dirs = vmf_directions(axis, sharpness, n)  # (K, n, 3)
    if normals is None:
        above = np.ones((k, n), bool)
        origins = positions
    else:
        normals = np.asarray(normals, np.float64)
        above = np.einsum("knj,kj->kn", dirs, normals) > 0.0
        origins = positions + scene.epsilon * normals
    o = np.repeat(origins, n, axis=0)
    d = dirs.reshape(-1, 3)
    flat_above = above.reshape(-1)
    visible = np.zeros(k * n, bool)
    idx = np.flatnonzero(flat_above)
    visible[idx] = ~scene.occluded(o[idx], d[idx], threads=threads)
    return visible.reshape(k, n).mean(axis=1)
