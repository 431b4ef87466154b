"""Spheres in a prim's local frame, posed into the world: what an engine does per frame.

A sphere (centre ``c``, radius ``r``) under an affine map ``x -> A x + t`` becomes an ellipsoid;
the sphere standing in for it is centred at ``A c + t`` with radius ``sigma_max(A) r`` (the
largest singular value of ``A``), which encloses the ellipsoid and is exact for rotations and
uniform scales.
"""

from __future__ import annotations

import numpy as np

from sgbake.errors import UsageError


def pose_spheres(spheres, to_world) -> np.ndarray:
    """World-space spheres ``(M, 4)`` float64 of local ``spheres (M, 4)`` under the local-to-world
    matrix ``to_world (4, 4)`` (column-vector form, as :class:`sgbake.scene.read.SceneMesh` holds
    it)."""
    s = np.asarray(spheres, np.float64).reshape(-1, 4)
    m = np.asarray(to_world, np.float64)
    if m.shape != (4, 4) or not np.all(np.isfinite(m)):
        raise UsageError(f"to_world must be a finite 4x4 matrix, got shape {m.shape}")
    a, t = m[:3, :3], m[:3, 3]
    scale = float(np.linalg.svd(a, compute_uv=False)[0]) if s.size else 1.0
    out = np.empty_like(s)
    out[:, :3] = s[:, :3] @ a.T + t
    out[:, 3] = s[:, 3] * scale
    return out
