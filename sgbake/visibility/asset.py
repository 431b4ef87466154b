"""The SSDF asset: one EXR atlas of octahedral tiles plus a sidecar ``.npz`` of sample data.

Layout (recorded in the EXR header, ``sgbake:layout``; written down in docs/visibility.md):

* every sample ``s`` (vertex id, lightmap texel ``y * W + x``, or probe ``ix + nx (iy + ny iz)``) owns
  one square tile of ``T = Rs + 2 g`` texels; tile ``s`` sits at column ``s % tilesPerRow``, row
  ``s // tilesPerRow`` of the atlas (pixel origin ``(col T, row T)``, row 0 at the top of the file,
  i.e. the first row uploaded to a GL texture);
* inside a tile, texel ``(g + i, g + j)`` holds the SSDF at the centre of octahedral texel ``(i, j)``
  (u = (i + 0.5)/Rs, v = (j + 0.5)/Rs, +Z at the centre of the square), the ``g`` gutter texels
  repeat the texels across the octahedral fold so a bilinear fetch never leaves the tile;
* one channel ``ssdf`` holds quantization codes ``k`` in ``[0, 2^bits - 1]`` (integers, stored exactly:
  as half for 8 bits, as float for 16 bits); ``d = k / (2^bits - 1) * scale + bias`` radians, with
  ``sgbake:dequantize = [scale, bias]`` (an engine uploads ``k / (2^bits - 1)`` as R8 / R16 UNORM and
  passes ``scale, bias`` as uniforms).

The sidecar ``<name>.samples.npz`` (named by ``sgbake:samplesFile``) holds ``positions (S, 3)`` and
``normals (S, 3)`` float32 (normals zero for probes) and the domain's extras: vertex: nothing more;
volume: ``box (2, 3)``, ``dims (3,)``, ``flags (S,)`` (0 fine, 1 moved out of geometry, 2 inside);
texel: ``lightmap_size (2,)``, ``texel (S, 2)`` int, ``covered (S,)`` bool, ``uvs (V, 2)`` (the
lightmap UV of every vertex of the mesh used), ``uv_source`` (``"mesh"`` or ``"xatlas"``); a
lightmap atlas shared by several meshes (:mod:`sgbake.visibility.atlas`) adds ``region_rects``,
``region_uvs`` and ``region_faces`` (:func:`sgbake.visibility.texel.region_extras` reads one
region) and the header ``sgbake:regions``.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from sgbake.errors import AssetError, InputError
from sgbake.io.atomic import atomic_path

CONTENT = "ssdf"
#: Widest atlas written (GL_MAX_TEXTURE_SIZE is at least 16384 on GL 4.5 hardware and llvmpipe).
MAX_WIDTH = 16384


def atlas_shape(sample_count: int, tile: int):
    """``(tiles_per_row, rows)`` of a near-square atlas no wider than :data:`MAX_WIDTH`."""
    per_row = max(1, min(int(np.ceil(np.sqrt(sample_count))), MAX_WIDTH // tile))
    rows = int(np.ceil(sample_count / per_row))
    return per_row, rows


def pack_atlas(tiles):
    """Tiles ``(S, T, T)`` -> atlas ``(rows T, per_row T)`` (unused slots 0) and ``per_row``."""
    s, t, _ = tiles.shape
    per_row, rows = atlas_shape(s, t)
    padded = np.zeros((rows * per_row, t, t), tiles.dtype)
    padded[:s] = tiles
    atlas = padded.reshape(rows, per_row, t, t).transpose(0, 2, 1, 3).reshape(rows * t, per_row * t)
    return atlas, per_row


def unpack_atlas(atlas, sample_count: int, tile: int, per_row: int):
    """Inverse of :func:`pack_atlas`: ``(S, T, T)``."""
    rows = atlas.shape[0] // tile
    tiles = atlas[:rows * tile, :per_row * tile].reshape(rows, tile, per_row, tile).transpose(0, 2, 1, 3)
    return tiles.reshape(rows * per_row, tile, tile)[:sample_count]


def write_asset(path, codes_tiles, attributes: dict, samples: dict, *, bits: int):
    """Write the EXR atlas and its ``.samples.npz`` sidecar (both atomically).

    Returns ``(exr_path, npz_path, bytes_on_disk)``.
    """
    from sgbake.io.images import write_exr

    path = Path(path)
    npz_path = path.with_name(path.name.replace(".exr", "") + ".samples.npz")
    atlas, per_row = pack_atlas(codes_tiles)
    attrs = dict(attributes)
    attrs["sgbake:content"] = CONTENT
    attrs["sgbake:tilesPerRow"] = int(per_row)
    attrs["sgbake:samplesFile"] = npz_path.name
    # 8-bit codes are integers <= 255, exact in half; 16-bit codes need float32.
    # piz (lossless wavelet): on the bunny's atlas 8.8 MB in 0.87 s, against zip's 9.6 MB in 1.6 s
    # The sidecar is written first under its temporary name and renamed only after the atlas is
    # in place: a failure of either (a full disk) leaves the previous pair, or none, never half.
    with atomic_path(npz_path) as tmp:
        tmp.write_bytes(_npz_bytes(samples))
        write_exr(path, atlas[..., None], attrs, half=(bits <= 11), channel_names=("ssdf",),
                  compression="piz")
    return path, npz_path, path.stat().st_size + npz_path.stat().st_size


def _npz_bytes(arrays: dict) -> bytes:
    """An ``.npz`` (readable by ``numpy.load``) whose bytes depend only on the arrays.

    ``numpy.savez_compressed`` stamps every zip member with the time it was written, so two bakes
    of the same inputs would differ; here every member gets the zip epoch (1980-01-01) instead.
    Integer arrays are deflated; float arrays are stored: positions and normals shrink by 11 %
    under deflate and cost 0.03 s of the bunny's bake to compress (0.001 s stored).
    """
    import zipfile

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for name, value in arrays.items():
            value = np.asanyarray(value)
            member = io.BytesIO()
            np.lib.format.write_array(member, value, allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_STORED if value.dtype.kind == "f" else zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            zf.writestr(info, member.getvalue())
    return buf.getvalue()


class VisibilityAsset:
    """A loaded SSDF asset (see :func:`sgbake.visibility.load`).

    Attributes
    ----------
    domain : str
    positions, normals : ndarray of shape (S, 3), float64
    tiles : ndarray of shape (S, T, T), float64
        Dequantized signed distances (radians), with gutters.
    attributes : dict
        The EXR header.
    extras : dict
        Domain-specific sidecar arrays (``box``, ``dims``, ``flags``, ``texel``, ...).
    """

    def __init__(self, path, attributes, tiles, samples):
        self.path = Path(path)
        self.attributes = attributes
        self.domain = attributes["sgbake:domain"]
        self.resolution = int(attributes["sgbake:resolution"])
        self.stored_resolution = int(attributes["sgbake:storedResolution"])
        self.gutter = int(attributes["sgbake:gutter"])
        self.bits = int(attributes["sgbake:quantization"])
        self.max_distance = float(attributes["sgbake:maxDistance"])
        self.tiles = tiles
        self.positions = np.asarray(samples["positions"], np.float64)
        self.normals = np.asarray(samples["normals"], np.float64)
        self.extras = {k: samples[k] for k in samples if k not in ("positions", "normals")}

    @property
    def sample_count(self) -> int:
        return int(self.positions.shape[0])

    def signed_distance(self, index, axis):
        """Bilinear SSDF of samples ``index (...)`` at unit directions ``axis (..., 3)``: radians."""
        from sgbake.visibility.ssdf import tile_bilinear

        index = np.asarray(index, np.int64)
        if index.size and (index.min() < 0 or index.max() >= self.sample_count):
            from sgbake.errors import UsageError

            raise UsageError(f"sample index out of range [0, {self.sample_count})")
        return tile_bilinear(self.tiles, index, axis, self.stored_resolution, self.gutter)

    def visible_fraction(self, index, axis, sharpness):
        """``∫ G V / ∫ G`` for normalized lobes ``(axis (..., 3), sharpness (...))`` at samples.

        The runtime's estimator, ``sgbake.visibility.runtime.lobe_visible_fraction``:
        ``halfspace_fraction(sharpness, SSDF(axis))`` for lobes of sharpness >= 50, the mean of
        ``halfspace_fraction`` over 32 taps of the lobe for broader ones (docs/method.md,
        "Visibility"; docs/decisions/069-broad-lobe-taps.md). Measured against ray-traced ``∫ G V``
        for sharpness 2..2000 at the defaults (R = 32, Rs = 16, 8 bits) on the scenes of benchmarks/visibility.py: mean
        absolute error 0.006-0.010 at samples (table in docs/visibility.md).
        """
        from sgbake.visibility.runtime import lobe_visible_fraction

        return lobe_visible_fraction(*self._lobe_reads(index, axis, sharpness))

    def _lobe_reads(self, index, axis, sharpness):
        """``(distance(dirs), axis, sharpness, normal)`` for the runtime's estimators at samples."""
        index = np.asarray(index, np.int64)
        axis = np.asarray(axis, np.float64)
        normal = self.normals[index] if self.domain != "volume" else None

        def distance(dirs):
            return self.signed_distance(index.reshape(index.shape + (1,) * (dirs.ndim - axis.ndim)), dirs)

        return distance, axis, sharpness, normal

    def visible_part(self, index, axis, sharpness):
        """The visible part of normalized lobes at samples: ``(mean direction (..., 3),
        fraction (...))``, the runtime's bent lookup (``sgbake.visibility.runtime.lobe_visible_part``;
        the fraction is :meth:`visible_fraction`'s)."""
        from sgbake.visibility.runtime import lobe_visible_part

        return lobe_visible_part(*self._lobe_reads(index, axis, sharpness))

    # -- lightmaps ----------------------------------------------------------------------------
    def signed_distance_uv(self, uv, axis):
        """Texel domain: SSDF at lightmap coordinates ``uv (..., 2)``, bilinear over the four
        texels around it (twin of ``sgSsdfTexel``)."""
        if self.domain != "texel":
            from sgbake.errors import UsageError

            raise UsageError(f"signed_distance_uv needs a texel asset, this one is {self.domain!r}")
        size = np.asarray(self.extras["lightmap_size"], np.int64)
        x = np.asarray(uv, np.float64) * size - 0.5
        x0f = np.floor(x)
        f = np.clip(x - x0f, 0.0, 1.0)
        i0 = np.clip(x0f.astype(np.int64), 0, size - 1)
        i1 = np.clip(x0f.astype(np.int64) + 1, 0, size - 1)

        def at(ix, iy):
            return self.signed_distance(iy * size[0] + ix, axis)

        a = at(i0[..., 0], i0[..., 1]) * (1 - f[..., 0]) + at(i1[..., 0], i0[..., 1]) * f[..., 0]
        b = at(i0[..., 0], i1[..., 1]) * (1 - f[..., 0]) + at(i1[..., 0], i1[..., 1]) * f[..., 0]
        return a * (1 - f[..., 1]) + b * f[..., 1]

    def visible_fraction_uv(self, uv, axis, sharpness, normals=None):
        """Texel domain: visible fraction at lightmap coordinates (bilinear SSDF, then the
        estimator of :meth:`visible_fraction`; ``normals``, the shading normals, take the
        horizon out of the broad lobes' quadrature: pass them where known)."""
        from sgbake.visibility.runtime import lobe_visible_fraction

        uv = np.asarray(uv, np.float64)
        axis = np.asarray(axis, np.float64)
        return lobe_visible_fraction(
            lambda dirs: self.signed_distance_uv(uv.reshape(uv.shape[:-1] + (1,) * (dirs.ndim - axis.ndim) + (2,)), dirs),
            axis, sharpness, normals)

    # -- volumes ------------------------------------------------------------------------------
    def _grid(self):
        if self.domain != "volume":
            from sgbake.errors import UsageError

            raise UsageError(f"visible_fraction_at needs a volume asset, this one is {self.domain!r}")
        box = np.asarray(self.extras["box"], np.float64)
        dims = np.asarray(self.extras["dims"], np.int64)
        return box, dims

    def signed_distance_at(self, positions, axis, normals=None):
        """SSDF at arbitrary points of a volume: trilinear over the 8 surrounding probes.

        With ``normals``, the point's own horizon joins in as ``min(d, asin(n . axis))`` (the
        signed distance of the intersection of the two visible sets, exact when the nearer boundary
        is the horizon). Measured on a plane with a box, probes 0.4-0.5 apart, sharpness 2..200:
        visible-fraction error mean 0.034, p95 0.12 between probes (parallax), mean 0.015 at the
        probes (tests/visibility/test_bake.py).
        """
        box, dims = self._grid()
        p = np.asarray(positions, np.float64)
        axis = np.asarray(axis, np.float64)
        g = (p - box[0]) / np.where(box[1] > box[0], box[1] - box[0], 1.0) * (dims - 1)
        g = np.clip(g, 0.0, dims - 1)
        i0 = np.minimum(np.floor(g).astype(np.int64), np.maximum(dims - 2, 0))
        f = g - i0
        d = np.zeros(p.shape[:-1])
        for corner in range(8):
            off = np.array([(corner >> 0) & 1, (corner >> 1) & 1, (corner >> 2) & 1])
            idx3 = np.minimum(i0 + off, dims - 1)
            w = np.prod(np.where(off == 1, f, 1.0 - f), axis=-1)
            index = idx3[..., 0] + dims[0] * (idx3[..., 1] + dims[1] * idx3[..., 2])
            d = d + w * self.signed_distance(index, np.broadcast_to(axis, p.shape))
        if normals is not None:
            n = np.asarray(normals, np.float64)
            d = np.minimum(d, np.arcsin(np.clip(np.sum(n * axis, axis=-1), -1.0, 1.0)))
        return d

    def visible_fraction_at(self, positions, normals, axis, sharpness):
        """Visible fraction at arbitrary points of a volume (trilinear SSDF joined with the
        point's horizon at every direction read, then the estimator of :meth:`visible_fraction`);
        ``normals`` None: no horizon."""
        from sgbake.visibility.runtime import lobe_visible_fraction

        p = np.asarray(positions, np.float64)
        axis = np.asarray(axis, np.float64)
        n = None if normals is None else np.asarray(normals, np.float64)

        def distance(dirs):
            shape = p.shape[:-1] + (1,) * (dirs.ndim - axis.ndim) + (3,)
            return self.signed_distance_at(np.broadcast_to(p.reshape(shape), dirs.shape), dirs,
                                           None if n is None else np.broadcast_to(n.reshape(shape), dirs.shape))

        return lobe_visible_fraction(distance, axis, sharpness, n)


def read_asset(path) -> VisibilityAsset:
    """Read an asset written by :func:`write_asset`; checks the header against the contract."""
    from sgbake.usd import assets
    from sgbake.visibility.ssdf import dequantize

    # Through USD's asset resolver: a plain file, or a member of a usdz package (sgbake.usd.assets).
    pixels, attrs = assets.read_image(path)
    path = Path(path)
    if attrs.get("sgbake:content") != CONTENT:
        raise AssetError(f"not an SSDF asset (sgbake:content = {attrs.get('sgbake:content')!r})", path)
    needed = ("sgbake:domain", "sgbake:resolution", "sgbake:storedResolution", "sgbake:tileSize",
              "sgbake:gutter", "sgbake:quantization", "sgbake:maxDistance", "sgbake:sampleCount",
              "sgbake:tilesPerRow", "sgbake:samplesFile")
    missing = [k for k in needed if k not in attrs]
    if missing:
        raise AssetError(f"SSDF header lacks {', '.join(missing)}", path)
    npz = assets.sibling(path, Path(str(attrs["sgbake:samplesFile"])).name)
    if not assets.exists(npz):
        raise InputError(f"sample file {Path(npz).name} next to it is missing", path)
    samples = assets.load_npz(npz)
    tile = int(attrs["sgbake:tileSize"])
    count = int(attrs["sgbake:sampleCount"])
    codes = unpack_atlas(pixels[..., 0], count, tile, int(attrs["sgbake:tilesPerRow"]))
    if codes.shape[0] != count:
        raise AssetError(f"atlas holds {codes.shape[0]} tiles, header says {count}", path)
    tiles = dequantize(codes, int(attrs["sgbake:quantization"]), float(attrs["sgbake:maxDistance"]))
    if samples["positions"].shape[0] != count:
        raise AssetError(f"sample file has {samples['positions'].shape[0]} samples, header says {count}", npz)
    return VisibilityAsset(path, attrs, tiles, samples)


def layout_text(domain: str) -> str:
    """The one-line layout description written to ``sgbake:layout``."""
    index = {"vertex": "vertex id", "texel": "lightmap texel y*width+x",
             "volume": "probe ix+nx*(iy+ny*iz)"}[domain]
    return (f"tile s = {index} at column s % tilesPerRow, row s // tilesPerRow (row 0 = first row); "
            "tile = storedResolution + 2*gutter texels; inner texel (i,j) = equal-area octahedral "
            "texel centre ((i+0.5)/Rs, (j+0.5)/Rs), +Z at the centre; gutter = octahedral fold; "
            "value d = code/(2^quantization-1)*dequantize[0] + dequantize[1] radians, "
            "positive = visible")


__all__ = ["VisibilityAsset", "read_asset", "write_asset", "pack_atlas", "unpack_atlas",
           "atlas_shape", "layout_text"]
