"""Parameter records of the lighting stages: the lobe fit and the prefiltered chain.

Defaults that differ between ``sgbake light`` and ``sgbake bake`` on purpose:

* lobe count: ``sgbake light`` fits :data:`LightingParams.STANDALONE_LOBES` lobes unless told
  otherwise; ``sgbake bake`` lets the error target :data:`LightingParams.BAKE_MAX_ERROR` pick
  the count, so a soft sky gets fewer lobes than a sun.
* chain levels: ``sgbake light`` bakes :data:`ChainParams.STANDALONE_LEVELS` levels of the
  default spacing from ``--base-size``; ``sgbake bake`` takes only the levels the scene's
  roughness values need (:func:`chain_for_roughness`), with ``--base-size`` as the largest face.
"""

from __future__ import annotations

import dataclasses

from sgbake.errors import UsageError
from sgbake.lighting.fit import MAX_LOBES
from sgbake.params import StageParams, option


@dataclasses.dataclass(frozen=True)
class LightingParams(StageParams):
    """The SG lobe fit of one environment map (:func:`sgbake.lighting.fit.fit_mixture`)."""

    #: Lobes of ``sgbake light`` when neither ``--lobes`` nor ``--max-error`` is given.
    STANDALONE_LOBES = 32
    #: ``sgbake light``'s ``--max-error`` search: a relative L2 radiance error target. ``sgbake
    #: bake`` without ``--lobes`` or ``--max-error`` picks K by pixel errors instead (``pixel``).
    BAKE_MAX_ERROR = 0.05

    lobes: int | None = option(None, "--lobes", 1, MAX_LOBES, integer=True, optional=True,
                               help="fixed number of SG lobes K")
    max_error: float | None = option(None, "--max-error", 1e-4, 1.0, optional=True,
                                     help="instead of --lobes: the smallest K whose relative L2 radiance error is at most this")
    rotate: float = option(0.0, "--rotate", -1e6, 1e6, help="degrees about +Y")
    sanitize: bool = False
    #: A DomeLight under any rotation, or with DistantLights folded in
    #: (:class:`sgbake.lighting.environment.EnvironmentFrame`; then ``rotate`` is 0). None: the
    #: map is turned by ``rotate`` alone, and the record keys as it always did.
    frame: object = None
    #: ``sgbake bake``'s default: K chosen by the errors the runtime turns into pixels
    #: (:func:`sgbake.lighting.select.select_lobes`) instead of ``lobes`` or ``max_error``.
    pixel: bool = False
    #: With ``pixel``: the sharpness values of the Γ_L target (the scene's materials',
    #: :func:`sgbake.lighting.select.gamma_sharpness_for`).
    gamma_sharpness: tuple = ()

    def check(self):
        super().check()
        _check_frame(self)
        if self.lobes is not None and self.max_error is not None:
            raise UsageError("give at most one of --lobes and --max-error")
        if self.pixel and (self.lobes is not None or self.max_error is not None):
            raise UsageError("the pixel-error lobe count takes neither --lobes nor --max-error")
        return self

    def resolved(self):
        """``(lobes, max_error)`` as :func:`~sgbake.lighting.fit.fit_mixture` takes them (one is
        None); :data:`STANDALONE_LOBES` when neither is set."""
        if self.lobes is None and self.max_error is None:
            return self.STANDALONE_LOBES, None
        return self.lobes, self.max_error

    def key_params(self) -> dict:
        doc = {"lobes": self.lobes, "max_error": None if self.lobes else self.max_error,
               "rotate": round(float(self.rotate), 9), "sanitize": bool(self.sanitize)}
        if self.pixel:  # the rule's constants key the result too (a record without keys as before)
            from sgbake.lighting import select

            doc["pixel"] = {"targets": dict(select.TARGETS), "ladder": list(select.LADDER),
                            "gamma_sharpness": [float(e) for e in self.gamma_sharpness]}
        return _with_frame(doc, self.frame)

    def to_json(self) -> dict:
        return _with_frame(super().to_json(), self.frame)


@dataclasses.dataclass(frozen=True)
class ChainParams(StageParams):
    """The prefiltered chain (:func:`sgbake.lighting.prefilter.prefilter`): level sharpness
    (sharpest first, level m is ``base_size >> m`` texels a side), map rotation and sanitising."""

    #: ``sgbake light``'s level count (``--levels``) at the default spacing.
    STANDALONE_LEVELS = 8
    #: ``sgbake bake``'s largest first-level face: the chain grows to 512^2 (sharpest level
    #: 16384) when the scene's materials ask for it; ``sgbake light`` keeps 256
    #: (docs/decisions/007-bake-chain-base-512.md: the 256 cap halved a sun's reflection in a
    #: roughness-0.05 sphere for every shader).
    BAKE_BASE_SIZE = 512

    sharpness: tuple = option((), "--sharpness", 1e-3, 1e7, help="level sharpness, sharpest first")
    #: 512: with four texels per lobe width (docs/decisions/140) the sharpest of the 8 default
    #: levels is 4096, as with the 256 face at two texels per width before.
    base_size: int = option(512, "--base-size", 8, 8192, integer=True,
                            help="cube face size of level 0 (a power of two)")
    rotate: float = option(0.0, "--rotate", -1e6, 1e6, help="degrees about +Y")
    sanitize: bool = False
    #: As :attr:`LightingParams.frame`.
    frame: object = None

    def check(self):
        super().check()
        _check_frame(self)
        if self.base_size & (self.base_size - 1):
            raise UsageError(f"--base-size must be a power of two, got {self.base_size}")
        if list(self.sharpness) != sorted(self.sharpness, reverse=True) or len(set(self.sharpness)) != len(self.sharpness):
            raise UsageError("level sharpness values must be distinct and sharpest first")
        return self

    @classmethod
    def from_spacing(cls, *, levels: int = STANDALONE_LEVELS, base_size: int = 512, sharpness_range=None,
                     sharpness=None, rotate: float = 0.0, sanitize: bool = False):
        """The record of ``sgbake light``'s options: explicit ``sharpness`` values, or ``levels``
        log-spaced over ``sharpness_range``, or ``levels`` of the default spacing
        ``(base/8)^2 / 4^m``, four texels per lobe width
        (:func:`sgbake.lighting.prefilter.default_level_sharpness`, docs/decisions/140)."""
        from sgbake.errors import check_range
        from sgbake.lighting.prefilter import (STANDALONE_TEXELS_PER_WIDTH, default_level_sharpness,
                                              level_sharpness_from_range)

        levels = int(check_range("--levels", levels, 0, 14, integer=True))
        base_size = int(check_range("--base-size", base_size, 8, 8192, integer=True))
        if sharpness is not None and sharpness_range is not None:
            raise UsageError("give at most one of --sharpness and --sharpness-range")
        if sharpness is not None:
            for e in sharpness:
                check_range("--sharpness", e, 1e-3, 1e7)
            eta = sorted((float(e) for e in sharpness), reverse=True)
            if len(set(eta)) != len(eta):
                raise UsageError("--sharpness values must be distinct")
        elif levels == 0:
            eta = []
        elif sharpness_range is not None:
            lo, hi = (float(check_range("--sharpness-range", v, 1e-3, 1e7)) for v in sharpness_range)
            if not lo < hi:
                raise UsageError(f"--sharpness-range must have LOW < HIGH, got {lo:g}, {hi:g}")
            eta = level_sharpness_from_range(lo, hi, levels)
        else:
            # A small base reaches the broad end sooner: levels past the ladder's broadest rung
            # (0.25, where base 512 ends) are left out instead of going below the accepted range.
            eta = [e for e in default_level_sharpness(base_size, levels, STANDALONE_TEXELS_PER_WIDTH)
                   if e >= BROADEST_DEFAULT_SHARPNESS] or [BROADEST_DEFAULT_SHARPNESS]
        return cls(sharpness=tuple(float(e) for e in eta), base_size=base_size, rotate=float(rotate),
                   sanitize=bool(sanitize)).check()

    def key_params(self) -> dict:
        return _with_frame({"sharpness": [float(e) for e in self.sharpness], "base_size": int(self.base_size),
                            "rotate": round(float(self.rotate), 9), "sanitize": bool(self.sanitize)}, self.frame)

    def to_json(self) -> dict:
        return _with_frame(super().to_json(), self.frame)


#: The broadest level of ``sgbake light``'s default chain (the eighth level of the base-512 ladder).
BROADEST_DEFAULT_SHARPNESS = 0.25


def _with_frame(doc: dict, frame) -> dict:
    """``doc`` with the environment's frame's key when there is one (a record without a frame
    keys and prints as before: no ``frame`` entry)."""
    doc = {k: v for k, v in doc.items() if k != "frame"}
    return doc if frame is None else dict(doc, frame=frame.key())


def _check_frame(record):
    from sgbake.lighting.environment import EnvironmentFrame

    if record.frame is None:
        return
    if not isinstance(record.frame, EnvironmentFrame):
        raise UsageError(f"frame must be an EnvironmentFrame, got {type(record.frame).__name__}")
    if float(record.rotate) != 0.0:
        raise UsageError("give the environment's rotation as rotate or in its frame, not both")


def chain_for_roughness(roughness_values, max_base_size: int = 256):
    """Level sharpness and base size of the chain that the given roughness values need.

    The range comes from :func:`sgbake.brdf.sharpness.lookup_sharpness_range` and is laid on the
    ladder of :func:`sgbake.lighting.prefilter.ladder_levels`. Returns ``([], 0)`` when nothing is
    specular.
    """
    from sgbake.brdf.sharpness import lookup_sharpness_range
    from sgbake.lighting.prefilter import ladder_levels

    span = lookup_sharpness_range(roughness_values)
    if span is None:
        return [], 0
    return ladder_levels(span[0], span[1], max_base_size)
