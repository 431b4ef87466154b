"""Errors of an SG lighting fit against exact convolutions of the map, and the baselines.

Every figure is relative: ``sqrt(sum w |fit - ref|^2) / sqrt(sum w |ref|^2)`` over RGB.

* **radiance**: over the texels of the full map, ``w`` = exact texel solid angle (the square
  root of the fit's own loss, evaluated at full resolution);
* **irradiance**: ``E(n) = ∫ L(w) max(0, n.w) dw`` over all normals (the centres of a 128 x 64
  lat-long grid, solid-angle weighted), by the SH convolution of :mod:`sgbake.lighting.sh` that
  equals the brute-force texel sum with the clamped cosine truncated at degree 128 (relative
  error of that truncation about 3e-4); the fit's is the mixture's own irradiance, by the same
  clamped-cosine kernel applied to each lobe's zonal (Funk-Hecke) series (:func:`mixture_irradiance`,
  truncated at the same degree), so the figure is the fit's error and not a quadrature's, also
  for a lobe narrower than a texel (a sun on a small map). ``irradiance_texels`` is the same
  convolution of the mixture sampled at the texel centres (it differs from ``irradiance`` only
  where a lobe is narrower than a texel: measured at K = 32 on moonless_golf 1024x512, whose moon
  is two texels, 6.7 % against 0.71 %), ``irradiance_runtime`` uses the runtime's closed form
  (Tokuyoshi et al. 2024, ``sgbake.sg.irradiance_tokuyoshi``, error at most 0.0013 of each lobe's
  energy on top of the fit's);
* **gamma**: ``Γ_L(xi, eta) = ∫ L G(w; xi, eta, 1) dw`` (Iwasaki 2013, eq. (21)) at several
  sharpness values over the same grid of axes: the map's by the same SH convolution with the
  SG's zonal factors (truncated below 1e-7), the mixture's exactly (the SG inner product,
  eq. (8)-(9)).

Baselines, solved on the same sample set as the free fit and scored with the same code:

* :func:`sgbake.lighting.fit.fixed_layout_fit`: K lobes on a spherical-Fibonacci layout with one shared sharpness and
  non-negative least-squares amplitudes (BakingLab, Probulator); the shared sharpness is the best
  of a grid, which makes the baseline as strong as that family gets;
* :func:`sh_irradiance`: the map projected on spherical harmonics of bands ``0..order`` and
  convolved with the clamped cosine (Ramamoorthi & Hanrahan 2001, "An efficient representation for
  irradiance environment maps", eq. (8): ``A_0 = pi, A_1 = 2 pi / 3, A_2 = pi / 4, A_3 = 0,
  A_4 = -pi / 24``).
"""

from __future__ import annotations

import numpy as np

from sgbake import sg, sphere
from sgbake.lighting import _kernels

#: Sharpness values of the Γ_L error report.
GAMMA_SHARPNESS = (1.0, 10.0, 100.0, 1000.0)


def _rel(fit, ref, weight=None):
    d = np.asarray(fit, np.float64) - np.asarray(ref, np.float64)
    r = np.asarray(ref, np.float64)
    if weight is None:
        return float(np.sqrt(np.sum(d * d) / max(np.sum(r * r), 1e-300)))
    w = np.asarray(weight, np.float64)[..., None]
    return float(np.sqrt(np.sum(w * d * d) / max(np.sum(w * r * r), 1e-300)))


def _texels(latlong):
    h, w = latlong.shape[:2]
    dirs = np.ascontiguousarray(sphere.latlong_directions(w, h).reshape(-1, 3))
    omega = np.ascontiguousarray(np.broadcast_to(sphere.latlong_solid_angles(w, h), (h, w)).reshape(-1))
    return dirs, omega


def mixture_on_map(latlong, axis, sharpness, amplitude):
    """The mixture evaluated at every texel centre: ``(H, W, 3)`` float64."""
    dirs, _ = _texels(latlong)
    out = _kernels.mixture_evaluate(dirs, np.ascontiguousarray(axis, np.float64),
                                    np.ascontiguousarray(sharpness, np.float64),
                                    np.ascontiguousarray(amplitude, np.float64))
    return out.reshape(latlong.shape[:2] + (3,))


def _lobes(fit):
    return fit.axis, fit.sharpness, fit.amplitude


def radiance_error(latlong, fit, values=None) -> float:
    """Solid-angle-weighted relative L2 of radiance over the full map."""
    img = np.asarray(latlong, np.float64)
    values = mixture_on_map(img, *_lobes(fit)) if values is None else values
    _, omega = _texels(img)
    return _rel(values.reshape(-1, 3), img.reshape(-1, 3), omega)


def _cosine_zonal(lmax: int):
    """Funk-Hecke factors of ``max(0, t)``: ``2 pi ∫_0^1 t P_l(t) dt`` (Ramamoorthi & Hanrahan
    2001, eq. (7)-(8)): ``pi, 2 pi/3``, 0 for odd l > 1, and for even l
    ``2 pi (-1)^(l/2 - 1) / ((l + 2)(l - 1)) * l! / (2^l ((l/2)!)^2)``."""
    from scipy.special import gammaln

    out = np.zeros(lmax + 1)
    out[0] = np.pi
    if lmax >= 1:
        out[1] = 2.0 * np.pi / 3.0
    for l in range(2, lmax + 1, 2):
        log_c = gammaln(l + 1) - l * np.log(2.0) - 2.0 * gammaln(l // 2 + 1)
        out[l] = 2.0 * np.pi * (-1.0) ** (l // 2 - 1) / ((l + 2.0) * (l - 1.0)) * np.exp(log_c)
    return out


#: Degree of the SH convolution of the irradiance reference. The clamped cosine's factors fall
#: as l^-2.5, so the truncated kernel's relative L2 error is about 3e-4 at degree 128.
IRRADIANCE_DEGREE = 128
#: Normals (and Γ_L axes) of the error report: the centres of a 128 x 64 lat-long grid,
#: weighted by solid angle.
REPORT_GRID = 128


def _convolve_zonal(latlong, kernel, coeff=None):
    """Zonal convolution of a map, on the report grid: ``(64, 128, C)``. Equal to the brute-force
    texel sum with the kernel truncated at ``len(kernel) - 1`` (:mod:`sgbake.lighting.sh`).
    ``coeff``: the map's SH coefficients to at least that degree, when already projected (the
    lower degrees of a projection are the projection to a lower degree)."""
    from sgbake.lighting import sh

    lmax = len(kernel) - 1
    if coeff is None:
        coeff = sh.project_latlong(np.asarray(latlong, np.float64), lmax)
    return sh.synthesise_latlong(coeff[:lmax + 1, :lmax + 1], kernel, REPORT_GRID, REPORT_GRID // 2)


def _grid_weight():
    return np.broadcast_to(sphere.latlong_solid_angles(REPORT_GRID, REPORT_GRID // 2),
                           (REPORT_GRID // 2, REPORT_GRID))


def irradiance_map(latlong, coeff=None):
    """``E(n) = ∫ L max(0, n.w)`` of a map at the report grid's normals: ``(64, 128, 3)``."""
    return _convolve_zonal(latlong, _cosine_zonal(IRRADIANCE_DEGREE), coeff)


def _gamma_degree(sharpness):
    from sgbake.lighting import sh

    return sh.sg_band_limit(sharpness, 1e-7)


def gamma_map(latlong, sharpness, coeff=None):
    """``Γ_L(xi, eta) = ∫ L G(w; xi, eta, 1)`` at the report grid's axes: ``(64, 128, 3)``."""
    from sgbake.lighting import sh
    from sgbake.sg import integral

    lmax = _gamma_degree(sharpness)
    return _convolve_zonal(latlong, sh.sg_zonal_kernel(sharpness, lmax) * float(integral(sharpness, 1.0)), coeff)


def mixture_irradiance(axis, sharpness, amplitude, normals, lmax: int = IRRADIANCE_DEGREE):
    """The mixture's irradiance ``∫ f(w) max(0, n.w) dw`` at ``normals (M, 3)``: ``(M, 3)``.

    Funk-Hecke per lobe: ``E(n) = mu ∫G sum_l (2l + 1) / (4 pi) k_l(eta) c_l P_l(n.xi)`` with
    ``k_l`` the SG's normalised zonal factors (:func:`sgbake.lighting.sh.sg_zonal_kernel`) and
    ``c_l`` the clamped cosine's (:func:`_cosine_zonal`), truncated at ``lmax`` like the map's
    reference (so both carry the same truncation); exact for lobes of any sharpness.
    """
    from sgbake.lighting import sh

    axis = np.asarray(axis, np.float64)
    eta = np.asarray(sharpness, np.float64)
    mu = np.asarray(amplitude, np.float64)
    c = _cosine_zonal(lmax)
    l = np.arange(lmax + 1)
    # per lobe and band: (2l + 1) / (4 pi) k_l(eta) c_l, zero for the odd bands past 1
    coef = np.stack([sh.sg_zonal_kernel(float(e), lmax) for e in eta], axis=1)   # (L+1, K)
    coef *= ((2 * l + 1) / (4.0 * np.pi) * c)[:, None]
    t = np.clip(np.asarray(normals, np.float64) @ axis.T, -1.0, 1.0)             # (M, K)
    p_prev, p = np.ones_like(t), t
    acc = coef[0] + coef[1] * t
    for n in range(1, lmax):
        p_prev, p = p, ((2 * n + 1) * t * p - n * p_prev) / (n + 1)
        if coef[n + 1].any():
            acc += coef[n + 1] * p
    return acc @ (mu * sg.integral(eta, 1.0)[:, None])


def mixture_gamma(axis, sharpness, amplitude, axes, eta: float):
    """``Γ_f(x, eta) = ∫ f(w) G(w; x, eta, 1) dw`` of the mixture at ``axes (M, 3)``: ``(M, 3)``,
    exact (Iwasaki 2013, eq. (8)-(9), :func:`sgbake.sg.inner_product`)."""
    axes = np.asarray(axes, np.float64)
    ip = sg.inner_product(axes[:, None, :], np.full((1, 1), float(eta)), 1.0,
                          np.asarray(axis, np.float64)[None], np.asarray(sharpness, np.float64)[None], 1.0)
    return ip @ np.asarray(amplitude, np.float64)


def fit_errors(latlong, fit, *, gamma_sharpness=GAMMA_SHARPNESS, reference=None) -> dict:
    """All errors of a fit (module doc). ``reference`` (from :func:`reference_figures`) saves
    recomputing the map's convolutions when several fits of one map are scored.

    The fit's irradiance and Γ_L are the same convolutions applied to the mixture sampled at the
    map's texels, so each figure measures the fit and not a quadrature.
    """
    img = np.asarray(latlong, np.float64)
    ref = reference_figures(img, gamma_sharpness) if reference is None else reference
    values = mixture_on_map(img, *_lobes(fit))
    out = {"radiance": radiance_error(img, fit, values)}
    wgt = _grid_weight()
    diff = values - img
    e_diff = irradiance_map(diff)
    out["irradiance_texels"] = _rel(ref["irradiance"] + e_diff, ref["irradiance"], wgt)
    normals = sphere.latlong_directions(REPORT_GRID, REPORT_GRID // 2).reshape(-1, 3)
    shape = ref["irradiance"].shape
    e_fit = mixture_irradiance(fit.axis, fit.sharpness, fit.amplitude, normals).reshape(shape)
    out["irradiance"] = _rel(e_fit, ref["irradiance"], wgt)
    e_rt = sg.irradiance_tokuyoshi(fit.axis[None], fit.sharpness[None], fit.amplitude[None],
                                   normals[:, None]).sum(axis=1).reshape(shape)
    out["irradiance_runtime"] = _rel(e_rt, ref["irradiance"], wgt)
    out["gamma"] = {}
    for eta, g_ref in zip(ref["gamma_sharpness"], ref["gamma"]):
        g_fit = mixture_gamma(fit.axis, fit.sharpness, fit.amplitude, normals, eta).reshape(shape)
        out["gamma"][f"{eta:g}"] = _rel(g_fit, g_ref, wgt)
    return out


def reference_figures(latlong, gamma_sharpness=GAMMA_SHARPNESS) -> dict:
    """The map's exact irradiance and Γ_L on the report grid."""
    from sgbake.lighting import sh

    img = np.asarray(latlong, np.float64)
    # one projection to the highest degree any figure needs, shared (it was one per figure)
    lmax = max([IRRADIANCE_DEGREE] + [_gamma_degree(e) for e in gamma_sharpness])
    coeff = sh.project_latlong(img, lmax)
    return {"irradiance": irradiance_map(img, coeff),
            "gamma_sharpness": tuple(float(e) for e in gamma_sharpness),
            "gamma": [gamma_map(img, e, coeff) for e in gamma_sharpness]}


# --------------------------------------------------------------------------------------------
# baselines
# --------------------------------------------------------------------------------------------

#: Ramamoorthi & Hanrahan 2001, eq. (8): the clamped cosine's zonal factors, bands 0..4.
_COSINE_BANDS = np.array([np.pi, 2.0 * np.pi / 3.0, np.pi / 4.0, 0.0, -np.pi / 24.0])


def sh_irradiance(latlong, normals, order: int):
    """Irradiance from the map's SH projection of bands ``0..order`` (order <= 4): ``(N, 3)``."""
    from sgbake.lighting.sh import real_sh_basis

    if not 0 <= order <= 4:
        raise ValueError("order must be in 0..4")
    img = np.asarray(latlong, np.float64)
    h, w = img.shape[:2]
    dirs, omega = _texels(img)
    basis = real_sh_basis(dirs, order)                                   # (N, (o+1)^2)
    coeff = basis.T @ (img.reshape(-1, 3) * omega[:, None])              # ((o+1)^2, 3)
    scale = np.concatenate([np.full(2 * l + 1, _COSINE_BANDS[l]) for l in range(order + 1)])
    return real_sh_basis(normals, order) @ (coeff * scale[:, None])


def sh_irradiance_error(latlong, order: int, reference=None) -> float:
    """Relative RMSE of :func:`sh_irradiance` over the report grid's normals."""
    ref = reference_figures(latlong, ()) if reference is None else reference
    normals = sphere.latlong_directions(REPORT_GRID, REPORT_GRID // 2).reshape(-1, 3)
    e = sh_irradiance(latlong, normals, order).reshape(ref["irradiance"].shape)
    return _rel(e, ref["irradiance"], _grid_weight())
