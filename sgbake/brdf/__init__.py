"""BRDF lobe sets: analytic and measured BRDFs, their SG fits per (cos theta_o, roughness), the LUT.

Library entry points (the scene baker and the CLI call these):

* :func:`build_lut` ``(model="ggx", lobes=3, resolution=(64, 64), variant="cosine-weighted")``
  fits a :class:`Lut`; :func:`write_lut` / :func:`load_lut` store and read it as an EXR;
* :meth:`Lut.lobes` ``(normal, view, roughness, f0)`` rebuilds world-space lobes
  ``(axis, sharpness, amplitude)`` with a leading lobe dimension;
* :func:`lut_key` is the cache key of a LUT's inputs.

Modules: :mod:`~sgbake.brdf.models` (BRDF formulas), :mod:`~sgbake.brdf.fit` (one texel's fit),
:mod:`~sgbake.brdf.lut` (the table), :mod:`~sgbake.brdf.merl` (measured BRDFs),
:mod:`~sgbake.brdf.accuracy` (errors against quadrature of the exact BRDF).
"""

from sgbake.brdf.lut import Lut, build_lut, load_lut, lut_key, write_lut

__all__ = ["Lut", "build_lut", "load_lut", "lut_key", "write_lut"]
