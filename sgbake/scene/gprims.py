"""Implicit UsdGeom gprims (Cube, Sphere, Cylinder, Cone, Capsule, Plane) tessellated into a
:class:`sgbake.io.meshes.Mesh` in the prim's own frame, from their attributes at the read time.

A renderer draws these shapes from a handful of numbers (``size``, ``radius``, ``height``,
``axis``, ``width``, ``length``, ``doubleSided``; UsdGeom's schema documentation gives their
meaning); sgbake bakes triangles, so :func:`gprim_mesh` makes them, and the reader
(:func:`sgbake.scene.read.read_scene`) carries them to world space like any rigid mesh. The bake,
the GL preview and the Monte Carlo reference all read these triangles, so they agree on the
geometry.

Tessellation (fixed, independent of the prim's size; every vertex lies on the analytic surface to
float64 rounding, normals are the analytic ones, triangles wind counter-clockwise about them):

- Round shapes are swept about their axis in :data:`SEGMENTS` = 48 steps: a chord is at most
  ``r (1 - cos(pi / 48))`` = 0.214 % of the radius inside the surface.
- The sphere, and each half sphere of a capsule, is cut into :data:`RINGS` = 24 rings pole to
  pole (12 per half sphere): a facet's vertices lie on a circle of angular radius at most
  ``a = 0.5 sqrt((2 pi / 48)^2 + (pi / 24)^2)`` = 0.0926 rad, so the facet is at most
  ``r (1 - cos a)`` = 0.428 % of the radius inside the sphere (:data:`SPHERE_ERROR`).
- Cube, Plane and the flat caps are exact (a grid of :data:`FLAT_DIVISIONS` squares a side, for
  vertex-domain visibility samples); a cone's side is exact along each generator.

The tessellation is inscribed: the volume is below the analytic one by at most ``3 e`` for a
relative error ``e`` (0.64 % for the cylinder and cone, 1.3 % for the sphere); tests hold the
area and volume between the analytic values of the shape and of the shape shrunk by these
errors.
"""

from __future__ import annotations

import math

import numpy as np

from sgbake.errors import InputError

#: Steps about the axis of every round shape (chord error ``1 - cos(pi / SEGMENTS)`` of r).
SEGMENTS = 48
#: Rings of a sphere pole to pole (half of them for each end of a capsule).
RINGS = 24
#: Squares a side of a Cube's faces and a Plane.
FLAT_DIVISIONS = 4
#: Relative radial error of the round sides (chord sag), :data:`SEGMENTS` steps.
CHORD_ERROR = 1.0 - math.cos(math.pi / SEGMENTS)
#: Relative radial error of a sphere's facets (see the module docstring).
SPHERE_ERROR = 1.0 - math.cos(0.5 * math.hypot(2.0 * math.pi / SEGMENTS, math.pi / RINGS))

#: Schema type names :func:`gprim_mesh` tessellates.
TYPES = ("Cube", "Sphere", "Cylinder", "Cone", "Capsule", "Plane")


def is_supported(prim) -> bool:
    """True for a prim :func:`gprim_mesh` reads."""
    return prim.GetTypeName() in TYPES


def _to_axis(points, axis: str):
    """Points built about local +Z turned so that +Z goes to ``axis`` (a cyclic permutation of
    the coordinates: a rotation, the winding is kept)."""
    points = np.asarray(points, np.float64)
    order = {"X": [2, 0, 1], "Y": [1, 2, 0], "Z": [0, 1, 2]}[axis]
    return points[:, order]


def _oriented(positions, faces, normals):
    """``faces`` without degenerate triangles, each wound counter-clockwise about its vertices'
    normals (flipped where its geometric normal points the other way)."""
    p = positions
    fn = np.cross(p[faces[:, 1]] - p[faces[:, 0]], p[faces[:, 2]] - p[faces[:, 0]])
    scale = float(np.max(np.abs(p))) if p.size else 1.0
    area = np.linalg.norm(fn, axis=1)
    keep = area > 1e-12 * scale * scale
    flip = np.sum(fn * normals[faces].sum(axis=1), axis=1) < 0
    faces = np.where(flip[:, None], faces[:, ::-1], faces)
    return faces[keep]


def _grid(rows: int, cols: int):
    r, c = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
    a = r * (cols + 1) + c
    return np.concatenate([np.stack([a, a + cols + 1, a + 1], -1).reshape(-1, 3),
                           np.stack([a + 1, a + cols + 1, a + cols + 2], -1).reshape(-1, 3)])


def _revolve(pieces):
    """A surface of revolution about +Z: each piece a profile ``(rho, z, n_rho, n_z)`` (arrays
    along the profile) swept in :data:`SEGMENTS` steps; pieces meet at sharp edges, so each has its
    own vertices (and its own ``v`` range of UVs, so that cleaning never merges them)."""
    phi = np.linspace(0.0, 2.0 * np.pi, SEGMENTS + 1)
    cos, sin = np.cos(phi), np.sin(phi)
    positions, normals, uvs, faces = [], [], [], []
    base = 0
    for index, (rho, z, n_rho, n_z) in enumerate(pieces):
        rho, z, n_rho, n_z = (np.asarray(a, np.float64)[:, None] for a in (rho, z, n_rho, n_z))
        p = np.stack([rho * cos, rho * sin, np.broadcast_to(z, rho.shape[:1] + cos.shape)], -1)
        n = np.stack([n_rho * cos, n_rho * sin, np.broadcast_to(n_z, n_rho.shape[:1] + cos.shape)], -1)
        rows = rho.shape[0] - 1
        v, u = np.meshgrid(np.linspace(0.0, 1.0, rows + 1) + 2 * index, phi / (2.0 * np.pi), indexing="ij")
        positions.append(p.reshape(-1, 3))
        normals.append(n.reshape(-1, 3))
        uvs.append(np.stack([u, v], -1).reshape(-1, 2))
        faces.append(_grid(rows, SEGMENTS) + base)
        base += p.shape[0] * p.shape[1]
    return np.concatenate(positions), np.concatenate(normals), np.concatenate(uvs), np.concatenate(faces)


def _disc(radius: float, z: float, sign: float, rings: int = FLAT_DIVISIONS):
    rho = np.linspace(0.0, radius, rings + 1)
    return rho, np.full_like(rho, z), np.zeros_like(rho), np.full_like(rho, sign)


def _sphere_profile(radius: float, theta, z0: float = 0.0):
    return radius * np.sin(theta), z0 + radius * np.cos(theta), np.sin(theta), np.cos(theta)


def _flat(width: float, length: float, z: float = 0.0, sign: float = 1.0, k: int = FLAT_DIVISIONS):
    """A ``width`` (local X) by ``length`` (local Y) rectangle at height ``z``, normal ``sign`` Z."""
    u, v = np.meshgrid(np.linspace(0.0, 1.0, k + 1), np.linspace(0.0, 1.0, k + 1), indexing="ij")
    p = np.stack([(u - 0.5) * width, (v - 0.5) * length, np.full_like(u, z)], -1).reshape(-1, 3)
    n = np.tile([0.0, 0.0, sign], (p.shape[0], 1))
    return p, n, np.stack([u, v], -1).reshape(-1, 2), _grid(k, k)


def _cube(size: float):
    """Six faces of a ``size`` cube about the origin, each a :func:`_flat` grid turned outward."""
    parts = []
    for axis in "XYZ":
        for sign in (1.0, -1.0):
            p, n, uv, f = _flat(size, size, sign * 0.5 * size, sign)
            parts.append((_to_axis(p, axis), _to_axis(n, axis), uv + 2 * len(parts), f))
    return _concat(parts)


def _concat(parts):
    offsets = np.cumsum([0] + [p[0].shape[0] for p in parts])
    return (np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]),
            np.concatenate([p[2] for p in parts]),
            np.concatenate([p[3] + o for p, o in zip(parts, offsets[:-1])]))


def _positive(value, name: str, where: str, allow_zero: bool = False) -> float:
    value = float(value)
    if not math.isfinite(value) or value < 0.0 or (value == 0.0 and not allow_zero):
        raise InputError(f"{name} = {value!r}: must be a positive finite number", where)
    return value


def _shape(prim, when, where: str):
    """``(positions, normals, uvs, faces)`` about local +Z, and the axis to turn +Z to."""
    from pxr import UsdGeom

    kind = prim.GetTypeName()
    schema = getattr(UsdGeom, kind)(prim)
    get = lambda name: _positive(prim.GetAttribute(name).Get(when), name, where)  # noqa: E731
    axis = str(schema.GetAxisAttr().Get(when)) if kind not in ("Cube", "Sphere") else "Z"
    if kind == "Cube":
        return _cube(get("size")), axis
    if kind == "Sphere":
        return _revolve([_sphere_profile(get("radius"), np.linspace(np.pi, 0.0, RINGS + 1))]), axis
    if kind == "Plane":
        w, length = get("width"), get("length")
        parts = [_flat(w, length) if axis == "Z" else _flat(length, w)]
        if schema.GetDoubleSidedAttr().Get(when):
            p, n, uv, f = parts[0]
            parts.append((p, -n, uv + 2.0, f[:, ::-1]))
        return _concat(parts), axis
    r = get("radius")
    h = _positive(schema.GetHeightAttr().Get(when), "height", where, allow_zero=kind == "Capsule")
    if kind == "Cylinder":
        side = (np.full(FLAT_DIVISIONS + 1, r), np.linspace(-0.5 * h, 0.5 * h, FLAT_DIVISIONS + 1),
                np.ones(FLAT_DIVISIONS + 1), np.zeros(FLAT_DIVISIONS + 1))
        return _revolve([_disc(r, -0.5 * h, -1.0), side, _disc(r, 0.5 * h, 1.0)]), axis
    if kind == "Cone":
        t = np.linspace(0.0, 1.0, FLAT_DIVISIONS + 1)
        slope = math.hypot(h, r)
        side = (r * (1.0 - t), -0.5 * h + h * t, np.full_like(t, h / slope), np.full_like(t, r / slope))
        return _revolve([_disc(r, -0.5 * h, -1.0), side]), axis
    half = RINGS // 2
    low = _sphere_profile(r, np.linspace(np.pi, 0.5 * np.pi, half + 1), -0.5 * h)
    high = _sphere_profile(r, np.linspace(0.5 * np.pi, 0.0, half + 1), 0.5 * h)
    return _revolve([tuple(np.concatenate([a, b]) for a, b in zip(low, high))]), axis


def gprim_mesh(prim, time=None):
    """One implicit gprim (a type in :data:`TYPES`) as a :class:`sgbake.io.meshes.Mesh` in the
    prim's own frame (no transform: the reader applies the local-to-world matrix), at ``time``.

    Raises
    ------
    InputError
        A size, radius, height, width or length that is not a positive finite number (a capsule's
        height may be 0: a sphere), or an unsupported type.
    """
    from pxr import Usd

    from sgbake.io.meshes import Mesh, validate_mesh

    when = Usd.TimeCode.Default() if time is None else time
    where = f"{prim.GetStage().GetRootLayer().realPath}:{prim.GetPath()}"
    if not is_supported(prim):
        raise InputError(f"{prim.GetTypeName() or 'a typeless prim'} is not an implicit gprim sgbake reads", where)
    (positions, normals, uvs, faces), axis = _shape(prim, when, where)
    positions, normals = _to_axis(positions, axis), _to_axis(normals, axis)
    normals = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    faces = _oriented(positions, faces.astype(np.int64), normals)
    used = np.unique(faces)
    remap = np.full(positions.shape[0], -1, np.int64)
    remap[used] = np.arange(used.size)
    positions, normals, uvs, faces = positions[used], normals[used], uvs[used], remap[faces]
    validate_mesh(positions, faces, where, uvs)
    return Mesh(positions, faces, normals, uvs, name=str(prim.GetPath()), source=where, normals_from_source=True)
