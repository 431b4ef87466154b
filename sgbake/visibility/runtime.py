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
from sgbake.sphere import direction_to_octahedral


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
