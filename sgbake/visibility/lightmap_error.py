"""The texel domain's lightmap side, chosen by the measured error of its bilinear interpolation.

A lightmap stores visibility at texel centres, and the renderer reads it bilinearly between them
(:func:`sgbake.visibility.runtime.ssdf_texel`). Where the visible sky changes fast across a
surface (a room lit through one opening: every wall's view of the opening changes along it) a
coarse lightmap smooths that change away, whatever each texel stores. This module measures that
loss directly and doubles the side until it is small:

1. at side ``S`` the covered texels' samples (:func:`sgbake.visibility.texel.texel_samples`)
   and :data:`PROBES` random points of the surface (area-weighted, seeded, with their lightmap
   UVs) are traced with :data:`MEASURE_RAYS` cosine-distributed directions each (Embree rays, the
   bake's ray offset);
2. each point gets :data:`TEST_LIGHTS` irradiance terms: the cosine-weighted visible fraction
   (uniform sky) and the visible irradiance under six broad lobes along the axes (sharpness
   :data:`TEST_SHARPNESS`), so that a change in *which* part of the sky is seen counts too;
3. the texel terms are dilated as the SSDF is (:func:`sgbake.visibility.texel.expand_lightmap`)
   and read bilinearly at the probes' UVs; the error is the relative RMS of (read - traced) over
   probes and terms, after dropping the worst :data:`TRIM` of the probes (see :func:`trimmed_error`).

The side starts at :func:`sgbake.visibility.texel.default_lightmap_size` and doubles while the
error exceeds :data:`ERROR_BOUND`, up to :func:`largest_side`. Measured (decision 210): the
Cornell box 7.8 / 3.3 % at 32 / 64 (its image against the Monte Carlo reference 7.6 / 4.0 % on
pedestrian_overpass); the ``diffuse``, ``studio`` and ``spheres`` examples' meshes 0.4-1.1 % at
their defaults, which they keep.

The measure uses a fixed direction set in each point's tangent frame, so two points with the same
normal see the sky through the same directions: the difference between them is the geometry's,
not sampling noise. Its quadrature error (256 directions) is at most 0.013 of the visible fraction
beside a wall (against the view factor of an infinite strip) and 0.01 for the lobe terms under an
open sky (tests/visibility/test_lightmap_error.py); its cost is the rays of at most about
``4 PROBES`` texels and the probes (:func:`texels_read`), whatever the side.
"""

from __future__ import annotations

import numpy as np

from sgbake.sphere import orthonormal_basis

#: Largest relative RMS interpolation error a chosen lightmap side may keep: the issue's image
#: tolerance (5 %). Halving it would take the Cornell box from 64^2 to 128^2 (four times the rays)
#: for an image 4.0 -> 3.75 % off its reference (decision 210).
ERROR_BOUND = 0.05
#: Cosine-distributed directions per measured point.
MEASURE_RAYS = 256
#: Random surface points the lightmap is read at.
PROBES = 512
#: Share of the probes with the largest squared errors left out of the error (see :func:`trimmed_error`).
TRIM = 0.01
#: The six axis lobes' sharpness (about 40 degrees wide) and the number of terms per point.
TEST_SHARPNESS = 4.0
TEST_LIGHTS = 7
#: No side is measured or chosen above this one (65 536 texels, 16 M rays of the measure).
MAX_SIDE = 256
#: Points traced per block (bounds the measure's memory: 4096 x 256 rays at a time).
BLOCK = 4096

_AXES = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], np.float64)
_GOLDEN = (1.0 + 5.0 ** 0.5) / 2.0


def cosine_directions(n: int = MEASURE_RAYS) -> np.ndarray:
    """``(n, 3)`` directions of the +Z hemisphere with density ``cos(theta) / pi``: a Fibonacci
    spiral on the unit disk (radius ``sqrt((i + 0.5) / n)``, golden-angle azimuths) lifted onto
    the hemisphere (Malley's method, Pharr et al., PBR 4th ed., sec. A.5.3). Every direction has
    the same weight ``1 / n`` in a cosine-weighted mean."""
    i = np.arange(n, dtype=np.float64) + 0.5
    r = np.sqrt(i / n)
    phi = 2.0 * np.pi * np.mod(i / _GOLDEN, 1.0)
    return np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(np.maximum(1.0 - r * r, 0.0))], axis=1)


def irradiance_terms(rays, positions, normals, *, n: int = MEASURE_RAYS, threads=None) -> np.ndarray:
    """``(S, TEST_LIGHTS)`` float64 visible irradiance terms at points with normals ``(S, 3)``.

    Term 0 is the cosine-weighted visible fraction ``∫ V cos / π``; term ``1 + a`` is
    ``∫ V G_a cos / π`` for the unit-amplitude lobe ``G_a`` of sharpness :data:`TEST_SHARPNESS`
    along axis ``a`` of ``±X, ±Y, ±Z`` (both in [0, 1]). Rays start ``rays.epsilon`` along the
    normal, as the bake's do (:mod:`sgbake.visibility.trace`).
    """
    positions = np.asarray(positions, np.float64)
    normals = np.asarray(normals, np.float64)
    local = cosine_directions(n)
    out = np.zeros((len(positions), TEST_LIGHTS))
    for lo in range(0, len(positions), BLOCK):
        p, nrm = positions[lo:lo + BLOCK], normals[lo:lo + BLOCK]
        t, b = orthonormal_basis(nrm)
        d = (local[None, :, 0:1] * t[:, None] + local[None, :, 1:2] * b[:, None]
             + local[None, :, 2:3] * nrm[:, None])  # (s, n, 3)
        origins = np.repeat(p + rays.epsilon * nrm, n, axis=0)
        visible = ~rays.occluded(origins, d.reshape(-1, 3), threads=threads).reshape(len(p), n)
        out[lo:lo + BLOCK, 0] = visible.mean(axis=1)
        # exp(eta (a.w - 1)) in the stable form -eta |w - a|^2 / 2 (no cancellation in 1 - cos
        # near the axis: docs/numerics.md)
        lobes = np.exp(-0.5 * TEST_SHARPNESS * np.sum((d[:, :, None, :] - _AXES) ** 2, axis=-1))  # (s, n, 6)
        out[lo:lo + BLOCK, 1:] = np.einsum("sn,sna->sa", visible, lobes) / n
    return out


def surface_probes(mesh, extras, count: int = PROBES, seed: int = 0):
    """``count`` random points of the mesh, area-weighted (uniform barycentrics by the square-root
    warp, Pharr et al., PBR 4th ed., sec. A.5.5), each with its interpolated normal and lightmap UV:
    ``(positions (P, 3), normals (P, 3), uvs (P, 2))``. ``extras`` are the
    :func:`sgbake.visibility.texel.texel_samples` extras (``uv_faces``, ``uv_vertex``, ``uvs``)."""
    faces = np.asarray(extras["uv_faces"], np.int64)
    corner = np.asarray(extras["uv_vertex"], np.int64)[faces]  # (F, 3) the mesh's vertex ids
    p = np.asarray(mesh.positions, np.float64)[corner]
    area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    rng = np.random.default_rng(seed)
    total = float(area.sum())
    # a mesh of zero area (every triangle degenerate) draws its faces uniformly: no NaN weights
    face = rng.choice(len(faces), size=count, p=area / total if total > 0 else None)
    s, r = np.sqrt(rng.random(count)), rng.random(count)
    bary = np.stack([1.0 - s, s * (1.0 - r), s * r], axis=1)
    positions = np.einsum("pk,pkj->pj", bary, p[face])
    normals = np.einsum("pk,pkj->pj", bary, np.asarray(mesh.normals, np.float64)[corner[face]])
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)
    uvs = np.einsum("pk,pkj->pj", bary, np.asarray(extras["uvs"], np.float64)[faces[face]])
    return positions, normals, uvs


def bilinear_lightmap(grid, size: int, uv) -> np.ndarray:
    """Read a ``size``-square lightmap ``grid (size*size, Q)`` (sample ``y size + x``) bilinearly
    at ``uv (P, 2)``: texel centres at ``(x + 0.5) / size``, indices clamped at the border — the
    runtime's texel lookup (:func:`sgbake.visibility.runtime.ssdf_texel`). Returns ``(P, Q)``."""
    grid = np.asarray(grid, np.float64)
    x = np.asarray(uv, np.float64) * size - 0.5
    x0 = np.floor(x)
    f = np.clip(x - x0, 0.0, 1.0)
    i0 = np.clip(x0.astype(np.int64), 0, size - 1)
    i1 = np.clip(x0.astype(np.int64) + 1, 0, size - 1)
    fx, fy = f[:, :1], f[:, 1:]
    top = grid[i0[:, 1] * size + i0[:, 0]] * (1.0 - fx) + grid[i0[:, 1] * size + i1[:, 0]] * fx
    bottom = grid[i1[:, 1] * size + i0[:, 0]] * (1.0 - fx) + grid[i1[:, 1] * size + i1[:, 0]] * fx
    return top * (1.0 - fy) + bottom * fy


def trimmed_error(read, traced, trim: float = TRIM) -> float:
    """Relative RMS of ``read - traced`` (both ``(P, Q)``) over the probes, leaving out the
    ``trim`` share of probes with the largest squared error.

    Why trimmed: a probe within the ray offset of a surface it touches (a torus resting on a
    floor) starts its rays under that surface and reads the sky as open, against fully occluded
    texels around it: on the ``studio`` example 5 of 1024 probes each erred by 1.0 and set the
    torus's error to 11 % at every side, 32^2 to 128^2. Such contact points are hidden in any
    image. The worst 1 % leaves them out and keeps any error spread over the surface.
    """
    read, traced = np.asarray(read, np.float64), np.asarray(traced, np.float64)
    sq = np.sum((read - traced) ** 2, axis=1)
    keep = np.argsort(sq, kind="stable")[: max(1, len(sq) - int(np.floor(trim * len(sq))))]
    total = float(np.sum(traced[keep] ** 2))
    return float(np.sqrt(np.sum(sq[keep]) / total)) if total > 0 else 0.0


def _grow(mask):
    """``mask`` (H, W) grown by one texel to its 8 neighbours (no wrap-around)."""
    padded = np.pad(mask, 1)
    h, w = mask.shape
    return np.any([padded[1 + dy:1 + dy + h, 1 + dx:1 + dx + w] for dy in (-1, 0, 1) for dx in (-1, 0, 1)], axis=0)


def texels_read(extras, size: int, uv) -> np.ndarray:
    """Which covered texels (``(S,)`` bool, in the order of ``extras["texel"]``) decide the
    bilinear reads at ``uv (P, 2)``: the four texels around each read, and for a read texel
    that is uncovered (filled by :func:`sgbake.visibility.texel.expand_lightmap`'s dilation,
    whose pass ``r`` averages the 8 neighbours filled before it) the covered texels within ``r``
    texels of it. Only these are traced, so the measure costs at most about ``4 P`` texels' rays
    whatever the side; the other texels' terms are left 0 and reach no read."""
    texel = np.asarray(extras["texel"], np.int64)
    covered = np.zeros((size, size), bool)
    covered[texel[:, 1], texel[:, 0]] = True
    x0 = np.floor(np.asarray(uv, np.float64) * size - 0.5).astype(np.int64)
    read = np.zeros((size, size), bool)
    for dx in (0, 1):
        for dy in (0, 1):
            read[np.clip(x0[:, 1] + dy, 0, size - 1), np.clip(x0[:, 0] + dx, 0, size - 1)] = True
    # the dilation's passes, without values: pass r fills the texels r steps from a covered one
    pending, filled, steps = read & ~covered, covered.copy(), 0
    while (pending & ~filled).any() and steps < 64:  # expand_lightmap's 64 passes
        filled, steps = _grow(filled), steps + 1
    reach = read & ~covered
    for _ in range(steps):
        reach = _grow(reach)
    needed = (read | reach) & covered
    return needed[texel[:, 1], texel[:, 0]]


def interpolation_error(rays, mesh, size: int, *, threads=None, probes: int = PROBES, seed: int = 0):
    """The bilinear lightmap's measured error at side ``size`` (module docstring) and the
    samples there: ``(error, (positions, normals, extras))`` as
    :func:`sgbake.visibility.texel.texel_samples` returns them."""
    from sgbake.visibility.texel import expand_lightmap, texel_samples

    positions, normals, extras = texel_samples(mesh, size)
    p, n, uv = surface_probes(mesh, extras, probes, seed)
    need = texels_read(extras, size, uv)
    texel_terms = np.zeros((len(positions), TEST_LIGHTS))
    texel_terms[need] = irradiance_terms(rays, positions[need], normals[need], threads=threads)
    grid, _, _, _ = expand_lightmap(texel_terms.astype(np.float32), positions, normals, extras)
    error = trimmed_error(bilinear_lightmap(grid, size, uv), irradiance_terms(rays, p, n, threads=threads))
    return error, (positions, normals, extras)


def largest_side(start: int) -> int:
    """The largest side the search may reach from ``start``: four times it (16 times the
    texels and rays), at most :data:`MAX_SIDE`; ``start`` itself when that is already above."""
    return start if start >= MAX_SIDE else min(4 * start, MAX_SIDE)


def choose_lightmap(rays, mesh, *, bound: float = ERROR_BOUND, threads=None):
    """Texel samples at the smallest side from the default whose measured interpolation error is
    at most ``bound`` (doubling; :func:`largest_side` caps it).

    Returns ``(positions, normals, extras, report)`` — the first three as
    :func:`sgbake.visibility.texel.texel_samples` gives them at the chosen side, ``report``
    ``{"lightmap_errors": {side: error}, "lightmap_choice": text}``. A mesh whose default is above
    :data:`MAX_SIDE` keeps it unmeasured (the measure would cost a large share of its bake).
    """
    from sgbake.visibility.texel import default_lightmap_size, texel_samples

    side = default_lightmap_size(mesh.face_count)
    if side > MAX_SIDE:
        samples = texel_samples(mesh, side)
        why = f"default {side}^2 (above {MAX_SIDE}: not measured)"
        return (*samples, {"lightmap_errors": {}, "lightmap_choice": why})
    errors, last = {}, largest_side(side)
    while True:
        error, samples = interpolation_error(rays, mesh, side, threads=threads)
        errors[side] = error
        if error <= bound or side >= last:
            break
        side *= 2
    why = (f"{side}^2: interpolation error {error:.3f} <= {bound:.3f}" if error <= bound
           else f"{side}^2: interpolation error {error:.3f} above {bound:.3f} at the largest side searched")
    return (*samples, {"lightmap_errors": {int(k): float(v) for k, v in errors.items()}, "lightmap_choice": why})
