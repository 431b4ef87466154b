"""The lobe count ``sgbake bake`` picks: by the errors the runtime turns into pixels.

The lobes reach a pixel through three terms of the runtime (``runtime_glsl/sgbake/shade.glsl``):

* **irradiance** ``E(n) = ∫ L max(0, n.w) dw``: the diffuse term, each lobe by Tokuyoshi et
  al. 2024's closed form (``sgbake.sg.irradiance_tokuyoshi``, the shader's default);
* **shadowed irradiance** ``∫ L V max(0, n.w) dw`` under an SSDF: the mixture's own, integrated
  exactly (:func:`shadowed_mixture`), is the target; the runtime's estimate of it, Iwasaki 2013
  eq. (16)-(17), ``sum_k E_k(n) V_k`` with ``V_k`` the visible fraction of the product of lobe k
  and the cosine SG read from the SSDF as the runtime reads it
  (:func:`sgbake.visibility.runtime.lobe_visible_fraction`: one great-circle read for a sharp
  product lobe, 32 taps for a broad one, the horizon taken out exactly), is recorded as
  ``shadowed_irradiance_runtime`` but not aimed at: the product approximation has a floor no K
  removes (a lone sharpness-2 sky scores 8.8 % with its exact lobe, a sharpness-200 sun 1.4 %;
  tests/lighting/test_select.py), a property of the shader rather than of the lobe count;
* **Γ_L** ``∫ L G(w; xi, eta, 1) dw`` when the scene has a specular material (Iwasaki 2013,
  eq. (21)), at :data:`GAMMA_SHARPNESS`.

The shadowed term is scored on the SSDF's own model of a shadow: the visible region a great
circle bounds (what one SSDF read at a sharp lobe assumes, ``sgbake.sg.halfspace_fraction``),
joined with the point's horizon, for every pair of :data:`SHADOW_NORMALS` normals and
:data:`SHADOW_PLANES` occluder planes: ``SSDF(w) = min(asin(w.p), asin(w.n))``. Its reference is
the exact texel sum ``sum_texels L Omega [w.p >= 0] max(0, n.w)`` over the map box-reduced to
:data:`SHADOW_WIDTH` columns (energy-preserving, :func:`sgbake.lighting.environment.box_reduce`).
Each error is relative RMSE over its set (normals, axes, or pairs), solid-angle weighted for the
report grid (:mod:`sgbake.lighting.metrics`).

Selection (:func:`select_lobes`): the K of :data:`LADDER` in order (16, then 32) until one meets
every target of :data:`TARGETS`; the next rung fits on a worker thread while the one before is
scored, and is cancelled when that one meets; the K is chosen by a count rather than a clock (the
same map gives the same lobes on any machine, and a bake's cache key names one result); measured
times are in docs/decisions/160-lobe-count-by-pixel-errors.md. When no K tried meets the
targets, the one with the smallest worst ratio error / target is kept and the miss is a warning.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from sgbake import sg, sphere
from sgbake.lighting import metrics

#: The errors a bake aims at, relative RMSE: diffuse irradiance, shadowed irradiance, Γ_L.
TARGETS = {"irradiance": 0.01, "shadowed_irradiance": 0.02, "gamma": 0.05}
#: Lobe counts the bake tries, in order, until one meets every target (:func:`select_lobes`).
LADDER = (16, 32)
#: Γ_L sharpness of a scene with a specular material (none for a diffuse-only scene). The
#: runtime's specular term reads the prefiltered chain, not the lobes (shade.glsl,
#: ``sgShadeSpecular``), so the lobes' Γ_L reaches pixels only where a consumer of
#: ``sgLightRadiance`` stands in for broad reflections; 1 and 10 are the broad end of the
#: materials' range (roughness 0.5 already spans 1..322, ``lookup_sharpness_range``). Fixed values,
#: not the materials' own: a roughness change then re-runs the chain only, never the lobe fit.
GAMMA_SHARPNESS = (1.0, 10.0)
#: Normals and occluder planes of the shadowed-irradiance score (spherical Fibonacci sets).
SHADOW_NORMALS = 32
SHADOW_PLANES = 16
#: Width of the map the shadowed reference sums over.
SHADOW_WIDTH = 512


@dataclasses.dataclass
class PixelReference:
    """The map's exact values at the score's sample points (:func:`pixel_reference`)."""

    irradiance: np.ndarray          # (64, 128, 3) on the report grid
    gamma_sharpness: tuple
    gamma: list                     # per sharpness (64, 128, 3)
    shadow_normals: np.ndarray      # (M, 3), the normal of each pair
    shadow_planes: np.ndarray       # (M, 3), the occluder plane of each pair
    shadowed: np.ndarray            # (M, 3)
    shadow_width: int = SHADOW_WIDTH  # columns of the grid the shadowed sums ran on


def _pairs():
    n = sphere.fibonacci_directions(SHADOW_NORMALS)
    p = sphere.fibonacci_directions(SHADOW_PLANES)
    nn = np.repeat(n, len(p), axis=0)
    pp = np.tile(p, (len(n), 1))
    return nn, pp


def _shadow_grid(width: int):
    """Texel directions and solid angles of the shadow score's grid (``width x width/2``)."""
    h = width // 2
    dirs = sphere.latlong_directions(width, h).reshape(-1, 3)
    omega = np.broadcast_to(sphere.latlong_solid_angles(width, h), (h, width)).reshape(-1)
    return dirs, omega


def _shadowed_sum(values, dirs, omega, normals, planes):
    """``sum_texels values Omega [w.p >= 0] max(0, n.w)`` per pair; ``values (T, 3)``."""
    weighted = np.asarray(values, np.float64) * omega[:, None]
    un, inv_n = np.unique(normals, axis=0, return_inverse=True)
    up, inv_p = np.unique(planes, axis=0, return_inverse=True)
    cos = np.maximum(un @ dirs.T, 0.0)                       # (Nn, T)
    vis = (up @ dirs.T >= 0.0).astype(np.float64)            # (Np, T)
    out = np.stack([(cos * weighted[:, c]) @ vis.T for c in range(3)], axis=-1)   # (Nn, Np, 3)
    return out[inv_n.reshape(-1), inv_p.reshape(-1)]


def shadowed_reference(latlong, normals, planes):
    """``sum_texels L Omega [w.p >= 0] max(0, n.w)`` for each pair ``(normals[i], planes[i])``,
    over the map box-reduced to at most :data:`SHADOW_WIDTH` columns."""
    from sgbake.lighting.bake import fit_map

    img = np.asarray(fit_map(latlong, SHADOW_WIDTH), np.float64)
    dirs, omega = _shadow_grid(img.shape[1])
    return _shadowed_sum(img.reshape(-1, 3), dirs, omega, normals, planes)


#: Lobes at least 2.5 texels of the score's grid wide are integrated under a shadow by texel
#: quadrature on that grid; sharper ones in closed form, their irradiance times their half-space
#: fraction (on the 512 grid: sharpness above 1056, 1.8 degrees wide or less, where the cosine is
#: constant over the lobe and the edge straight; ``halfspace_fraction`` is within 0.001 past 50).
QUADRATURE_TEXELS = 2.5


def shadowed_mixture(axis, sharpness, amplitude, normals, planes, width: int = SHADOW_WIDTH):
    """``∫ f V max(0, n.w)`` of the mixture ``f`` at each pair (module doc): ``(M, 3)``."""
    axis = np.asarray(axis, np.float64)
    eta = np.asarray(sharpness, np.float64)
    mu = np.asarray(amplitude, np.float64)
    texel = np.pi / (width // 2)
    sharp = eta > 1.0 / (QUADRATURE_TEXELS * texel) ** 2
    out = np.zeros((len(normals), 3))
    if np.any(~sharp):
        from sgbake.lighting import _kernels

        dirs, omega = _shadow_grid(width)
        values = _kernels.mixture_evaluate(np.ascontiguousarray(dirs), np.ascontiguousarray(axis[~sharp]),
                                           np.ascontiguousarray(eta[~sharp]), np.ascontiguousarray(mu[~sharp]))
        out += _shadowed_sum(values, dirs, omega, normals, planes)
    if np.any(sharp):
        n = np.asarray(normals, np.float64)[:, None, :]
        p = np.asarray(planes, np.float64)[:, None, :]
        e = sg.irradiance_tokuyoshi(axis[sharp][None], eta[sharp][None], mu[sharp][None], n)   # (M, Ks, 3)
        d = np.arcsin(np.clip(np.sum(axis[sharp][None] * p, axis=-1), -1.0, 1.0))
        out += np.sum(e * sg.halfspace_fraction(eta[sharp][None], d)[..., None], axis=1)
    return out


def shadowed_runtime(axis, sharpness, amplitude, normals, planes):
    """The runtime's shadowed irradiance ``sum_k E_k(n) V_k`` (module doc) at each pair: ``(M, 3)``."""
    from sgbake.visibility.runtime import lobe_visible_fraction

    axis = np.asarray(axis, np.float64)
    eta = np.asarray(sharpness, np.float64)
    mu = np.asarray(amplitude, np.float64)
    n = np.asarray(normals, np.float64)[:, None, :]          # (M, 1, 3)
    p = np.asarray(planes, np.float64)[:, None, :]
    e = sg.irradiance_tokuyoshi(axis[None], eta[None], mu[None], n)    # (M, K, 3)
    pv = eta[None, :, None] * axis[None] + sg.COSINE_SHARPNESS * n     # product lobe, eq. (2)-(4)
    pr = np.linalg.norm(pv, axis=-1)
    paxis = np.where(pr[..., None] > 1e-6, pv / np.maximum(pr, 1e-300)[..., None], n)
    pr = np.maximum(pr, 1e-4)

    def distance(dirs):
        extra = dirs.ndim - 3                                 # a trailing tap axis
        pe = p.reshape(p.shape[:2] + (1,) * extra + (3,))
        ne = n.reshape(n.shape[:2] + (1,) * extra + (3,))
        return np.minimum(np.arcsin(np.clip(np.sum(dirs * pe, axis=-1), -1, 1)),
                          np.arcsin(np.clip(np.sum(dirs * ne, axis=-1), -1, 1)))

    v = lobe_visible_fraction(distance, paxis, pr, np.broadcast_to(n, paxis.shape))
    return np.sum(e * v[..., None], axis=1)


def pixel_reference(latlong, gamma_sharpness=()) -> PixelReference:
    """The map's irradiance and Γ_L on the report grid (:func:`metrics.reference_figures`) and its
    shadowed irradiance at the score's pairs."""
    ref = metrics.reference_figures(latlong, tuple(gamma_sharpness))
    nn, pp = _pairs()
    from sgbake.lighting.bake import fit_map

    width = int(fit_map(latlong, SHADOW_WIDTH).shape[1])
    return PixelReference(ref["irradiance"], ref["gamma_sharpness"], ref["gamma"], nn, pp,
                          shadowed_reference(latlong, nn, pp), width)


def pixel_errors(fit, ref: PixelReference) -> dict:
    """``{"irradiance", "shadowed_irradiance", "gamma"}`` of a fit (``gamma``: the worst over the
    reference's sharpness values, 0 when it has none), plus ``gamma_by_sharpness``."""
    normals = sphere.latlong_directions(metrics.REPORT_GRID, metrics.REPORT_GRID // 2).reshape(-1, 3)
    wgt = metrics._grid_weight()
    shape = ref.irradiance.shape
    e_rt = sg.irradiance_tokuyoshi(fit.axis[None], fit.sharpness[None], fit.amplitude[None],
                                   normals[:, None]).sum(axis=1).reshape(shape)
    out = {"irradiance": metrics._rel(e_rt, ref.irradiance, wgt),
           "shadowed_irradiance": metrics._rel(
               shadowed_mixture(fit.axis, fit.sharpness, fit.amplitude, ref.shadow_normals, ref.shadow_planes,
                                ref.shadow_width),
               ref.shadowed),
           "shadowed_irradiance_runtime": metrics._rel(
               shadowed_runtime(fit.axis, fit.sharpness, fit.amplitude, ref.shadow_normals, ref.shadow_planes),
               ref.shadowed)}
    by = {}
    for eta, g_ref in zip(ref.gamma_sharpness, ref.gamma):
        g = metrics.mixture_gamma(fit.axis, fit.sharpness, fit.amplitude, normals, eta).reshape(shape)
        by[f"{eta:g}"] = metrics._rel(g, g_ref, wgt)
    out["gamma"] = max(by.values(), default=0.0)
    out["gamma_by_sharpness"] = by
    return out


def _worst(errors: dict, targets: dict) -> float:
    """The largest ``error / target`` (at most 1 when every target is met)."""
    return max(errors[name] / targets[name] for name in targets)


def select_lobes(latlong, *, gamma_sharpness=(), targets=None, ladder=LADDER, to_world=None,
                 reference: PixelReference | None = None):
    """Fit the K of ``ladder`` the pixel errors pick (module doc); returns ``(fit, record)``.

    ``record``: ``{"targets", "errors" (of the kept fit), "tried" ({K: errors}), "lobes" (K
    asked), "missed" (names of the targets the kept fit misses), "fit_seconds" (wall, until the
    last rung scored was fitted), "fit_cpu_seconds" (the fits' threads), "reference_seconds"}``.
    ``to_world``: as :func:`sgbake.lighting.fit.fit_mixture` (the errors are scored in the map's
    own frame, where the lobes were fitted).
    """
    targets = dict(TARGETS if targets is None else targets)
    ladder = sorted(int(k) for k in ladder)
    t0 = time.perf_counter()
    ref = pixel_reference(latlong, gamma_sharpness) if reference is None else reference
    t_ref = time.perf_counter() - t0
    fits, errs, cpu, fit_seconds = _climb(latlong, ladder, lambda fit: pixel_errors(fit, ref),
                                          lambda e: _worst(e, targets) <= 1.0)
    met = [k for k in errs if _worst(errs[k], targets) <= 1.0]
    k = min(met) if met else min(errs, key=lambda j: (_worst(errs[j], targets), j))
    fit = fits[k]
    if to_world is not None:
        fit = dataclasses.replace(fit, axis=fit.axis @ np.asarray(to_world, np.float64).T)
    record = {"targets": targets, "lobes": int(k), "errors": errs[k],
              "tried": {str(j): errs[j] for j in sorted(errs)},
              "missed": sorted(name for name in targets if errs[k][name] > targets[name]),
              "gamma_sharpness": [float(e) for e in ref.gamma_sharpness],
              "fit_seconds": fit_seconds, "fit_cpu_seconds": cpu, "reference_seconds": t_ref}
    return fit, record


def _climb(latlong, ladder, score, meets):
    """Fit the rungs of ``ladder`` (ascending) one after the other on a worker thread and score
    them in order until one ``meets`` its ``score``; the next rung starts fitting while the one
    before is scored, and is cancelled (:class:`fit.Cancelled`) when that one meets.

    The same rungs are scored as a plain loop would score them, and each fit is the one a lone
    call makes (its sample sets are built first and then only read), so the kept lobes do not
    depend on the thread. Rungs fitted side by side on two threads were measured slower on this
    shared machine (docs/decisions/221). Returns ``(fits, errors, fit CPU seconds, fit wall
    seconds)``; the wall time runs from the start of the fits until the last one scored was done.
    """
    import concurrent.futures
    import threading

    from sgbake.lighting.fit import Cancelled, fit_mixture, prepare_sample_sets

    t0 = time.perf_counter()
    sample_sets = prepare_sample_sets(latlong, {})  # the rungs fit one map: its sets are built once
    cancel = threading.Event()
    cpu = {}

    def one(k):
        c = time.thread_time()
        try:
            return fit_mixture(latlong, lobes=k, sample_sets=sample_sets, cancel=cancel)
        finally:
            cpu[k] = time.thread_time() - c

    fits, errs, wall = {}, {}, 0.0
    with concurrent.futures.ThreadPoolExecutor(max_workers=1) as pool:
        futures = {k: pool.submit(one, k) for k in ladder}
        try:
            for k in ladder:
                fits[k] = futures[k].result()
                wall = time.perf_counter() - t0
                errs[k] = score(fits[k])
                if meets(errs[k]):
                    break
        finally:
            cancel.set()  # met, or an error: the rungs still running are not wanted
        for k, fut in futures.items():  # the cancelled rungs end at their next evaluation
            if k not in fits:
                try:
                    fut.result()
                except Cancelled:
                    pass
    return fits, errs, float(sum(cpu.values())), wall


def miss_message(record) -> str | None:
    """The one-line warning of a selection that missed a target, else None."""
    if not record.get("missed"):
        return None
    e, t = record["errors"], record["targets"]
    parts = ", ".join(f"{name} {e[name]:.4f} > {t[name]:g}" for name in record["missed"])
    tried = ", ".join(record["tried"])
    return f"lobe count: no K of {tried} meets the pixel-error targets; kept K = {record['lobes']} at {parts}"


__all__ = ["TARGETS", "LADDER", "select_lobes", "pixel_errors", "pixel_reference", "miss_message",
           "GAMMA_SHARPNESS", "shadowed_reference", "shadowed_mixture", "shadowed_runtime"]
