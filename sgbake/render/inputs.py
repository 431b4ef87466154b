"""The runtime's inputs built straight from arrays (tests, benchmarks, previews without a bake).

``sgbake bake`` writes the same three things as assets; this module makes them in memory so the
GL path can be checked against the reference on procedural scenes without a USD round trip:

* SG lighting lobes — :func:`sgbake.lighting.fit.fit_mixture` (the lighting stage's fit);
* the prefiltered chain ``P(xi, eta_m)`` (docs/conventions.md, "Units"; Iwasaki 2013, eq. (21)) — the
  lighting stage's own cube mip chain, :func:`sgbake.lighting.prefilter`, held as the
  :class:`sgbake.lighting.PrefilteredEnvironment` that :func:`sgbake.lighting.load_prefiltered`
  returns for a baked ``prefiltered.exr`` (so a test scene and a baked scene reach the GPU and the
  Python twin by the same path; its error bound is the lighting stage's, docs/lighting.md);
* the BRDF lobe LUT — :func:`sgbake.brdf.lut.build_lut` (the BRDF stage's table, read by
  ``runtime_glsl/sgbake/brdf.glsl``), at a small resolution.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Lighting:
    """Everything ``sgShade`` reads about the light (see lighting.glsl's and shade.glsl's bindings).

    Attributes
    ----------
    axis : ndarray of shape (K, 3)
    sharpness : ndarray of shape (K,)
    amplitude : ndarray of shape (K, 3)
        Lobe amplitudes, in the units of ``prefiltered``.
    prefiltered : sgbake.lighting.PrefilteredEnvironment or None
        The cube mip chain (level 0 sharpest). None: no chain baked (a diffuse-only scene), so the
        runtime shades no specular term (J = 0).
    scale : ndarray of shape (3,)
        usdLux ``intensity * 2^exposure * color``, applied to the whole radiance (``sgLightScale``).
    """

    axis: np.ndarray
    sharpness: np.ndarray
    amplitude: np.ndarray
    prefiltered: object = None
    scale: np.ndarray = None

    def __post_init__(self):
        if self.scale is None:
            self.scale = np.ones(3)


def prefiltered_from_latlong(latlong, base_size: int = 64, levels: int = 7, level_sharpness=None):
    """The lighting stage's cube chain of a lat-long map, as the reader's object.

    Parameters
    ----------
    latlong : ndarray of shape (H, 2H, 3)
    base_size : int
        Face size of level 0 (power of two); level m is ``base_size >> m``.
    levels : int
        Number of levels (at most ``log2(base_size) + 1``, so every level is one mip).
    level_sharpness : sequence of float, optional
        Decreasing; default ``sgbake.lighting.prefilter``'s two texels per lobe width.

    Returns
    -------
    sgbake.lighting.PrefilteredEnvironment
        float32 levels held as float64 (what ``load_prefiltered`` gives for the same file).

    Notes
    -----
    Error: the lighting stage's (below 0.1 % relative RMSE against the texel sum,
    docs/lighting.md); against the closed form of an SG environment sampled on a 64 x 128 map,
    5.4e-4 of the peak (tests/render/test_inputs.py).
    """
    from sgbake.lighting import PrefilteredEnvironment, prefilter

    chain = prefilter(np.asarray(latlong, np.float64), level_sharpness, base_size, levels=levels)
    return PrefilteredEnvironment(chain.levels, chain.sharpness)


def lighting_from_latlong(latlong, lobes: int = 32, base_size: int = 64, levels: int = 7):
    """SG lobes (the lighting stage's fit) and the prefiltered cube chain of a lat-long map."""
    from sgbake.lighting.fit import fit_mixture

    latlong = np.asarray(latlong, np.float64)
    fit = fit_mixture(latlong, lobes=lobes)
    return Lighting(fit.axis, fit.sharpness, fit.amplitude,
                    prefiltered_from_latlong(latlong, base_size, levels))


def brdf_lut(lobes: int = 3, resolution=(16, 8), model: str = "ggx"):
    """A small BRDF lobe LUT (the BRDF stage's :func:`sgbake.brdf.lut.build_lut`), memoised per
    process: ``(n_cos, n_rough) = (16, 8)`` takes about 1.5 s and is what the tests and previews
    without a baked LUT use; the baker's default is 64 x 64."""
    key = (int(lobes), tuple(int(r) for r in resolution), model)
    if key not in _LUTS:
        from sgbake.brdf.lut import build_lut

        _LUTS[key] = build_lut(model, key[0], key[1])
    return _LUTS[key]


_LUTS: dict = {}
