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


def pose_joint_spheres(spheres, joints, transforms, skel_to_world) -> np.ndarray:
    """World-space spheres ``(M, 4)`` float64 of a skinned mesh's ``spheres (M, 4)`` (skeleton
    space at the bind pose), each following its joint ``joints (M,)`` (an index into the
    skeleton's joint order, :func:`sgbake.scene.skin.sphere_joints`): its centre through
    ``skel_to_world (4, 4) @ transforms[joint] (J, 4, 4)`` (the joint's skinning transform,
    column-vector form, :func:`sgbake.scene.skin.skinning_transforms`) and its radius times the
    largest singular value of that product's 3x3 part, as :func:`pose_spheres` does.
    """
    s = np.asarray(spheres, np.float64).reshape(-1, 4)
    j = np.asarray(joints).reshape(-1)
    t = np.asarray(transforms, np.float64)
    m = np.asarray(skel_to_world, np.float64)
    if m.shape != (4, 4) or not np.all(np.isfinite(m)):
        raise UsageError(f"skel_to_world must be a finite 4x4 matrix, got shape {m.shape}")
    if t.ndim != 3 or t.shape[1:] != (4, 4) or not np.all(np.isfinite(t)):
        raise UsageError(f"transforms must be finite 4x4 matrices, got shape {t.shape}")
    if j.shape != (s.shape[0],) or (j.size and (j.min() < 0 or j.max() >= t.shape[0])):
        raise UsageError(f"joints must be {s.shape[0]} indices into {t.shape[0]} transforms, got "
                         f"{j.size} in [{j.min() if j.size else 0}, {j.max() if j.size else 0}]")
    full = m @ t[j.astype(np.int64)]  # (M, 4, 4)
    out = np.empty_like(s)
    out[:, :3] = np.einsum("mij,mj->mi", full[:, :3, :3], s[:, :3]) + full[:, :3, 3]
    out[:, 3] = s[:, 3] * (np.linalg.svd(full[:, :3, :3], compute_uv=False)[:, 0] if s.size else 1.0)
    return out
