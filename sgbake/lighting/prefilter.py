"""Prefiltered radiance: a cube-map chain whose level m holds ``P(xi, eta_m)``.

``P(xi, eta) = ∫ L(w) G(w; xi, eta, 1) dw / ∫ G(w; xi, eta, 1) dw`` (docs/conventions.md, "Units";
Iwasaki 2013, eq. (21) divided by the lobe's integral, eq. (7)), the SG-weighted mean radiance.

The chain is a mip chain: level m is a cube map of ``S_m = base >> m`` texels a side, so one
``samplerCube`` with mip levels holds it and the runtime blends two levels with ``textureLod``
(linear in ``log eta`` when the levels are log-spaced). The default level sharpness ties the
resolution to the lobe width: ``eta_0 = (S_0 / 4)^2`` (the lobe's width ``1/sqrt(eta)`` is two
texels of ``2 / S_0`` radians at a face centre) and ``eta_m = eta_0 / 4^m``, so every level keeps
the same two texels per lobe width.

How a level is computed (both paths give the brute-force texel quadrature of the definition,
``sum_j L_j Omega_j G(w_j; xi, eta) / sum_j Omega_j G(w_j; xi, eta)`` with the exact texel
solid angles of the source; the discrete normaliser makes a constant map exactly constant even
for lobes sharper than the source's texels, where the closed-form integral would not):

* **spherical harmonics** (broad and medium lobes, the usual case): the map's SH coefficients by
  FFT along rows and Legendre sums down columns (:mod:`sgbake.lighting.sh`), times the SG's zonal
  factors ``i_l(eta) / i_0(eta)``, truncated where they fall below 1e-5; synthesised on a lat-long
  grid with four grid steps per lobe width, then resampled to the cube texel centres by cubic
  convolution (Keys 1981) across the poles and the azimuth seam;
* **windowed direct sum** (very sharp lobes, where it is cheaper than degree ``4.8 sqrt(eta)``):
  for each cube texel, the texels of the source map within the lobe's window
  (``eta (1 - cos) <= 40``), evaluated at the texel itself.

The measured error of either path against the full brute-force sum is in ``docs/lighting.md``
(below 0.1 % relative RMSE on every shared map; the tests check 0.5 %). Every cube texel is
computed at its own direction, so the faces meet without seams; the runtime filters across them
with seamless cube-map filtering.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import time

import numpy as np

from sgbake import sphere
from sgbake.errors import UsageError, check_range
from sgbake.lighting import _kernels, sh

#: Zonal factors below this are dropped (relative RMSE of the truncated kernel: about 1e-6).
SH_TOLERANCE = 1e-5
#: Lat-long grid steps per lobe width ``1/sqrt(eta)`` before resampling to the cube.
GRID_STEPS_PER_WIDTH = 4.0


#: Texels per lobe width ``1/sqrt(eta)`` of ``sgbake light``'s chain (at a face centre; every
#: level the same, since a mip level halves the face as the sharpness falls by 4). Measured
#: against quadrature of the source map (:mod:`sgbake.lighting.chain_error`, docs/decisions/140):
#: two per width left 0.3-1.1 % relative RMSE per level on the shared 1k maps, four 0.04-0.29 %.
STANDALONE_TEXELS_PER_WIDTH = 4


def default_level_sharpness(base_size: int, levels: int, texels_per_width: float = 2.0):
    """``eta_m = (base / (2 t))^2 / 4^m``: ``t`` texels (of ``2 / base`` radians at a face
    centre) per lobe width on every level; ``t = 2`` gives ``(base / 4)^2 / 4^m``."""
    eta0 = (base_size / (2.0 * float(texels_per_width))) ** 2
    return eta0 / 4.0 ** np.arange(levels)


def level_sharpness_from_range(lo: float, hi: float, levels: int):
    """Log-spaced sharpness from ``hi`` (level 0, sharpest) down to ``lo``."""
    if levels == 1:
        return np.array([float(hi)])
    return np.geomspace(float(hi), float(lo), int(levels))


def sharpness_for_face_size(size):
    """The sharpest lobe a cube face of ``size`` texels resolves, ``(size / 4)^2`` (two texels
    per lobe width: the rule of :func:`default_level_sharpness`)."""
    return (np.asarray(size, np.float64) / 4.0) ** 2


#: Chain levels of a scene bake are rungs of this ladder (powers of 4, 0.25 .. 4^10): a small
#: roughness change keeps the same levels, so it re-runs nothing, and neighbouring levels are a
#: factor 4 apart, the spacing of :func:`default_level_sharpness`.
LADDER = tuple(4.0 ** k for k in range(-1, 11))


def ladder_levels(lo: float, hi: float, max_base_size: int):
    """Levels (rungs of :data:`LADDER`, sharpest first) covering ``[lo, hi]``, and the base size.

    The range is widened outwards to rungs and clipped to ``[LADDER[0], (max_base_size/4)^2]``
    (sharper lobes than the finest face resolves read the same texels). The base size is the
    smallest face that resolves the sharpest level, ``4 sqrt(eta_0)``, so rough scenes get small
    chains.
    """
    rungs = np.asarray(LADDER)
    cap = rungs[rungs <= sharpness_for_face_size(max_base_size) * (1 + 1e-12)].max()
    lo = min(max(lo, rungs[0]), cap)
    hi = min(max(hi, lo), cap)
    first = rungs[rungs <= lo * (1 + 1e-12)].max()
    last = rungs[rungs >= hi * (1 - 1e-12)].min()
    levels = [float(r) for r in rungs[::-1] if first <= r <= last]
    return levels, int(round(4.0 * np.sqrt(levels[0])))


@dataclass
class PrefilteredChain:
    """Levels ``(6, S_m, S_m, 3)`` float32, OpenGL face order, ``[face][t][s]``."""

    levels: list
    sharpness: np.ndarray
    methods: list = field(default_factory=list)
    seconds: list = field(default_factory=list)

    @property
    def sizes(self):
        return [int(lv.shape[1]) for lv in self.levels]


def _check_levels(level_sharpness, base_size):
    eta = np.asarray(level_sharpness, np.float64).ravel()
    base_size = int(check_range("base_size", base_size, 1, 8192, integer=True))
    if base_size & (base_size - 1):
        raise UsageError(f"base_size must be a power of two, got {base_size}")
    if eta.size == 0:
        raise UsageError("at least one prefiltered level is needed")
    if eta.size > int(np.log2(base_size)) + 1:
        raise UsageError(f"{eta.size} levels do not fit a mip chain from size {base_size} "
                         f"(at most {int(np.log2(base_size)) + 1})")
    for v in eta:
        check_range("level sharpness", v, 1e-3, 1e7)
    if np.any(np.diff(eta) >= 0):
        raise UsageError("level sharpness must decrease from level 0 (sharpest) on")
    return eta, base_size


def _cube_directions(size, to_world=None):
    """Cube texel directions ``(6 S S, 3)`` in the map's frame: the world directions turned by
    ``to_world^T`` when the map is a dome's under a rotation (docs/decisions/004-dome-rotation.md)."""
    dirs = sphere.cube_directions(size).reshape(-1, 3)
    return dirs if to_world is None else np.ascontiguousarray(dirs @ np.asarray(to_world, np.float64))


def _normalise(level, img, size, to_world=None):
    """``sum L Omega G / sum Omega G``; where no source texel lies inside the lobe's window (a lobe
    far sharper than the source's texels) the weighted mean's limit, the nearest texel, is used."""
    weight = level[..., 3:4]
    bad = ~(weight > 1e-12 * max(float(np.max(weight)), 1e-300))
    out = level[..., :3] / np.where(bad, 1.0, weight)
    if bad.any():
        h, w = img.shape[:2]
        dirs = _cube_directions(size, to_world).reshape(6, size, size, 3)[bad[..., 0]]
        u, v = sphere.direction_to_latlong(dirs)
        rows = np.clip((v * h).astype(int), 0, h - 1)
        cols = np.clip((u * w).astype(int), 0, w - 1)
        out[bad[..., 0]] = img[rows, cols]
    return out


def _sh_level(coeff, kernel, size, rows, to_world=None):
    """One SH-path level, numerator and normaliser ``(6, S, S, 4)``, with the numerator
    compensated for bilinear reads.

    The runtime reads a level by bilinear filtering, whose error for a smooth field is
    ``-(1/2) f'' t (1 - t) h^2`` per axis inside a texel: a mean of ``-f'' h^2 / 12`` and an RMS
    about ``h^2 |f''| / sqrt(120)``. Storing ``c = f - (h^2 / 12) lap f`` instead of ``f``
    (``h^2`` the texel's exact solid angle) removes the mean, leaving RMS
    ``h^2 |f''| / sqrt(720)``, 2.4 times less (the piecewise-linear quasi-interpolant; de Boor,
    "A Practical Guide to Splines", 2001, ch. XII). ``lap`` of the numerator N and of the
    normaliser D come from the same SH series (``lap Y_l = -l (l + 1) Y_l``, one more synthesis),
    resampled with them in one pass; ``lap (N / D) = (lap N - P lap D) / D`` drops the gradient
    product ``2 grad P . grad D / D``, zero for a normaliser constant over the sphere, so a
    constant map stays exactly constant. Measured effect: docs/decisions/140.
    """
    l = np.arange(kernel.size, dtype=np.float64)
    grid = sh.synthesise_latlong(coeff, kernel, 2 * rows, rows)
    # the correction is 1-3 % of P: its grid has 2 steps per lobe width (Keys interpolation error
    # O(h^4), a few 1e-3 of the correction), a quarter of the synthesis
    lap_rows = max(8, rows // 2)
    neg_lap = sh.synthesise_latlong(coeff, kernel * l * (l + 1.0), 2 * lap_rows, lap_rows)
    to_map = np.eye(3) if to_world is None else np.ascontiguousarray(to_world, np.float64)
    # both grids read at the texel centres by Keys cubic interpolation (Keys 1981) across the
    # poles and the azimuth seam, compensated in the same pass
    return _kernels.cube_level_compensated(np.ascontiguousarray(grid), np.ascontiguousarray(neg_lap), int(size), to_map, sphere.cube_solid_angles(size),
                                           np.asarray(sphere._CUBE_TABLE, np.int64))


def _sh_cost(eta, lmax):
    rows = int(np.ceil(GRID_STEPS_PER_WIDTH * np.pi * np.sqrt(eta)))
    return rows * (lmax + 1) ** 2 * 2.0


def _direct_cost(eta, size, src_texels):
    window = min(1.0, 40.0 / eta / 2.0)  # fraction of the sphere with eta (1 - cos) <= 40
    return 6.0 * size * size * src_texels * window * 4.0


def prefilter(latlong, level_sharpness=None, base_size: int = 256, *, levels: int = 8,
              method: str = "auto", progress=None, to_world=None) -> PrefilteredChain:
    """Compute the prefiltered chain of a lat-long map.

    Parameters
    ----------
    latlong : ndarray of shape (H, 2H, 3)
    level_sharpness : sequence of float, optional
        Sharpness of every level, decreasing; default :func:`default_level_sharpness`.
    base_size : int
        Face size of level 0 (a power of two); level m has ``base_size >> m``.
    method : {"auto", "sh", "direct"}
        Force one path (tests); ``auto`` takes the cheaper one per level.
    to_world : ndarray of shape (3, 3), optional
        The map is in a frame with ``w_world = to_world @ w_map`` (a DomeLight turned other than
        about +Y): each world cube texel reads it at ``to_world^T`` of its direction, so nothing
        is resampled (docs/decisions/004-dome-rotation.md).

    Returns
    -------
    PrefilteredChain
        float32 levels (computed in float64).
    """
    if level_sharpness is None:
        level_sharpness = default_level_sharpness(int(base_size), int(levels))
    eta, base_size = _check_levels(level_sharpness, base_size)
    if method not in ("auto", "sh", "direct"):
        raise UsageError(f"method must be auto, sh or direct, got {method!r}")
    # float32 maps stay float32 (an 8192 x 4096 map would take 0.8 GB more in float64): the SH
    # projection reads them in float64 blocks, the direct sum takes float64 only when it runs
    img = latlong if getattr(latlong, "dtype", None) in (np.float32, np.float64) else np.asarray(latlong, np.float64)
    h, w = img.shape[:2]
    band = sphere.latlong_solid_angles(w, h)[:, 0]
    sizes = [max(base_size >> m, 1) for m in range(eta.size)]
    lmax = [sh.sg_band_limit(e, SH_TOLERANCE) for e in eta]
    use_sh = []
    for e, L, s in zip(eta, lmax, sizes):
        if method == "auto":
            use_sh.append(_sh_cost(e, L) <= _direct_cost(e, s, h * w))
        else:
            use_sh.append(method == "sh")
    coeff = None
    if any(use_sh):
        lproj = max(L for L, u in zip(lmax, use_sh) if u)
        # a fourth channel of ones gives the discrete normaliser sum_j Omega_j G(w_j)
        coeff = sh.project_latlong(img, lproj, ones=True)
    out, methods, seconds = [], [], []
    for m, (e, L, s, u) in enumerate(zip(eta, lmax, sizes, use_sh)):
        t0 = time.perf_counter()
        if u:
            rows = max(16, int(np.ceil(GRID_STEPS_PER_WIDTH * np.pi * np.sqrt(e))))
            level = _sh_level(coeff[:L + 1, :L + 1], sh.sg_zonal_kernel(e, L), s, rows, to_world)
            methods.append(f"sh:{L}")
        else:
            dirs = np.ascontiguousarray(_cube_directions(s, to_world))
            level = _kernels.latlong_convolve_windowed(np.ascontiguousarray(img, np.float64), band, dirs, e)
            level = level.reshape(6, s, s, 4)
            methods.append("direct")
        level = _normalise(level, img, s, to_world)
        # P is a weighted mean of non-negative radiance: clip the interpolation's undershoot
        out.append(np.maximum(level, 0.0).astype(np.float32))
        seconds.append(time.perf_counter() - t0)
        if progress is not None:
            progress(m + 1, eta.size)
    return PrefilteredChain(out, eta, methods, seconds)


def brute_force_prefiltered(latlong, directions, sharpness):
    """Reference ``P(xi, eta)`` at ``directions (N, 3)``: the texel sum ``sum L Omega G`` over
    ``sum Omega G`` (windowed, exact to ``exp(-40)`` of the peak). ``(N, 3)`` float64."""
    img = np.ascontiguousarray(np.asarray(latlong, np.float64))
    h, w = img.shape[:2]
    band = sphere.latlong_solid_angles(w, h)[:, 0]
    d = np.ascontiguousarray(np.asarray(directions, np.float64).reshape(-1, 3))
    out = _kernels.latlong_convolve_windowed(img, band, d, float(sharpness))
    return out[:, :3] / out[:, 3:4]
