"""Parameter record of the BRDF lobe table stage (:func:`sgbake.brdf.build_lut`).

Defaults that differ between ``sgbake brdf`` and ``sgbake bake`` on purpose: the standalone
command writes a general-purpose table (:data:`BrdfTableParams.STANDALONE_LOBES` lobes,
:data:`BrdfTableParams.STANDALONE_RESOLUTION` nodes); the bake writes the table its runtime reads
(:data:`BrdfTableParams.BAKE_LOBES`, :data:`BrdfTableParams.BAKE_RESOLUTION`), chosen by image
error against the Monte Carlo reference (docs/decisions/061-bake-brdf-lobes-4.md), at a third of the fit time of
64 x 64.
"""

from __future__ import annotations

import dataclasses

from sgbake.brdf.lut import FIT_VERSION, MAX_LOBES, VARIANTS
from sgbake.brdf.models import MODELS
from sgbake.errors import UsageError
from sgbake.params import StageParams, option

#: Models ``--model`` accepts: the analytic ones and ``merl`` (a measured file, ``sgbake brdf``).
MODEL_NAMES = tuple(MODELS) + ("merl",)


@dataclasses.dataclass(frozen=True)
class BrdfTableParams(StageParams):
    """One lobe table: the model, J lobes per node and ``(n_cos, n_rough)`` nodes."""

    STANDALONE_LOBES = 3
    STANDALONE_RESOLUTION = (64, 64)
    #: J = 4: the studio example's gold torus (GGX roughness 0.3) 6.6 % -> 4.7 % image error
    #: against J = 3, for one more chain and SSDF read per specular lobe.
    BAKE_LOBES = 4
    BAKE_RESOLUTION = (32, 32)

    model: str = option("ggx", "--model", choices=MODEL_NAMES, help="BRDF model to fit")
    lobes: int = option(STANDALONE_LOBES, "--lobes", 1, MAX_LOBES, integer=True, help="SG lobes per table node")
    resolution: tuple = option(STANDALONE_RESOLUTION, "--resolution", 1, 1024, integer=True,
                               help="table nodes, COSxROUGHNESS (at least 2 view angles; a measured "
                                    "BRDF has one roughness row)")
    variant: str = option(VARIANTS[0], "--variant", choices=VARIANTS,
                          help="fit the cosine-weighted slice (default), lobes times the exact clamped cosine, "
                               "or the seed's rho_s times the cosine SG")

    def check(self):
        super().check()
        if len(self.resolution) != 2 or self.resolution[0] < 2:
            raise UsageError(f"--resolution must be COSxROUGHNESS with at least 2 view angles, "
                             f"got {'x'.join(map(str, self.resolution))}")
        return self

    @classmethod
    def for_bake(cls, model: str = "ggx", lobes: int = BAKE_LOBES, resolution=BAKE_RESOLUTION):
        """The table ``sgbake bake`` builds for ``model``."""
        return cls(model=model, lobes=int(lobes), resolution=tuple(int(r) for r in resolution))

    def key_params(self) -> dict:
        # the variant and the fit version always: a table cached under an earlier default (the
        # cosine-weighted lobes, fit version 4, keyed without them) must not stand for today's
        out = {"model": self.model, "lobes": int(self.lobes), "resolution": [int(r) for r in self.resolution],
               "variant": self.variant, "fit": FIT_VERSION}
        return out
