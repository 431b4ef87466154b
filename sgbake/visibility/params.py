"""Parameter record of the SSDF visibility stage (:func:`sgbake.visibility.bake_visibility`).

Defaults that differ between ``sgbake ssdf`` and ``sgbake bake`` on purpose: the ray map side R
per sample is :data:`SsdfParams.STANDALONE_RESOLUTION` for ``sgbake ssdf`` and
:data:`SsdfParams.BAKE_RESOLUTION` for ``sgbake bake``, whose sun-lit examples want finer ray
maps (interior-pixel diffuse error against the Monte Carlo reference 3.1 -> 2.6 % on the
``diffuse`` example, for under a second of bake time; docs/decisions/062-bake-ssdf-resolution-48.md). The stored map stays
``min(16, R)`` a side either way, so the GPU bytes do not change.
"""

from __future__ import annotations

import dataclasses

from sgbake.errors import UsageError
from sgbake.params import StageParams, option

#: Where visibility can be sampled; ``none`` is a bake's record of "nothing occludes this mesh".
DOMAINS = ("vertex", "texel", "volume", "none")


@dataclasses.dataclass(frozen=True)
class SsdfParams(StageParams):
    """One SSDF bake: the domain, the ray map side R, the stored side Rs, the quantisation."""

    STANDALONE_RESOLUTION = 32
    BAKE_RESOLUTION = 48
    #: Stored tile side when not given: ``min(STORED_RESOLUTION, R)``.
    STORED_RESOLUTION = 16

    domain: str = option("vertex", "--domain", choices=DOMAINS, help="where to sample visibility")
    resolution: int = option(STANDALONE_RESOLUTION, "--resolution", 4, 256, integer=True,
                             help="ray map side R per sample (R x R octahedral directions)")
    stored_resolution: int | None = option(None, "--stored-resolution", 2, 256, integer=True, optional=True,
                                           help="stored tile side Rs <= R (default min(16, R))")
    quantization: int = option(8, "--quantization", choices=(8, 16), help="bits per stored distance")
    lightmap_size: int | None = option(None, "--lightmap-size", 4, 4096, integer=True, optional=True,
                                       help="texel domain: lightmap side (default: doubled from about one texel a "
                                            "triangle until its measured interpolation error is at most 5 %)")

    def check(self):
        super().check()
        if self.stored_resolution is not None and self.stored_resolution > self.resolution:
            raise UsageError(f"--stored-resolution must be at most --resolution ({self.resolution}), "
                             f"got {self.stored_resolution}")
        return self

    @property
    def stored(self) -> int:
        """The stored tile side Rs."""
        return min(self.STORED_RESOLUTION, self.resolution) if self.stored_resolution is None else self.stored_resolution

    def key_params(self) -> dict:
        # The scene bake's keys (sgbake.scene.plan): domain and R, the lightmap side when set (else
        # the rule that chooses it, so that a cache filled by the triangle-count default is not
        # read as the measured choice); the stored side and the quantisation when they differ
        # from the defaults.
        out = {"domain": self.domain, "resolution": int(self.resolution)}
        if self.domain == "texel":
            out["lightmap_size"] = "measured" if self.lightmap_size is None else int(self.lightmap_size)
        if self.stored_resolution is not None:
            out["stored_resolution"] = int(self.stored_resolution)
        if self.quantization != 8:
            out["quantization"] = int(self.quantization)
        return out
