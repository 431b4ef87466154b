"""Dynamic occluders: sphere sets fitted to meshes that move, and the visibility of SG lobes
against them (integral spherical Gaussians, Iwasaki et al. 2012; Iwasaki 2013, sec. on dynamic
scenes).

Modules: :mod:`sgbake.occluders.visibility` (the lobe-versus-spheres visibility, float64 twin of
``runtime_glsl/sgbake/occluders.glsl``), :mod:`sgbake.occluders.fit` (sphere-set fitting),
:mod:`sgbake.occluders.metrics` (how well a sphere set stands in for its mesh).
"""
