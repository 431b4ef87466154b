"""Environment maps in: lat-long or cube (cross, strip) through OpenImageIO, checked, rotated.

Everything downstream works on a lat-long map in the convention of :mod:`sgbake.sphere`
(OpenEXR / USD DomeLight: ``u = 0.5`` is +Z, ``u = 0.25`` is +X, the top row is +Y).

Cube layouts, recognised by the image's aspect ratio (faces in the OpenGL orientation of
:func:`sgbake.sphere.cube_directions`, ``face[t][s]``, row ``t = 0`` at the top of the image):

* horizontal cross (4:3)::

       .  +Y   .   .
      -X  +Z  +X  -Z
       .  -Y   .   .

* vertical cross (3:4): ``+Y`` / ``-X +Z +X`` / ``-Y`` / ``-Z``, the ``-Z`` face turned 180
  degrees (the usual vertical-cross convention, so that every edge of the unfolded cube meets its
  neighbour);
* horizontal strip (6:1) and vertical strip (1:6): the six faces in OpenGL order
  ``+X -X +Y -Y +Z -Z``, unturned.

With these placements every shared edge of the unfolded cube is continuous (checked in
``tests/lighting/test_environment.py``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np

from sgbake import sphere
from sgbake.errors import InputError, UsageError

#: Lat-long maps are 2:1; cube layouts are told apart from them by aspect ratio.
LAYOUTS = ("latlong", "hcross", "vcross", "hstrip", "vstrip")


@dataclass
class LoadReport:
    """What :func:`load_environment` found and did.

    Attributes
    ----------
    path : str
    layout : str
        One of :data:`LAYOUTS`.
    source_size : tuple of int
        ``(width, height)`` of the file.
    size : tuple of int
        ``(width, height)`` of the lat-long map returned.
    channels : int
        Channels in the file (alpha and beyond are dropped).
    rotate : float
        Degrees about +Y applied.
    sanitized : dict
        ``{"nan": n, "inf": n, "negative": n}`` pixels replaced by 0 (``sanitize=True``).
    """

    path: str
    layout: str
    source_size: tuple
    size: tuple
    channels: int
    rotate: float = 0.0
    sanitized: dict = field(default_factory=lambda: {"nan": 0, "inf": 0, "negative": 0})

    def as_dict(self) -> dict:
        return {"path": self.path, "layout": self.layout, "source_size": list(self.source_size),
                "size": list(self.size), "channels": self.channels, "rotate": self.rotate,
                "sanitized": dict(self.sanitized)}


def detect_layout(width: int, height: int, path=None) -> str:
    """Layout of an environment image from its size; :class:`InputError` if none fits."""
    if width == 2 * height:
        return "latlong"
    if 3 * width == 4 * height:
        return "hcross"
    if 4 * width == 3 * height:
        return "vcross"
    if width == 6 * height:
        return "hstrip"
    if height == 6 * width:
        return "vstrip"
    raise InputError(f"cannot tell the layout of a {width}x{height} image: expected lat-long (2:1), "
                     "cube cross (4:3 or 3:4) or cube strip (6:1 or 1:6)", path)


def cube_faces_from_image(image, layout: str):
    """The six faces ``(6, S, S, C)`` in OpenGL order from a cross or strip image ``(H, W, C)``."""
    h, w = image.shape[:2]
    if layout == "hstrip":
        s = h
        return np.stack([image[:, f * s:(f + 1) * s] for f in range(6)])
    if layout == "vstrip":
        s = w
        return np.stack([image[f * s:(f + 1) * s] for f in range(6)])
    if layout == "hcross":
        s = w // 4
        cell = lambda col, row: image[row * s:(row + 1) * s, col * s:(col + 1) * s]  # noqa: E731
        return np.stack([cell(2, 1), cell(0, 1), cell(1, 0), cell(1, 2), cell(1, 1), cell(3, 1)])
    if layout == "vcross":
        s = w // 3
        cell = lambda col, row: image[row * s:(row + 1) * s, col * s:(col + 1) * s]  # noqa: E731
        return np.stack([cell(2, 1), cell(0, 1), cell(1, 0), cell(1, 2), cell(1, 1),
                         cell(1, 3)[::-1, ::-1]])
    raise UsageError(f"not a cube layout: {layout!r}")


def cube_to_latlong(faces, width: int | None = None):
    """Resample cube faces ``(6, S, S, C)`` to a lat-long map ``(W/2, W, C)``, bilinear per face.

    The default width is ``4 S`` (the same texel density at the equator). Bilinear filtering
    clamps at face edges; the texels of a ``4S x 2S`` lat-long map are as large as the cube's, so
    the edge clamp shifts at most half a texel.
    """
    faces = np.asarray(faces, np.float64)
    s = faces.shape[1]
    width = 4 * s if width is None else int(width)
    dirs = sphere.latlong_directions(width, width // 2)
    face, fs, ft = sphere.direction_to_cube(dirs)
    x = np.clip(fs * s - 0.5, 0.0, s - 1.0)
    y = np.clip(ft * s - 0.5, 0.0, s - 1.0)
    x0 = np.minimum(np.floor(x).astype(np.int64), s - 2 if s > 1 else 0)
    y0 = np.minimum(np.floor(y).astype(np.int64), s - 2 if s > 1 else 0)
    x1, y1 = np.minimum(x0 + 1, s - 1), np.minimum(y0 + 1, s - 1)
    ax, ay = (x - x0)[..., None], (y - y0)[..., None]
    out = ((1 - ax) * (1 - ay) * faces[face, y0, x0] + ax * (1 - ay) * faces[face, y0, x1]
           + (1 - ax) * ay * faces[face, y1, x0] + ax * ay * faces[face, y1, x1])
    return out.astype(np.float32)


def rotate_latlong(latlong, degrees: float):
    """Rotate a lat-long map by ``degrees`` about +Y (right-handed: +Z turns towards +X).

    A rotation about +Y is a shift along ``u`` by ``-degrees / 360``: exact (a roll) when the shift
    is a whole number of texels, else linear interpolation along the row, periodic in ``u``.
    """
    latlong = np.asarray(latlong)
    width = latlong.shape[1]
    shift = -float(degrees) / 360.0 * width  # texels; new[u] = old[u + degrees/360]
    shift = np.mod(shift, width)
    whole = int(np.floor(shift))
    frac = shift - whole
    rolled = np.roll(latlong, whole, axis=1)
    if frac < 1e-9:
        return rolled
    nxt = np.roll(latlong, whole + 1, axis=1)
    return ((1.0 - frac) * rolled.astype(np.float64) + frac * nxt.astype(np.float64)).astype(latlong.dtype)


#: The smallest side of a map sgbake lights with: a 2x1 "map" has two texels for the sphere.
MIN_SIDE = 4

#: File formats that hold display-referred code values, not radiance (OpenImageIO's names).
_INTEGER_FORMATS = ("uint8", "int8", "uint16", "int16")


def _linear_radiance(pixels, fmt: str, attributes: dict, path):
    """An integer (LDR) image decoded from its sRGB code values to linear, with a warning: its
    brightest sources are clipped at 1, so the lighting it gives is dimmer and flatter than the
    scene's. Float images (HDR, EXR, float TIFF) are radiance already and come back unchanged.

    The sRGB decoding is the IEC 61966-2-1 piecewise curve (exact inverse of the encoding: a
    linear segment below 0.04045, a 2.4 power above). A file that declares itself linear
    (``oiio:ColorSpace`` "linear", "Linear" or "scene_linear") is not decoded.
    """
    from sgbake.errors import warn

    if str(fmt) not in _INTEGER_FORMATS:
        return pixels
    space = str(attributes.get("oiio:ColorSpace", "")).lower()
    linear = space in ("linear", "scene_linear", "lin_rec709", "raw")
    if not linear:
        c = np.clip(np.asarray(pixels, np.float64), 0.0, 1.0)
        pixels = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4).astype(np.float32)
    warn(f"an {fmt} image holds display values, not radiance: "
         f"{'taken as linear' if linear else 'decoded from sRGB'}, and its bright sources are clipped at 1 "
         "(light with an HDR map, .hdr or .exr, for true highlights)", path)
    return pixels


def check_lit(pixels, path=None):
    """Flush subnormal pixels to 0 (below float32's smallest normal, 1.2e-38, no fit or
    quadrature is meaningful and nlopt refuses them) and refuse a map with no light left."""
    tiny = np.finfo(np.float32).tiny
    small = pixels < tiny
    if small.any():
        pixels = np.where(small, np.float32(0.0), pixels).astype(np.float32)
    if not (pixels > 0).any():
        raise InputError("the map is black everywhere (no pixel above 1.2e-38): there is no light to bake", path)
    return pixels


def check_finite(pixels, path=None, *, sanitize: bool = False):
    """Reject or replace NaN, Inf and negative pixels.

    Returns
    -------
    pixels : ndarray, the same shape (a copy when anything was replaced)
    counts : dict ``{"nan", "inf", "negative"}``, pixels (not channels) of each kind

    Raises
    ------
    InputError
        Without ``sanitize``, naming the counts and the first bad pixel (row, column).
    """
    nan = np.isnan(pixels)
    inf = np.isinf(pixels)
    neg = pixels < 0  # NaN compares False
    bad_any = nan | inf | neg
    per_pixel = bad_any.any(axis=-1)
    counts = {"nan": int(nan.any(axis=-1).sum()), "inf": int(inf.any(axis=-1).sum()),
              "negative": int(neg.any(axis=-1).sum())}
    if not per_pixel.any():
        return pixels, counts
    if not sanitize:
        row, col = np.argwhere(per_pixel)[0]
        value = pixels[row, col]
        parts = ", ".join(f"{n} {k}" for k, n in counts.items() if n)
        raise InputError(f"{parts} pixel(s); first at row {row}, column {col} "
                         f"(value {np.array2string(value, precision=4, separator=' ')}); "
                         "use --sanitize to replace them with 0", path)
    clean = np.where(bad_any, 0.0, pixels).astype(pixels.dtype)
    return clean, counts


def load_environment(path, rotate: float = 0.0, sanitize: bool = False, *, width: int | None = None):
    """Read an environment map as a float32 lat-long ``(H, 2H, 3)`` and a :class:`LoadReport`.

    Parameters
    ----------
    path : str or Path
        ``.hdr``, ``.exr`` or anything OpenImageIO reads; lat-long or a cube layout (module doc).
    rotate : float
        Degrees about +Y (a dome under any rotation, or with DistantLights folded in:
        :func:`load_framed`).
    sanitize : bool
        Replace NaN, Inf and negative pixels with 0 and count them, instead of failing.
    width : int, optional
        Resample a cube layout to this lat-long width (default ``4 S``).

    Raises
    ------
    InputError
        Missing, truncated or unreadable file; fewer than 3 channels; an unknown layout; NaN, Inf
        or negative pixels without ``sanitize``. A sun of 65,000 is ordinary input.
    """
    from sgbake.io.images import read_texture

    rotate = float(rotate)
    if not np.isfinite(rotate):
        raise UsageError(f"rotate must be finite, got {rotate!r}")
    from sgbake.usd.assets import local_file

    path = Path(path)
    with local_file(path) as local:  # through USD's asset resolver (a usdz member too)
        pixels, attributes, fmt = read_texture(local)
    h, w, nch = pixels.shape
    if nch not in (3, 4):
        raise InputError(f"expected an RGB or RGBA image, found {nch} channel(s)", path)
    pixels = pixels[..., :3]
    layout = detect_layout(w, h, path)
    if min(w, h) < MIN_SIDE:
        raise InputError(f"a {w}x{h} map is too small to light with (at least {MIN_SIDE} texels a side)", path)
    pixels = _linear_radiance(pixels, fmt, attributes, path)
    pixels, counts = check_finite(pixels, path, sanitize=sanitize)
    pixels = check_lit(pixels, path)
    if layout != "latlong":
        pixels = cube_to_latlong(cube_faces_from_image(pixels, layout), width)
    if rotate != 0.0:
        pixels = rotate_latlong(pixels, rotate)
    pixels = np.ascontiguousarray(pixels, dtype=np.float32)
    report = LoadReport(str(path), layout, (w, h), (pixels.shape[1], pixels.shape[0]), nch, rotate, counts)
    return pixels, report


# --------------------------------------------------------------------------------------------
# resampling
# --------------------------------------------------------------------------------------------

def _overlap_matrix(edges_out, edges_in, weight_in):
    """``M[i, j]`` = measure of input cell ``j`` inside output cell ``i`` (1D, sorted edges)."""
    lo = np.maximum(edges_out[:-1, None], edges_in[None, :-1])
    hi = np.minimum(edges_out[1:, None], edges_in[None, 1:])
    frac = np.clip(hi - lo, 0.0, None) / (edges_in[1:] - edges_in[:-1])[None, :]
    return frac * weight_in[None, :]


def box_reduce(latlong, factor: int, *, block_rows: int = 256):
    """Energy-preserving box reduction of a lat-long map by an integer ``factor``: ``(H/f, W/f, C)``.

    Each output texel is the solid-angle-weighted mean of the ``f x f`` source texels it covers
    (rows weighted by their exact band solid angle), so ``sum L Omega`` over any output texel,
    and over the sphere, is the source's to float64 rounding. Works through ``block_rows`` output
    rows at a time in float64, so the memory it needs beyond the output is about
    ``block_rows f W 24`` bytes, not a float64 copy of the map. float32 out.
    """
    f = int(factor)
    h, w, nch = latlong.shape
    if f <= 1:
        return np.asarray(latlong, np.float32)
    if h % f or w % f:
        raise UsageError(f"a {w}x{h} map does not reduce by {f}")
    band = sphere.latlong_solid_angles(w, h)[:, 0]
    out = np.empty((h // f, w // f, nch), np.float32)
    for lo in range(0, h // f, block_rows):
        hi = min(h // f, lo + block_rows)
        src = np.asarray(latlong[lo * f:hi * f], np.float64).reshape(hi - lo, f, w // f, f, nch)
        wgt = band[lo * f:hi * f].reshape(hi - lo, f)
        acc = np.einsum("rkcjn,rk->rcn", src, wgt)
        out[lo:hi] = acc / (f * wgt.sum(axis=1))[:, None, None]
    return out


def resample_latlong(latlong, width: int, height: int | None = None):
    """Area-average a lat-long map to ``(height, width)`` (default height ``width // 2``).

    Each output texel is the solid-angle-weighted mean of the input over its area (rows weighted
    by their exact band solid angle, partial overlaps measured in solid angle), so the integral of
    the map over any output texel is kept exactly; float64 inside, float32 out.
    """
    img = np.asarray(latlong, np.float64)
    h_in, w_in = img.shape[:2]
    height = width // 2 if height is None else int(height)
    if (h_in, w_in) == (height, width):
        return np.asarray(latlong, np.float32)
    # rows overlap in z = -cos(theta), in which solid angle is uniform: partial rows count exactly
    z_in = -np.cos(np.pi * np.linspace(0.0, 1.0, h_in + 1))
    z_out = -np.cos(np.pi * np.linspace(0.0, 1.0, height + 1))
    rows = _overlap_matrix(z_out, z_in, z_in[1:] - z_in[:-1])     # (height, h_in)
    cols = _overlap_matrix(np.linspace(0, 1, width + 1), np.linspace(0, 1, w_in + 1),
                           np.ones(w_in))                          # (width, w_in)
    rows /= rows.sum(axis=1, keepdims=True)
    cols /= cols.sum(axis=1, keepdims=True)
    out = np.einsum("ij,jkc->ikc", rows, img)
    out = np.einsum("kl,ilc->ikc", cols, out)
    return out.astype(np.float32)


# --------------------------------------------------------------------------------------------
# the environment's frame: a dome under any rotation, and the distant lights folded into it
# --------------------------------------------------------------------------------------------

#: A rotation whose +Y column is within this of +Y is a turn about +Y (float32 rounding of
#: authored matrices is about 1e-7; the old reader used the same bound).
ABOUT_Y_TOLERANCE = 1e-5


@dataclass(frozen=True)
class EnvironmentFrame:
    """How the DomeLight's map lies in the world, and the DistantLights folded into it: the
    ``frame`` field of the lighting records (``LightingParams``, ``ChainParams``; None for a map
    turned only about +Y by their ``rotate`` with no sun, which keys and bakes as before).

    Attributes
    ----------
    matrix : tuple of 9 float
        The dome-to-world rotation ``R`` (row-major; ``w_world = R @ w_dome``), orthonormal.
    suns : tuple of tuple
        Per DistantLight ``(dx, dy, dz, half_angle, er, eg, eb)``: the world direction toward the
        light, the cone's half angle (radians) and its energy ``∫ L dw`` per channel in the map's
        texture units (the light's radiance divided by the dome's usdLux scale,
        docs/decisions/005-distant-lights.md).
    """

    matrix: tuple = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    suns: tuple = ()

    def __post_init__(self):
        m = np.asarray(self.matrix, np.float64).reshape(3, 3)
        if not np.all(np.isfinite(m)) or np.max(np.abs(m.T @ m - np.eye(3))) > 1e-6 or np.linalg.det(m) < 0:
            raise UsageError("the environment's rotation must be a proper rotation matrix")
        suns = tuple(tuple(float(v) for v in sun) for sun in self.suns)
        for sun in suns:
            if len(sun) != 7 or not all(np.isfinite(sun)) or min(sun[4:]) < 0 or not 0 <= sun[3] <= np.pi:
                raise UsageError(f"a sun is (dx, dy, dz, half angle in [0, pi], energy >= 0 x3), got {sun}")
        object.__setattr__(self, "matrix", tuple(float(v) for v in m.ravel()))
        object.__setattr__(self, "suns", suns)

    @property
    def rotation(self) -> np.ndarray:
        """``R`` (3, 3) float64, dome to world."""
        return np.array(self.matrix, np.float64).reshape(3, 3)

    @property
    def about_y(self) -> bool:
        """Whether ``R`` is a turn about +Y (the map is then turned exactly by :func:`rotate_latlong`)."""
        return bool(np.linalg.norm(self.rotation[:, 1] - np.array([0.0, 1.0, 0.0])) <= ABOUT_Y_TOLERANCE)

    @property
    def yaw(self) -> float:
        """The turn about +Y in degrees (0 when ``R`` is not one)."""
        m = self.rotation
        return float(np.degrees(np.arctan2(m[0, 2], m[0, 0]))) if self.about_y else 0.0

    def key(self) -> dict:
        """What the stages that read the map are keyed by, rounded (9 decimals for the rotation
        and the directions, 9 significant digits for angles and energies)."""
        sig = lambda v: float(f"{v:.9g}")  # noqa: E731
        return {"matrix": [round(v, 9) + 0.0 for v in self.matrix],
                "suns": [[round(v, 9) + 0.0 for v in s[:3]] + [sig(v) for v in s[3:]] for s in self.suns]}


class FramedMap(NamedTuple):
    """An environment under an :class:`EnvironmentFrame`: ``world`` (H, 2H, 3) float32 is the
    world-frame map with the suns splatted in (the error report and the preview read it);
    ``local`` is the dome-frame map (suns splatted too) and ``to_world`` its rotation ``R`` when
    the dome is turned other than about +Y, else both None. The lobe fit and the chain read
    :meth:`source`: the dome-frame map read turned, exactly (docs/decisions/004-dome-rotation.md)."""

    world: np.ndarray
    local: np.ndarray | None = None
    to_world: np.ndarray | None = None

    def source(self):
        """``(map, to_world)`` for :func:`sgbake.lighting.fit.fit_mixture` and
        :func:`sgbake.lighting.prefilter.prefilter` (``to_world`` None: the map is the world's)."""
        return (self.world, None) if self.local is None else (self.local, self.to_world)


def load_framed(path, rotate: float = 0.0, sanitize: bool = False, frame: EnvironmentFrame | None = None):
    """``(FramedMap, LoadReport)``: :func:`load_environment` under the lighting records'
    ``rotate`` and ``frame`` (a frame replaces ``rotate``, which must then be 0)."""
    if frame is None:
        pixels, report = load_environment(path, rotate, sanitize)
        return FramedMap(pixels), report
    if float(rotate) != 0.0:
        raise UsageError("give the environment's rotation as rotate or in its frame, not both")
    pixels, report = load_environment(path, 0.0, sanitize)
    return framed_map(pixels, frame), report


def _equal_area_subsamples(rows, cols, h, w, sub):
    """Directions ``(N, sub*sub, 3)`` of ``sub x sub`` equal-area cells inside texels (rows, cols)."""
    a = (np.arange(sub) + 0.5) / sub
    z0, z1 = np.cos(np.pi * rows / h), np.cos(np.pi * (rows + 1) / h)
    z = z0[:, None, None] + (z1 - z0)[:, None, None] * a[None, :, None]
    u = (cols[:, None, None] + a[None, None, :]) / w
    z, u = np.broadcast_arrays(z, u)
    s = np.sqrt(np.maximum(1.0 - z * z, 0.0))
    phi = 2.0 * np.pi * (0.5 - u)
    return np.stack([s * np.sin(phi), z, s * np.cos(phi)], -1).reshape(len(rows), sub * sub, 3)


def splat_sun(latlong, direction, half_angle: float, energy, *, sub: int = 8):
    """Add a uniform cone of light to a lat-long map, conserving its energy exactly.

    The cone (axis ``direction``, half angle ``half_angle`` radians) covers each texel by the
    fraction of ``sub x sub`` equal-area cells whose centre lies inside it; the covered texels get
    ``energy (3,) * coverage / sum(coverage * Omega)``, so ``sum(added * Omega) = energy`` to
    rounding (a cone smaller than one cell lands in the texel holding its axis). Returns a float64
    copy. A cone narrower than a texel is as wide as the texel in the map: the energy, not the
    shape, is kept (docs/decisions/005-distant-lights.md).
    """
    img = np.array(latlong, np.float64)
    h, w = img.shape[:2]
    s = np.asarray(direction, np.float64)
    s = s / np.linalg.norm(s)
    energy = np.broadcast_to(np.asarray(energy, np.float64), (3,))
    if not np.any(energy > 0):
        return img
    reach = min(float(half_angle) + 1.5 * np.pi / h * max(1.0, w / (2.0 * h)), np.pi)
    centres = sphere.latlong_directions(w, h)
    rows, cols = np.nonzero(centres @ s >= np.cos(reach) - 1e-12)
    cells = _equal_area_subsamples(rows.astype(np.float64), cols.astype(np.float64), h, w, sub)
    coverage = np.mean(cells @ s >= np.cos(float(half_angle)), axis=1)
    if not np.any(coverage > 0):
        u, v = sphere.direction_to_latlong(s[None])
        rows = np.array([min(int(v[0] * h), h - 1)])
        cols = np.array([min(int(u[0] * w), w - 1)])
        coverage = np.ones(1)
    omega = sphere.latlong_solid_angles(w, h)[rows, 0]
    img[rows, cols] += coverage[:, None] * (energy / float(np.sum(coverage * omega)))[None, :]
    return img


def rotate_map(latlong, to_world, *, sub: int = 2, block_rows: int = 64):
    """Resample a lat-long map under any rotation: the world-frame map of a map given in a frame
    with ``w_world = to_world @ w_map``.

    Each output texel is the mean of ``sub x sub`` equal-area cells, each a bilinear lookup
    (periodic in azimuth, clamped at the poles) at ``to_world^T`` of the cell's direction. The
    measured error is in docs/decisions/004-dome-rotation.md; nothing exact reads this map (the
    fit and the chain read the dome-frame map).
    """
    img = np.asarray(latlong, np.float64)
    h, w, nch = img.shape
    m = np.asarray(to_world, np.float64).reshape(3, 3)
    out = np.empty((h, w, nch))
    cols = np.tile(np.arange(w, dtype=np.float64), block_rows)
    for a in range(0, h, block_rows):
        b = min(h, a + block_rows)
        rows = np.repeat(np.arange(a, b, dtype=np.float64), w)
        d = _equal_area_subsamples(rows, cols[:len(rows)], h, w, sub) @ m  # (N, sub^2, 3), dome frame
        u, v = sphere.direction_to_latlong(d.reshape(-1, 3))
        x = u * w - 0.5
        y = np.clip(v * h - 0.5, 0.0, h - 1.0)
        x0 = np.floor(x).astype(np.int64)
        y0 = np.minimum(np.floor(y).astype(np.int64), max(h - 2, 0))
        ax, ay = (x - x0)[:, None], (y - y0)[:, None]
        x0, x1 = np.mod(x0, w), np.mod(x0 + 1, w)
        y1 = np.minimum(y0 + 1, h - 1)
        val = ((1 - ax) * (1 - ay) * img[y0, x0] + ax * (1 - ay) * img[y0, x1]
               + (1 - ax) * ay * img[y1, x0] + ax * ay * img[y1, x1])
        out[a:b] = val.reshape(b - a, w, sub * sub, nch).mean(axis=2)
    return out


def framed_map(pixels, frame: EnvironmentFrame) -> FramedMap:
    """The :class:`FramedMap` of a dome-frame map under ``frame``.

    A turn about +Y is :func:`rotate_latlong` (exactly as the records' ``rotate`` turns a map; no
    ``local``); any other rotation is :func:`rotate_map`, with the dome-frame map kept as
    ``local`` for the exact fit and chain. Each sun is splatted (:func:`splat_sun`) into both,
    at its direction in each.
    """
    r = frame.rotation
    local = None
    if frame.about_y:
        world = rotate_latlong(pixels, frame.yaw) if frame.yaw != 0.0 else np.asarray(pixels)
    else:
        local = np.asarray(pixels, np.float64)
        world = rotate_map(local, r)
    for sun in frame.suns:
        s = np.array(sun[:3])
        world = splat_sun(world, s, sun[3], sun[4:])
        if local is not None:
            local = splat_sun(local, r.T @ s, sun[3], sun[4:])
    world = np.ascontiguousarray(world, dtype=np.float32)
    if local is None:
        return FramedMap(world)
    return FramedMap(world, np.ascontiguousarray(local, dtype=np.float32), r)
