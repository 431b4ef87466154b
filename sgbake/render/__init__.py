"""Rendering: the GL preview through the runtime library, the Monte Carlo reference of
Iwasaki 2013, eq. (13), tone mapping and image metrics.

* :mod:`sgbake.render.camera` — pinhole cameras shared by both renderers;
* :mod:`sgbake.render.reference` — ground truth (Embree visibility, exact BRDF, MIS);
* :mod:`sgbake.render.gl` — the baked assets shaded by ``runtime_glsl/sgbake/shade.glsl``;
* :mod:`sgbake.render.budget` — the reference integral by texel quadrature (no noise; unoccluded
  convex objects) and the runtime's pieces on the same points, for the error budget;
* :mod:`sgbake.render.metrics` — relative RMSE, SSIM, FLIP when installed, error heat maps;
* :mod:`sgbake.render.tonemap` — exposure, ACES-fitted or Reinhard, sRGB encoding.
"""
