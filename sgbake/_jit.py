"""Scalar math shared by the numba kernels of several packages (one statement of each)."""

from __future__ import annotations

import numba


@numba.njit(cache=True)
def duff_basis(z0, z1, z2):
    """Tangent and bitangent ``(t, b)`` of the unit vector ``z``: Duff et al. 2017, "Building an
    orthonormal basis, revisited" (the scalar form of :func:`sgbake.sphere.orthonormal_basis`;
    continuous except across ``z2 = 0``'s sign flip, exact to rounding)."""
    sign = 1.0 if z2 >= 0.0 else -1.0
    a = -1.0 / (sign + z2)
    b = z0 * z1 * a
    return (1.0 + sign * z0 * z0 * a, sign * b, -sign * z0), (b, sign + z1 * z1 * a, -z1)
