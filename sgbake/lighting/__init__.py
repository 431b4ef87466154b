"""Environment lighting: map in, SG mixture fit, prefiltered radiance chain, errors, readers.

Library entry points (pure array functions, plus the file-level ``bake_environment``):

* :func:`load_environment` -- lat-long or cube map through OpenImageIO, checked and rotated;
* :func:`fit_mixture` -- K spherical Gaussians by L-BFGS with analytic gradients;
* :func:`prefilter` -- the cube-map chain of ``P(xi, eta_m)``;
* :func:`load_prefiltered` -- the chain read back, with ``.sample(directions, sharpness)``;
* :func:`bake_environment` -- all of it, writing ``prefiltered.exr`` and ``light.usda``.

See ``docs/lighting.md``.
"""

from sgbake.lighting.environment import load_environment
from sgbake.lighting.fit import FitResult, fit_mixture
from sgbake.lighting.prefilter import PrefilteredChain, prefilter, brute_force_prefiltered
from sgbake.lighting.chain import PrefilteredEnvironment, load_prefiltered, write_prefiltered
from sgbake.lighting.bake import EnvironmentResult, bake_environment

__all__ = ["load_environment", "fit_mixture", "FitResult", "prefilter", "PrefilteredChain",
           "brute_force_prefiltered", "load_prefiltered", "write_prefiltered",
           "PrefilteredEnvironment", "bake_environment", "EnvironmentResult"]
