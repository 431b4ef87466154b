"""The sphere-fitting stage's parameter record (defaults and limits in one place)."""

from __future__ import annotations

import dataclasses

from sgbake.params import StageParams, option

#: Fitting methods :func:`sgbake.occluders.fit.fit_spheres` offers. ``optimized`` (the default):
#: greedy medial coverage, then the spheres' centres and radii optimised against the mesh's
#: inside/outside volume samples and ray-traced silhouettes. ``coverage``: the greedy medial
#: coverage alone (Coverage Axis, Dou et al. 2022), kept because it is the optimiser's start and a
#: cheaper fit (docs/decisions/020-sphere-fitting.md has the comparison).
METHODS = ("optimized", "coverage")


@dataclasses.dataclass(frozen=True)
class SphereFitParams(StageParams):
    """How :func:`sgbake.occluders.fit.fit_spheres` approximates a mesh by spheres.

    ``threads`` defaults to 1: on the team's loaded 2-core machine one thread fitted faster than
    two (the optimiser's loss, 50 000 samples x 64 spheres: 0.13-0.18 s wall on one thread, 0.30-
    0.49 s on two, whose OpenMP workers spin at every join); a bake runs meshes in parallel
    processes instead.
    """

    count: int = option(64, "--count", 1, 4096, integer=True, help="spheres per mesh")
    method: str = option("optimized", "--method", choices=METHODS, help="fitting method")
    seed: int = option(0, "--seed", 0, 2**31 - 1, integer=True,
                       help="seed of the fit's samples (same seed, same mesh: same spheres)")
    iterations: int = option(60, "--iterations", 0, 10000, integer=True,
                             help="optimiser iterations (method optimized)")
    samples: int = option(30000, "--samples", 2000, 2000000, integer=True,
                          help="volume samples in the mesh's bounding box")
    rays: int = option(20000, "--fit-rays", 0, 2000000, integer=True,
                       help="silhouette rays the optimiser matches (method optimized)")
    threads: int = option(1, "--threads", 1, 1024, integer=True,
                          help="threads of the optimiser (the spheres do not depend on it)")

    def key_params(self) -> dict:
        """Every field but ``threads``, which changes the time, not the spheres."""
        out = self.to_json()
        out.pop("threads")
        return out
