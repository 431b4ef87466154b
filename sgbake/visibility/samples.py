"""Sample points of the three domains: vertices, lightmap texels, probe grids.

Each function returns ``positions (S, 3)`` and ``normals (S, 3)`` (float64; ``None`` normals for
probes, which have no horizon) plus the domain's extras for the asset's sidecar file.
"""

from __future__ import annotations

import numpy as np

from sgbake.errors import UsageError
from sgbake.sphere import fibonacci_directions

#: Rays per probe for the inside-geometry test: a probe is inside when more than half of them hit
#: a back face first. 64 Fibonacci directions (about 0.2 sr each) are enough for closed shells;
#: a probe in a gap thinner than the spacing of the directions can be misjudged.
INSIDE_RAYS = 64

#: How near a surface (in units of the scene's ray offset ``epsilon``) a probe counts as lying on
#: it, and how far in front of it such a probe is put (:func:`_off_surfaces`).
SURFACE_REACH = 4.0
SURFACE_STANDOFF = 8.0


def vertex_samples(mesh):
    """Every vertex of a cleaned mesh, with its normal."""
    return np.asarray(mesh.positions, np.float64), np.asarray(mesh.normals, np.float64), {}


def default_volume_dims(box, probes: int = 512):
    """Grid dimensions with about ``probes`` probes, spaced alike on every axis (>= 2 per axis).

    An axis shorter than the spacing (a flat or thin box: a floor alone) gets 2 probes, and the
    spacing is taken again from the other axes with the budget left to them, so the grid stays
    within a small factor of ``probes`` (at most about 2.5 per axis from rounding up) instead of
    growing as the inverse of the thin axis's extent. A box whose every axis is longer than the
    spacing gets the grid of the plain rule ``spacing = (volume / probes)^(1/3)``."""
    extent = np.maximum(np.asarray(box[1], float) - np.asarray(box[0], float), 1e-12)
    wide = np.ones(3, bool)
    for _ in range(3):
        budget = probes / 2.0 ** int((~wide).sum())
        spacing = (np.prod(extent[wide]) / max(budget, 1.0)) ** (1.0 / int(wide.sum()))
        still = wide & (extent >= spacing)
        if still.sum() == wide.sum() or not still.any():
            break
        wide = still
    dims = np.maximum(2, np.round(extent / spacing).astype(np.int64) + 1)
    return np.where(wide, dims, 2)


def volume_samples(scene, box=None, dims=None, *, threads=None):
    """A probe grid over ``box`` (default: the scene bounds), probes inside geometry moved out
    and probes lying on a surface moved in front of it.

    Probes sit on the grid nodes ``lo + (hi - lo) * i / (n - 1)`` (corners included), so trilinear
    interpolation covers the whole box. A probe counts as inside geometry when more than half of
    :data:`INSIDE_RAYS` rays first hit a back face; it is then moved just past the nearest
    back face it saw (``2 epsilon`` beyond the hit, along that ray) and tested again; one that is
    still inside keeps its place and is flagged 2 (moved ones: 1). A probe then within
    ``SURFACE_REACH epsilon`` of a surface (the bottom layer of a grid over a floor) moves to
    ``SURFACE_STANDOFF epsilon`` in front of it along its front-face normal (flagged 3): on the
    surface itself each ray's ``epsilon`` start along its own direction put the rays that cross the
    surface on its far side, so such a probe read the floor under it as open (measured: 0 % of the
    lower hemisphere blocked on a 6 m floor, against 100 % just above it), and everything that
    interpolates it (an instance or a moving prim standing on the floor) lost part of the floor's
    shadow (downward lobes 0.02-0.3 m above a floor, probes 0.4 m apart: mean visible fraction
    0.91 against the ray-traced 0.02; now within 0.004; tests/visibility/test_bake.py).

    Returns
    -------
    positions : ndarray (S, 3)
    normals : None
    extras : dict with ``box``, ``dims``, ``flags``
    """
    if box is None:
        box = np.stack([scene.lower, scene.upper])
    box = np.asarray(box, np.float64).reshape(2, 3)
    if not np.isfinite(box).all() or (box[1] < box[0]).any():
        raise UsageError(f"volume box must be finite with lower <= upper, got {box.tolist()}")
    dims = default_volume_dims(box) if dims is None else np.asarray(dims, np.int64).reshape(3)
    if (dims < 1).any() or np.prod(dims) > 4_000_000:
        raise UsageError(f"volume dims must be >= 1 per axis and at most 4M probes, got {dims.tolist()}")
    axes = [np.linspace(box[0, k], box[1, k], int(dims[k])) if dims[k] > 1 else
            np.array([0.5 * (box[0, k] + box[1, k])]) for k in range(3)]
    zz, yy, xx = np.meshgrid(axes[2], axes[1], axes[0], indexing="ij")
    positions = np.stack([xx.ravel(), yy.ravel(), zz.ravel()], axis=1)  # index ix + nx (iy + ny iz)
    flags = np.zeros(len(positions), np.int8)
    inside, exit_point = _inside(scene, positions, threads)
    if inside.any():
        moved = positions.copy()
        moved[inside] = exit_point[inside]
        still, _ = _inside(scene, moved[inside], threads)
        idx = np.flatnonzero(inside)
        ok = idx[~still]
        positions[ok] = moved[ok]
        flags[ok] = 1
        flags[idx[still]] = 2
    before = positions.copy()
    moved = _off_surfaces(scene, positions, threads)
    sealed = np.zeros(len(positions), bool)
    sealed[moved] = _sealed(scene, positions[moved], threads)
    positions[sealed] = before[sealed]  # moved into a closed space (under a box resting there): kept
    flags[moved & ~sealed & (flags == 0)] = 3
    return positions, None, {"box": box, "dims": dims, "flags": flags}


def _sealed(scene, positions, threads) -> np.ndarray:
    """Per probe: does every one of :data:`INSIDE_RAYS` rays from it hit something? A probe on
    the floor inside a box resting there is moved by :func:`_off_surfaces` into the box, where
    nothing is visible; read by trilinear interpolation it darkened the floor around the box
    (the `diffuse` example's volume domain 0.133 -> 0.200 of the reference), so such a probe
    keeps its place, where its rays crossing the floor still see out."""
    dirs = fibonacci_directions(INSIDE_RAYS)
    origins = np.repeat(positions, INSIDE_RAYS, axis=0) + np.tile(dirs, (len(positions), 1)) * scene.epsilon
    geom, _, _ = scene.first_hit(origins, np.tile(dirs, (len(positions), 1)), threads=threads)
    return (geom >= 0).reshape(len(positions), INSIDE_RAYS).all(axis=1)


def _off_surfaces(scene, positions, threads, passes: int = 2):
    """Move, in place, each probe within ``SURFACE_REACH epsilon`` of a surface to
    ``SURFACE_STANDOFF epsilon`` in front of it (along the nearest such face's front normal);
    two passes, for a probe in a corner of two faces. Returns which probes moved, ``(S,)`` bool.

    The nearness test casts :data:`INSIDE_RAYS` segments through the probe, from ``reach`` behind
    it to ``reach`` ahead: a face within ``reach`` of the probe along a segment is hit."""
    dirs = fibonacci_directions(INSIDE_RAYS)
    reach, standoff = SURFACE_REACH * scene.epsilon, SURFACE_STANDOFF * scene.epsilon
    moved = np.zeros(len(positions), bool)
    todo = np.arange(len(positions))
    for _ in range(passes):
        if not len(todo):
            break
        p = positions[todo]
        origins = np.repeat(p, INSIDE_RAYS, axis=0) - np.tile(dirs, (len(p), 1)) * reach
        d = np.tile(dirs, (len(p), 1))
        geom, prim, dist = scene.first_hit(origins, d, threads=threads)
        near = (geom >= 0) & (dist <= 2.0 * reach)
        normal = np.zeros((len(geom), 3))
        for g, fn in enumerate(scene.face_normals):
            m = near & (geom == g)
            normal[m] = fn[prim[m]]
        length = np.linalg.norm(normal, axis=1)
        near &= length > 0.0
        normal[near] /= length[near, None]
        gap = np.where(near, np.abs(dist - reach), np.inf).reshape(len(p), INSIDE_RAYS)
        hit = np.isfinite(gap).any(axis=1)
        if not hit.any():
            break
        k = np.argmin(gap, axis=1)
        rows = np.flatnonzero(hit)
        pick = rows * INSIDE_RAYS + k[rows]
        n = normal[pick]
        point = origins[pick] + d[pick] * dist[pick, None]
        ahead = np.einsum("ij,ij->i", p[rows] - point, n)  # signed distance in front of the face
        positions[todo[rows]] = p[rows] + n * (standoff - ahead)[:, None]
        moved[todo[rows]] = True
        todo = todo[rows]
    return moved


def _inside(scene, positions, threads):
    """Per probe: inside geometry? and the point just beyond its nearest back-face hit."""
    dirs = fibonacci_directions(INSIDE_RAYS)
    n = len(positions)
    origins = np.repeat(positions, INSIDE_RAYS, axis=0)
    d = np.tile(dirs, (n, 1))
    geom, prim, dist = scene.first_hit(origins, d, threads=threads)
    back = np.zeros(len(geom), bool)
    hitm = geom >= 0
    for g, fn in enumerate(scene.face_normals):
        m = hitm & (geom == g)
        back[m] = np.einsum("ij,ij->i", fn[prim[m]], d[m]) > 0.0
    back = back.reshape(n, INSIDE_RAYS)
    dist = np.where(back, dist.reshape(n, INSIDE_RAYS), np.inf)
    inside = back.sum(axis=1) * 2 > INSIDE_RAYS
    k = np.argmin(dist, axis=1)
    best = dist[np.arange(n), k]
    best = np.where(np.isfinite(best), best, 0.0)
    exit_point = positions + dirs[k] * (best + 2.0 * scene.epsilon)[:, None]
    return inside, exit_point
