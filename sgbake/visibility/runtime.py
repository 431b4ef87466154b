"""Python twins of ``runtime_glsl/sgbake/visibility.glsl`` (same names, snake_case).

They work on what the GPU sees: the atlas as normalized values ``code / (2^bits - 1)`` (an R8 /
R16 UNORM texture) and the layout numbers of the EXR header, and they repeat the GLSL arithmetic
step by step (float64 here, float32 there), so the parity tests compare like with like.
:class:`sgbake.visibility.asset.VisibilityAsset` gives the same values from dequantized tiles.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from sgbake.sg import halfspace_fraction
from sgbake.sphere import direction_to_octahedral, orthonormal_basis

#: Lobes broader than this sharpness are integrated over :data:`LOBE_TAPS` directions of the lobe
#: (:func:`lobe_visible_fraction`); sharper ones read the SSDF at the axis alone.
TAP_SHARPNESS = 50.0
#: Directions per broad lobe.
LOBE_TAPS = 32
#: Angle (radians) of the two extra reads that give a narrow lobe's SSDF gradient
#: (:func:`lobe_visible_part`; ``SGBAKE_SSDF_GRADIENT_STEP``): about half a texel of an Rs 16 map.
GRADIENT_STEP = 0.1
_INV_GOLDEN = 0.5 * (5.0 ** 0.5 - 1.0)


@dataclasses.dataclass(frozen=True)
class SsdfLayout:
    """Twin of the GLSL struct ``SgSsdfLayout``."""

    tile_size: int
    gutter: int
    stored_resolution: int
    tiles_per_row: int
    dequantize: tuple

    @classmethod
    def from_attributes(cls, attrs: dict) -> "SsdfLayout":
        """From an asset's EXR header."""
        return cls(int(attrs["sgbake:tileSize"]), int(attrs["sgbake:gutter"]),
                   int(attrs["sgbake:storedResolution"]), int(attrs["sgbake:tilesPerRow"]),
                   tuple(float(x) for x in attrs["sgbake:dequantize"]))


def ssdf_fetch(atlas, layout: SsdfLayout, tile, x, y):
    """Dequantized texel ``(x, y)`` of tiles ``tile`` (all arrays broadcast): radians."""
    tile = np.asarray(tile, np.int64)
    col = tile % layout.tiles_per_row
    row = tile // layout.tiles_per_row
    value = np.asarray(atlas)[row * layout.tile_size + y, col * layout.tile_size + x]
    return value * layout.dequantize[0] + layout.dequantize[1]


def ssdf_lookup(atlas, layout: SsdfLayout, tile, axis):
    """Bilinear signed distance of tiles at directions ``axis (..., 3)``: radians."""
    u, v = direction_to_octahedral(axis)
    x = u * layout.stored_resolution - 0.5 + layout.gutter
    y = v * layout.stored_resolution - 0.5 + layout.gutter
    x0f, y0f = np.floor(x), np.floor(y)
    fx, fy = x - x0f, y - y0f
    last = layout.tile_size - 1
    x0 = np.clip(x0f.astype(np.int64), 0, last)
    y0 = np.clip(y0f.astype(np.int64), 0, last)
    x1, y1 = np.clip(x0 + 1, 0, last), np.clip(y0 + 1, 0, last)
    a = ssdf_fetch(atlas, layout, tile, x0, y0) * (1 - fx) + ssdf_fetch(atlas, layout, tile, x1, y0) * fx
    b = ssdf_fetch(atlas, layout, tile, x0, y1) * (1 - fx) + ssdf_fetch(atlas, layout, tile, x1, y1) * fx
    return a * (1 - fy) + b * fy


def ssdf_vertex(atlas, layout, ids, barycentrics, axis):
    """Vertex domain: barycentric blend of the three vertices' distances. ``ids (..., 3)``."""
    ids = np.asarray(ids, np.int64)
    bary = np.asarray(barycentrics, np.float64)
    return sum(bary[..., k] * ssdf_lookup(atlas, layout, ids[..., k], axis) for k in range(3))


def ssdf_texel(atlas, layout, lightmap_size, lightmap_uv, axis):
    """Texel domain: bilinear over the four lightmap texels around ``lightmap_uv (..., 2)``."""
    size = np.asarray(lightmap_size, np.int64)
    uv = np.asarray(lightmap_uv, np.float64)
    x = uv * size - 0.5
    x0f = np.floor(x)
    f = np.clip(x - x0f, 0.0, 1.0)
    i0 = np.clip(x0f.astype(np.int64), 0, size - 1)
    i1 = np.clip(x0f.astype(np.int64) + 1, 0, size - 1)

    def at(ix, iy):
        return ssdf_lookup(atlas, layout, iy * size[0] + ix, axis)

    a = at(i0[..., 0], i0[..., 1]) * (1 - f[..., 0]) + at(i1[..., 0], i0[..., 1]) * f[..., 0]
    b = at(i0[..., 0], i1[..., 1]) * (1 - f[..., 0]) + at(i1[..., 0], i1[..., 1]) * f[..., 0]
    return a * (1 - f[..., 1]) + b * f[..., 1]


def ssdf_volume(atlas, layout, dims, box_lower, box_upper, position, axis):
    """Volume domain: trilinear over the eight probes around ``position (..., 3)``."""
    dims = np.asarray(dims, np.int64)
    lo, hi = np.asarray(box_lower, np.float64), np.asarray(box_upper, np.float64)
    extent = np.maximum(hi - lo, 1e-30)
    g = np.clip((np.asarray(position, np.float64) - lo) / extent * (dims - 1), 0.0, dims - 1)
    i0 = np.minimum(np.floor(g).astype(np.int64), np.maximum(dims - 2, 0))
    f = g - i0
    d = 0.0
    for c in range(8):
        off = np.array([c & 1, (c >> 1) & 1, (c >> 2) & 1])
        i = np.minimum(i0 + off, dims - 1)
        w = np.prod(np.where(off == 1, f, 1.0 - f), axis=-1)
        d = d + w * ssdf_lookup(atlas, layout, i[..., 0] + dims[0] * (i[..., 1] + dims[1] * i[..., 2]), axis)
    return d


def ssdf_with_horizon(d, normal, axis):
    """``min(d, asin(n . axis))``: a volume's distance joined with the point's own horizon."""
    c = np.clip(np.sum(np.asarray(normal, np.float64) * np.asarray(axis, np.float64), axis=-1), -1.0, 1.0)
    return np.minimum(d, np.arcsin(c))


def ssdf_visible_fraction(sharpness, d):
    """``∫ G V / ∫ G`` of a normalized lobe whose SSDF at its axis is ``d``: ``halfspace_fraction``."""
    return halfspace_fraction(sharpness, d)


def lobe_taps(axis, sharpness, count: int = LOBE_TAPS):
    """``count`` equal-weight directions of the normalized lobe: ``(..., count, 3)``.

    Tap ``i`` sits at the polar quantile ``xi = (i + 0.5) / count`` of the lobe's density
    (``1 - cos theta = -log1p(xi expm1(-2 eta)) / eta``) and at the golden-angle azimuth
    ``2 pi frac(i / golden)`` about ``sgbake.sphere.orthonormal_basis(axis)``. Twin of
    ``sgSsdfLobeTap``.
    """
    axis = np.asarray(axis, np.float64)
    eta = np.maximum(np.asarray(sharpness, np.float64), 1e-6)[..., None]
    i = np.arange(count, dtype=np.float64)
    xi = (i + 0.5) / count
    one_minus_cos = np.clip(-np.log1p(xi * np.expm1(-2.0 * eta)) / eta, 0.0, 2.0)
    sin_t = np.sqrt(np.maximum(one_minus_cos * (2.0 - one_minus_cos), 0.0))
    phi = 2.0 * np.pi * np.mod(i * _INV_GOLDEN, 1.0)
    t, b = orthonormal_basis(axis)
    return (sin_t[..., None] * (np.cos(phi)[:, None] * t[..., None, :] + np.sin(phi)[:, None] * b[..., None, :])
            + (1.0 - one_minus_cos)[..., None] * axis[..., None, :])


def lobe_visible_fraction(distance, axis, sharpness, normal=None, *, taps: int = LOBE_TAPS,
                          tap_sharpness: float = TAP_SHARPNESS):
    """``∫ G V / ∫ G`` of normalized lobes from a signed-distance lookup, the runtime's estimator.

    ``distance(directions)`` returns the (interpolated) SSDF at directions ``(..., 3)``; it is
    called with ``axis (..., 3)`` and with the taps ``(..., taps, 3)``, so it must broadcast a
    trailing tap axis (callers pass their sample indices with a ``[..., None]``). ``normal
    (..., 3)``: the shading point's normal, None where there is none (free probes).

    * sharpness >= ``tap_sharpness``: ``T(eta, SSDF(axis))`` (``halfspace_fraction``: the boundary
      near a narrow lobe is close to a great circle);
    * broader lobes, where one great circle cannot follow the boundary (an occluder smaller than
      the lobe, a corner): the SSDF at the :func:`lobe_taps` ``w_k``, each standing for
      ``1 / taps`` of the lobe's mass, a lobe about ``taps`` times narrower:
      ``mean_k T(taps eta, SSDF(w_k))``. With a normal, the horizon, known exactly, is taken out
      of the quadrature: ``T(eta, H(axis)) + mean_k [T(taps eta, SSDF(w_k)) - T(taps eta, H(w_k))]``
      (``H(w) = asin(n . w)``), clamped to ``[0, T(eta, H(axis))]``; so a lobe that only the horizon
      cuts gets the closed form, and the taps carry only what geometry occludes.

    Mean absolute error against ray-traced ``∫ G V`` on benchmarks/visibility.py's scenes at
    R = 32, Rs = 16, 8 bits, sharpness 2..2000: 0.010 (bumpy) and 0.006 (plane-box) at samples
    (docs/visibility.md, "Accuracy"; docs/decisions/069-broad-lobe-taps.md).
    """
    return _lobe_visibility(distance, axis, sharpness, normal, taps, tap_sharpness, bend=False)[1]


def lobe_visible_part(distance, axis, sharpness, normal=None, *, taps: int = LOBE_TAPS,
                      tap_sharpness: float = TAP_SHARPNESS, step: float = GRADIENT_STEP):
    """The visible part of normalized lobes: ``(mean direction (..., 3), fraction (...))``.

    The fraction is :func:`lobe_visible_fraction`'s. The direction is where the runtime looks the
    light up instead of the axis (bent lookup, docs/method.md): the mean direction of the part
    of the lobe that the SSDF says is visible.

    * sharpness >= ``tap_sharpness``: :func:`bend_axis` from the SSDF at the axis and its forward
      differences ``step`` radians along the axis's :func:`~sgbake.sphere.orthonormal_basis`
      (two more reads);
    * broader lobes: the :func:`lobe_taps` weighted by their own fractions
      ``T(taps eta, SSDF(w_k))`` (no more reads);

    a lobe with nothing visible keeps its axis. Twin of ``sgSsdf*VisiblePart``; measured effect
    on the images: docs/decisions/064-bent-lookup.md.
    """
    return _lobe_visibility(distance, axis, sharpness, normal, taps, tap_sharpness, bend=True, step=step)


def bend_axis(axis, sharpness, d, grad_t, grad_b, t, b):
    """Mean direction of a narrow lobe's visible part in the great-circle model (twin of
    ``sgSsdfBend``): ``(..., 3)``.

    The boundary lies at signed distance ``d`` from the axis, ``(grad_t, grad_b)`` is the
    distance's gradient in the basis ``(t, b)``, pointing away from the occluder. In the lobe's
    tangent plane (a Gaussian of variance ``1 / eta``), the visible half-plane's centroid lies
    ``sigma phi(z) / Phi(z)`` along the gradient (the mean of a normal variable truncated below
    ``-d``), ``z = d / sigma``; ``phi / Phi = sqrt(2 / pi) / erfcx(-z / sqrt 2)``, finite at any
    depth of occlusion. The turn is at most ``pi / 2`` and scales with ``min(|grad|, 1)`` (an
    SSDF's gradient is a unit vector except where it saturates). ``z >= 6`` does not turn
    (``phi / Phi < 7e-9``); no gradient (below 1e-4) keeps the axis.
    """
    from scipy.special import erfcx

    axis = np.asarray(axis, np.float64)
    eta = np.maximum(np.asarray(sharpness, np.float64), 1e-6)
    g = np.hypot(grad_t, grad_b)
    sigma = 1.0 / np.sqrt(eta)
    z = np.clip(np.asarray(d, np.float64), -0.5 * np.pi, 0.5 * np.pi) / sigma
    lam = np.where(z < 6.0, np.sqrt(2.0 / np.pi) / erfcx(-np.minimum(z, 6.0) / np.sqrt(2.0)), 0.0)
    turn = np.minimum(sigma * lam, 0.5 * np.pi) * np.minimum(g, 1.0)
    safe = np.where(g < 1e-4, 1.0, g)
    towards = (np.asarray(grad_t)[..., None] * t + np.asarray(grad_b)[..., None] * b) / safe[..., None]
    bent = np.cos(turn)[..., None] * axis + np.sin(turn)[..., None] * towards
    bent = bent / np.linalg.norm(bent, axis=-1, keepdims=True)
    return np.where((g < 1e-4)[..., None], axis, bent)


def _lobe_visibility(distance, axis, sharpness, normal, taps, tap_sharpness, *, bend, step=GRADIENT_STEP):
    axis = np.asarray(axis, np.float64)
    eta = np.asarray(sharpness, np.float64)
    eta, _ = np.broadcast_arrays(eta, axis[..., 0])
    d0 = distance(axis)
    single = halfspace_fraction(eta, d0)
    broad = eta < tap_sharpness
    mean_axis = axis
    if bend and not np.all(broad):  # broad lobes take the taps' mean below
        t, b = orthonormal_basis(axis)
        dt = distance(np.cos(step) * axis + np.sin(step) * t)
        db = distance(np.cos(step) * axis + np.sin(step) * b)
        mean_axis = bend_axis(axis, eta, d0, (dt - d0) / step, (db - d0) / step, t, b)
    if not np.any(broad):
        return mean_axis, single
    dirs = lobe_taps(axis, eta, taps)
    sub = taps * eta[..., None]
    fractions = halfspace_fraction(sub, distance(dirs))
    tapped = fractions.mean(axis=-1)
    if normal is not None:
        n = np.asarray(normal, np.float64)
        horizon = halfspace_fraction(eta, _asin_dot(n, axis))
        corrected = horizon + tapped - halfspace_fraction(sub, _asin_dot(n[..., None, :], dirs)).mean(axis=-1)
        # zero normals (uncovered lightmap texels, probes) have no horizon: plain taps there
        tapped = np.where(np.sum(n * n, axis=-1) > 0.25, np.clip(corrected, 0.0, horizon), tapped)
    if bend:
        total = np.sum(fractions[..., None] * dirs, axis=-2)
        length = np.linalg.norm(total, axis=-1, keepdims=True)
        tap_axis = np.where(length > 1e-6, total / np.maximum(length, 1e-300), axis)
        mean_axis = np.where(broad[..., None], tap_axis, mean_axis)
    return mean_axis, np.where(broad, tapped, single)


def _asin_dot(n, w):
    return np.arcsin(np.clip(np.sum(n * w, axis=-1), -1.0, 1.0))


def _vertex_distance(atlas, layout, ids, barycentrics, axis):
    ids = np.asarray(ids, np.int64)
    bary = np.asarray(barycentrics, np.float64)

    def distance(dirs):
        extra = dirs.ndim - np.asarray(axis).ndim
        i = ids.reshape(ids.shape[:-1] + (1,) * extra + ids.shape[-1:])
        b = bary.reshape(bary.shape[:-1] + (1,) * extra + bary.shape[-1:])
        return ssdf_vertex(atlas, layout, i, b, dirs)

    return distance


def _texel_distance(atlas, layout, lightmap_size, lightmap_uv, axis):
    uv = np.asarray(lightmap_uv, np.float64)

    def distance(dirs):
        extra = dirs.ndim - np.asarray(axis).ndim
        return ssdf_texel(atlas, layout, lightmap_size, uv.reshape(uv.shape[:-1] + (1,) * extra + (2,)), dirs)

    return distance


def _volume_distance(atlas, layout, dims, box_lower, box_upper, position, normal, axis):
    p = np.asarray(position, np.float64)
    n = np.asarray(normal, np.float64)

    def distance(dirs):
        extra = dirs.ndim - np.asarray(axis).ndim
        shape = p.shape[:-1] + (1,) * extra + (3,)
        d = ssdf_volume(atlas, layout, dims, box_lower, box_upper, np.broadcast_to(p.reshape(shape), dirs.shape), dirs)
        return ssdf_with_horizon(d, n.reshape(shape), dirs)

    return distance


def ssdf_vertex_visible_fraction(atlas, layout, ids, barycentrics, normal, axis, sharpness):
    """Vertex domain: visible fraction at a point of a triangle with shading normal ``normal``
    (twin of ``sgSsdfVertexVisibleFraction``): :func:`lobe_visible_fraction` over
    :func:`ssdf_vertex`."""
    return lobe_visible_fraction(_vertex_distance(atlas, layout, ids, barycentrics, axis), axis, sharpness, normal)


def ssdf_vertex_visible_part(atlas, layout, ids, barycentrics, normal, axis, sharpness):
    """Vertex domain: :func:`lobe_visible_part` over :func:`ssdf_vertex` (twin of
    ``sgSsdfVertexVisiblePart``)."""
    return lobe_visible_part(_vertex_distance(atlas, layout, ids, barycentrics, axis), axis, sharpness, normal)


def ssdf_texel_visible_fraction(atlas, layout, lightmap_size, lightmap_uv, normal, axis, sharpness):
    """Texel domain: visible fraction at lightmap coordinates with shading normal ``normal``
    (twin of ``sgSsdfTexelVisibleFraction``)."""
    return lobe_visible_fraction(_texel_distance(atlas, layout, lightmap_size, lightmap_uv, axis), axis, sharpness,
                                 normal)


def ssdf_texel_visible_part(atlas, layout, lightmap_size, lightmap_uv, normal, axis, sharpness):
    """Texel domain: :func:`lobe_visible_part` (twin of ``sgSsdfTexelVisiblePart``)."""
    return lobe_visible_part(_texel_distance(atlas, layout, lightmap_size, lightmap_uv, axis), axis, sharpness,
                             normal)


def ssdf_volume_visible_fraction(atlas, layout, dims, box_lower, box_upper, position, normal, axis, sharpness):
    """Volume domain: visible fraction at a point with normal ``normal`` (the point's horizon
    joins every direction read, :func:`ssdf_with_horizon`); twin of ``sgSsdfVolumeVisibleFraction``."""
    return lobe_visible_fraction(_volume_distance(atlas, layout, dims, box_lower, box_upper, position, normal, axis),
                                 axis, sharpness, normal)


def ssdf_volume_visible_part(atlas, layout, dims, box_lower, box_upper, position, normal, axis, sharpness):
    """Volume domain: :func:`lobe_visible_part` (twin of ``sgSsdfVolumeVisiblePart``)."""
    return lobe_visible_part(_volume_distance(atlas, layout, dims, box_lower, box_upper, position, normal, axis),
                             axis, sharpness, normal)


def scene_share(scene_fraction, normal, axis, sharpness):
    """A moving receiver's share of its lobe that the static scene leaves visible: the static
    scene's probe-volume fraction (read with the horizon) divided by the horizon's own fraction
    ``T(eta, asin(n . axis))``, clamped to [0, 1]; 1 where the horizon leaves under 1e-6 of the
    lobe. It multiplies the receiver's local-frame SSDF, which holds the horizon already
    (docs/decisions/091-dynamic-receivers.md: 0.021 mean, 0.083 p95 error on moving rigid
    receivers). Twin of ``sgSsdfSceneShare``."""
    n = np.asarray(normal, np.float64)
    a = np.asarray(axis, np.float64)
    horizon = halfspace_fraction(sharpness, np.arcsin(np.clip(np.sum(n * a, axis=-1), -1.0, 1.0)))
    share = np.clip(np.asarray(scene_fraction, np.float64) / np.maximum(horizon, 1e-6), 0.0, 1.0)
    return np.where(horizon > 1e-6, share, 1.0)
