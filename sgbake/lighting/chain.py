"""The prefiltered chain on disk, and its Python reader (the twin of ``sgPrefiltered`` in GLSL).

Layout ``cube-mip-strip`` (one RGB float EXR): level m is a cube map of ``S_m = S_0 >> m`` texels
a side, stored as a ``6 S_m x S_m`` strip (faces ``+X -X +Y -Y +Z -Z`` left to right, each face
``[t][s]`` with row ``t = 0`` at the top, the orientation of :func:`sgbake.sphere.cube_directions`)
at rows ``sgbake:levelOffsets[m]`` of an image ``6 S_0`` wide and ``sum S_m`` high; the rest of
each row is 0. An engine uploads level m as mip m of one cube map texture.

Header: ``sgbake:content = "prefiltered-radiance"``, ``sgbake:layout = "cube-mip-strip"``,
``sgbake:levelSharpness``, ``sgbake:levelSizes``, ``sgbake:levelOffsets``, ``sgbake:faceOrder``,
``sgbake:source`` and ``sgbake:parameters`` (JSON), besides ``sgbake:formatVersion``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sgbake import sphere
from sgbake.errors import AssetError

CONTENT = "prefiltered-radiance"
LAYOUT = "cube-mip-strip"


def pack_levels(levels):
    """Pack cube levels ``[(6, S_m, S_m, 3)]`` into the strip image; returns image and offsets."""
    s0 = levels[0].shape[1]
    height = sum(lv.shape[1] for lv in levels)
    img = np.zeros((height, 6 * s0, 3), np.float32)
    offsets = []
    y = 0
    for lv in levels:
        s = lv.shape[1]
        offsets.append(y)
        for f in range(6):
            img[y:y + s, f * s:(f + 1) * s] = lv[f]
        y += s
    return img, offsets


def unpack_levels(image, sizes, offsets):
    """Inverse of :func:`pack_levels`."""
    out = []
    for s, y in zip(sizes, offsets):
        out.append(np.stack([image[y:y + s, f * s:(f + 1) * s] for f in range(6)]))
    return out


def write_prefiltered(path, chain, *, source: str = "", parameters: dict | None = None):
    """Write a :class:`~sgbake.lighting.prefilter.PrefilteredChain` as an EXR (atomic)."""
    from sgbake.io.images import write_exr

    img, offsets = pack_levels(chain.levels)
    attrs = {
        "sgbake:content": CONTENT,
        "sgbake:layout": LAYOUT,
        "sgbake:levelSharpness": [float(e) for e in chain.sharpness],
        "sgbake:levelSizes": [int(s) for s in chain.sizes],
        "sgbake:levelOffsets": [int(o) for o in offsets],
        "sgbake:faceOrder": "+X -X +Y -Y +Z -Z",
        # The map's file name only: an absolute path would tie the asset to one machine's folders
        # and break relocation (docs/relocation.md).
        "sgbake:source": Path(str(source)).name if source else "",
        "sgbake:parameters": dict(parameters or {}),
    }
    # RLE: the strip's empty row ends are most of what compresses (float32 radiance barely does);
    # measured on a base-512 chain (37.6 MB raw): zip 23.9 MB in 1.87 s, rle 25.4 MB in 0.44 s,
    # piz 20.4 MB in 2.97 s (docs/decisions/220)
    return write_exr(path, img, attrs, compression="rle")


class PrefilteredEnvironment:
    """A prefiltered chain read back: ``.sharpness`` (levels) and ``.sample(directions, eta)``.

    ``sample`` does what the runtime's ``sgPrefiltered`` does: bilinear filtering inside a level
    with seamless cube-map filtering across face edges (a tap past an edge is the texel of the
    neighbouring face that holds the tap's direction; at a cube corner, where one of the four taps
    has no texel, it is the mean of the other three, as OpenGL's seamless filtering allows), and
    linear interpolation between the two levels that bracket ``eta`` in ``log(eta)``, clamped to
    the end levels outside the chain's range.
    """

    def __init__(self, levels, sharpness, attributes=None, path=None):
        self.levels = [np.asarray(lv, np.float64) for lv in levels]
        self.sharpness = np.asarray(sharpness, np.float64)
        self.attributes = dict(attributes or {})
        self.path = path

    @property
    def sizes(self):
        return [lv.shape[1] for lv in self.levels]

    def level_coordinate(self, sharpness):
        """Fractional level index of each sharpness (0 = level 0), clamped to the chain."""
        le = np.log(np.maximum(np.asarray(sharpness, np.float64), 1e-30))
        ls = np.log(self.sharpness)
        if ls.size == 1:
            return np.zeros_like(le)
        # levels are decreasing in sharpness: interpolate on the reversed (increasing) table
        idx = np.interp(le, ls[::-1], np.arange(ls.size)[::-1].astype(np.float64))
        return idx

    def sample_level(self, m: int, directions):
        """Seamless bilinear lookup of level ``m`` at ``directions (N, 3)``: ``(N, 3)``."""
        return _seamless_bilinear(self.levels[m], np.asarray(directions, np.float64).reshape(-1, 3))

    def sample(self, directions, sharpness):
        """``P(xi, eta)`` at ``directions (N, 3)`` and ``sharpness`` (scalar or ``(N,)``): RGB."""
        d = np.asarray(directions, np.float64).reshape(-1, 3)
        eta = np.broadcast_to(np.asarray(sharpness, np.float64), d.shape[:1])
        x = self.level_coordinate(eta)
        m0 = np.clip(np.floor(x).astype(int), 0, len(self.levels) - 1)
        m1 = np.minimum(m0 + 1, len(self.levels) - 1)
        t = np.clip(x - m0, 0.0, 1.0)[:, None]
        out = np.zeros((d.shape[0], 3))
        for m in np.unique(np.concatenate([m0, m1])):
            sel0, sel1 = m0 == m, m1 == m
            if sel0.any():
                out[sel0] += (1.0 - t[sel0]) * self.sample_level(m, d[sel0])
            if sel1.any():
                out[sel1] += t[sel1] * self.sample_level(m, d[sel1])
        return out


def load_prefiltered(path) -> PrefilteredEnvironment:
    """Read a prefiltered chain EXR written by sgbake; :class:`AssetError` if it is not one."""
    from sgbake.usd.assets import read_image

    img, attrs = read_image(path)  # through USD's asset resolver (a usdz member too)
    path = Path(path)
    if attrs.get("sgbake:content") != CONTENT or attrs.get("sgbake:layout") != LAYOUT:
        raise AssetError(f"not an sgbake prefiltered chain (content {attrs.get('sgbake:content')!r}, "
                         f"layout {attrs.get('sgbake:layout')!r})", path)
    try:
        sizes = [int(s) for s in attrs["sgbake:levelSizes"]]
        offsets = [int(o) for o in attrs["sgbake:levelOffsets"]]
        sharp = [float(e) for e in attrs["sgbake:levelSharpness"]]
    except (KeyError, TypeError, ValueError) as exc:
        raise AssetError(f"prefiltered chain header incomplete: {exc}", path) from None
    if not (len(sizes) == len(offsets) == len(sharp)) or img.shape[0] < sum(sizes):
        raise AssetError("prefiltered chain header does not match the image size", path)
    return PrefilteredEnvironment(unpack_levels(img[..., :3], sizes, offsets), sharp, attrs, path)


# --------------------------------------------------------------------------------------------
# seamless bilinear cube filtering
# --------------------------------------------------------------------------------------------

_TABLE = np.array(sphere._CUBE_TABLE)  # (6, 6): ma, ms, sa, ss, ta, ts


def _texel_direction(face, i, j, size):
    """Direction through the centre of texel ``(i, j)`` of ``face``, extended past the face."""
    sc = 2.0 * (i + 0.5) / size - 1.0
    tc = 2.0 * (j + 0.5) / size - 1.0
    row = _TABLE[face]
    v = np.zeros(face.shape + (3,))
    n = np.arange(face.size)
    v[n, row[:, 0]] = row[:, 1]
    v[n, row[:, 2]] = row[:, 3] * sc
    v[n, row[:, 4]] = row[:, 5] * tc
    return v


def _seamless_bilinear(level, dirs):
    size = level.shape[1]
    face, s, t = sphere.direction_to_cube(dirs)
    x = s * size - 0.5
    y = t * size - 0.5
    i0 = np.floor(x).astype(np.int64)
    j0 = np.floor(y).astype(np.int64)
    fx = x - i0
    fy = y - j0
    taps = []
    valid = []
    for dj in (0, 1):
        for di in (0, 1):
            i, j = i0 + di, j0 + dj
            out_i = (i < 0) | (i >= size)
            out_j = (j < 0) | (j >= size)
            corner = out_i & out_j
            val = np.zeros((dirs.shape[0], 3))
            inside = ~(out_i | out_j)
            val[inside] = level[face[inside], j[inside], i[inside]]
            edge = (out_i ^ out_j)
            if edge.any():
                v = _texel_direction(face[edge], i[edge], j[edge], size)
                f2, s2, t2 = sphere.direction_to_cube(v)
                ii = np.clip(np.floor(s2 * size).astype(np.int64), 0, size - 1)
                jj = np.clip(np.floor(t2 * size).astype(np.int64), 0, size - 1)
                val[edge] = level[f2, jj, ii]
            taps.append(val)
            valid.append(~corner)
    taps = np.stack(taps)            # (4, N, 3)
    valid = np.stack(valid)          # (4, N)
    if not valid.all():
        mean3 = (taps * valid[..., None]).sum(axis=0) / np.maximum(valid.sum(axis=0), 1)[:, None]
        taps = np.where(valid[..., None], taps, mean3[None])
    w = np.stack([(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy])[..., None]
    return (w * taps).sum(axis=0)


__all__ = ["write_prefiltered", "load_prefiltered", "PrefilteredEnvironment"]
