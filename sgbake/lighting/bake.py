"""``bake_environment``: map in, SG lobes + prefiltered chain + ``light.usda`` out.

Outputs are written only after every computation succeeded, each atomically, so a bad map
leaves nothing behind.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import os
from pathlib import Path
import time

import numpy as np

from sgbake import FORMAT_VERSION
from sgbake.errors import UsageError, warn
from sgbake.lighting.chain import LAYOUT, write_prefiltered
from sgbake.lighting.environment import box_reduce, load_environment
from sgbake.lighting.fit import fit_mixture, search_miss
from sgbake.lighting.metrics import fit_errors
from sgbake.lighting.params import ChainParams, LightingParams
from sgbake.lighting.prefilter import prefilter

PREFILTERED_NAME = "prefiltered.exr"
#: The widest map the lobe fit and its error report read: a wider source is box-reduced to it
#: (:func:`sgbake.lighting.environment.box_reduce`, energy-preserving). 2048 x 1024 texels are
#: 0.18 degrees, a fifth of the width of the sharpest lobe a fit of up to 256 lobes placed on
#: the shared 1k maps, and an 8192 x 4096 map read whole in float64 by the fit and its report
#: peaked at 8.2 GB. The chain always reads the full source (its SH projection streams rows).
FIT_WIDTH = 2048
#: The widest map the error report (:func:`sgbake.lighting.metrics.fit_errors`) reads: a wider
#: fitted map is box-reduced to it. The report makes two SH projections and the mixture at every
#: texel, four times the work at 2048 columns; on the 8192 x 4096 sun sky it cost more than the
#: fit at 2048 (15.2 s against 5.2 s in one loaded run) and less at 1024 (decision 161). Maps up
#: to 1024 wide (every shared map and example) are scored as they are.
REPORT_WIDTH = 1024
USD_NAME = "light.usda"


@dataclass
class EnvironmentResult:
    """What :func:`bake_environment` made. Lobe arrays are float64."""

    axis: np.ndarray
    sharpness: np.ndarray
    amplitude: np.ndarray
    prefiltered_path: Path | None
    level_sharpness: list
    usd_path: Path | None
    errors: dict = field(default_factory=dict)
    timings: dict = field(default_factory=dict)
    counts: dict = field(default_factory=dict)


def write_light_usd(path, env_path, axis, sharpness, amplitude, *, prefiltered_path=None,
                    level_sharpness=(), fit_error=None, warnings=()):
    """Write ``light.usda``: a DomeLight textured with the map, with ``SgbakeEnvironmentAPI``."""
    from pxr import Gf, Sdf, Usd, UsdGeom, UsdLux, Vt

    from sgbake.io.atomic import atomic_path

    path = Path(path)
    with atomic_path(path) as tmp:
        stage = Usd.Stage.CreateNew(str(tmp))
        UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
        root = UsdGeom.Xform.Define(stage, "/Environment")
        stage.SetDefaultPrim(root.GetPrim())
        dome = UsdLux.DomeLight.Define(stage, "/Environment/DomeLight")
        rel_env = os.path.relpath(Path(env_path).resolve(), path.parent.resolve())
        dome.CreateTextureFileAttr(Sdf.AssetPath(rel_env if rel_env.startswith("..") else "./" + rel_env))
        dome.CreateTextureFormatAttr(UsdLux.Tokens.latlong)
        prim = dome.GetPrim()
        prim.AddAppliedSchema("SgbakeEnvironmentAPI")
        f3 = Sdf.ValueTypeNames
        prim.CreateAttribute("sgbake:lobes:axis", f3.Vector3fArray, custom=False).Set(
            Vt.Vec3fArray([Gf.Vec3f(*map(float, a)) for a in axis]))
        prim.CreateAttribute("sgbake:lobes:sharpness", f3.FloatArray, custom=False).Set(
            Vt.FloatArray([float(e) for e in sharpness]))
        prim.CreateAttribute("sgbake:lobes:amplitude", f3.Color3fArray, custom=False).Set(
            Vt.Vec3fArray([Gf.Vec3f(*map(float, a)) for a in amplitude]))
        if prefiltered_path is not None:
            rel = os.path.relpath(Path(prefiltered_path).resolve(), path.parent.resolve())
            prim.CreateAttribute("sgbake:prefiltered:file", f3.Asset, custom=False).Set(
                Sdf.AssetPath("./" + rel))
            prim.CreateAttribute("sgbake:prefiltered:sharpness", f3.FloatArray, custom=False).Set(
                Vt.FloatArray([float(e) for e in level_sharpness]))
            prim.CreateAttribute("sgbake:prefiltered:layout", f3.Token, custom=False).Set(LAYOUT)
        if fit_error is not None:
            prim.CreateAttribute("sgbake:lobes:fitError", f3.Float, custom=False).Set(float(fit_error))
        if warnings:
            # what the bake could not reach, for a reader of the layer (customData: no schema change)
            prim.SetCustomDataByKey("sgbake:warnings", Vt.StringArray([str(w) for w in warnings]))
        prim.CreateAttribute("sgbake:formatVersion", f3.Int, custom=False).Set(int(FORMAT_VERSION))
        stage.GetRootLayer().Save()
    return path


def search_warning(fit) -> str | None:
    """The one-line warning of a missed ``--max-error`` target, else None."""
    miss = search_miss(fit)
    if miss is None:
        return None
    return (f"lobe count: no K up to {max(miss['tried'])} reaches radiance error "
            f"{miss['target']:g}; kept K = {fit.lobes} at {miss['reached']:.4f}")


def _search_warnings(fit, env_path) -> list:
    """A missed ``--max-error`` target as a warning (issued, and returned for the layer)."""
    text = search_warning(fit)
    if text is None:
        return []
    warn(text, env_path)
    return [text]


def fit_map(latlong, max_width: int | None = None):
    """The map the fit reads: ``latlong`` itself up to ``max_width`` (default :data:`FIT_WIDTH`),
    else its box reduction by the largest integer factor that divides both sides and keeps at
    least ``max_width`` columns (``latlong`` itself when no such factor exists). ``sgbake light``
    and the bake's lighting task both read the map through it."""
    max_width = FIT_WIDTH if max_width is None else int(max_width)
    h, w = latlong.shape[:2]
    if w <= max_width:
        return latlong
    factor = next((f for f in range(w // max_width, 1, -1) if w % f == 0 and h % f == 0), 1)
    return box_reduce(latlong, factor)


def bake_environment(env_path, out_dir, lighting: LightingParams | None = None, chain: ChainParams | None = None,
                     *, write_usd=True, progress=None) -> EnvironmentResult:
    """Fit, prefilter and write the lighting of one environment map.

    Parameters
    ----------
    env_path : path
        Lat-long or cube map (:func:`~sgbake.lighting.environment.load_environment`).
    out_dir : path
        Receives ``prefiltered.exr`` (when ``chain`` has levels) and ``light.usda`` (``write_usd``).
    lighting : LightingParams, optional
        The lobe fit (default: :data:`LightingParams.STANDALONE_LOBES` lobes).
    chain : ChainParams, optional
        The chain's levels and base size (default: no chain). Its ``rotate`` and ``sanitize``
        must equal ``lighting``'s: one map is read once for both.
    progress : callable, optional
        ``progress(stage_name)`` at the start of each stage.

    Returns
    -------
    EnvironmentResult
    """
    lighting = (lighting or LightingParams()).check()
    chain = (chain or ChainParams(rotate=lighting.rotate, sanitize=lighting.sanitize)).check()
    if (chain.rotate, chain.sanitize) != (lighting.rotate, lighting.sanitize):
        raise UsageError("the chain and the lobes must read the map with the same rotate and sanitize")
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise UsageError(f"output {out_dir} exists and is not a directory")
    timings = {}

    def stage(name):
        if progress is not None:
            progress(name)
        return time.perf_counter()

    t = stage("load")
    latlong, report = load_environment(env_path, rotate=lighting.rotate, sanitize=lighting.sanitize)
    timings["load"] = time.perf_counter() - t

    t = stage("fit")
    work = fit_map(latlong)
    lobes, max_error = lighting.resolved()
    fit = fit_mixture(work, lobes=lobes, max_error=max_error)
    timings["fit"] = time.perf_counter() - t

    warnings_ = _search_warnings(fit, env_path)
    t = stage("errors")
    errors = fit_errors(fit_map(work, REPORT_WIDTH), fit)
    timings["errors"] = time.perf_counter() - t

    levels = None
    if chain.sharpness:
        t = stage("prefilter")
        levels = prefilter(latlong, list(chain.sharpness), chain.base_size)
        timings["prefilter"] = time.perf_counter() - t

    t = stage("write")
    out_dir.mkdir(parents=True, exist_ok=True)
    pre_path = None
    if levels is not None:
        pre_path = write_prefiltered(out_dir / PREFILTERED_NAME, levels, source=str(env_path),
                                     parameters={"rotate": float(chain.rotate), "sanitize": bool(chain.sanitize),
                                                 "base_size": chain.base_size, "methods": levels.methods,
                                                 "source_size": list(report.size)})
    usd_path = None
    if write_usd:
        usd_path = write_light_usd(out_dir / USD_NAME, env_path, fit.axis, fit.sharpness,
                                   fit.amplitude, prefiltered_path=pre_path,
                                   level_sharpness=[] if levels is None else levels.sharpness,
                                   fit_error=errors["radiance"], warnings=warnings_)
    timings["write"] = time.perf_counter() - t
    counts = {"lobes": fit.lobes, "levels": 0 if levels is None else len(levels.levels),
              "level_sizes": [] if levels is None else levels.sizes,
              "fit_size": [int(work.shape[1]), int(work.shape[0])], "warnings": list(warnings_),
              "sanitized": report.sanitized, "source_size": list(report.source_size),
              "layout": report.layout}
    return EnvironmentResult(fit.axis, fit.sharpness, fit.amplitude, pre_path,
                             [] if levels is None else [float(e) for e in levels.sharpness],
                             usd_path, errors, timings, counts)


__all__ = ["bake_environment", "EnvironmentResult", "write_light_usd"]
