"""Error budget of the runtime: each approximation of ``sgShade`` replaced by its exact counterpart.

For an unoccluded convex object the reference integral of Iwasaki 2013, eq. (13) needs no rays:
``L(x, wo) = Σ_t L_t ρ(w_t, wo) max(0, n·w_t) Ω_t`` over the lat-long map's texels (split into
``sub × sub`` cells of exact solid angle, each carrying its texel's radiance, which is what the
Monte Carlo reference integrates: it samples directions uniformly inside texels). This module
evaluates that quadrature and the runtime's pieces on the same shading points (the reference's
own primary hits), so every approximation can be measured alone and without Monte Carlo noise:

* ``exact``: the quadrature above, GGX (height-correlated Smith, Schlick) + Lambert, the BRDF
  :func:`sgbake.render.reference.ggx_brdf` integrates;
* diffuse: ``kd/π E(n)`` with ``E`` the exact irradiance of the map, of the SG mixture (quadrature
  of the lobes' radiance), Tokuyoshi et al. 2024's closed form per lobe (the runtime), the seed's
  cosine SG, and SH order 2 of the map (Ramamoorthi & Hanrahan 2001; ``sgbake.lighting.metrics``);
* glossy: the J BRDF lobes of the LUT with the exactly convolved light ``∫ L G_j`` over the sphere
  (lobe error alone), clipped to the upper hemisphere (horizon), and with the prefiltered chain
  ``∫G_j · P(ξ_j, η_j)`` (chain error: level spacing, log-η interpolation, cube resolution).

Quadrature error (``sub`` against ``sub = 8`` on 64 x 128 maps, studio_small_03 and venice_sunset,
20 x 20 view rays; :func:`cells` at both ``sub`` values): ``sub = 4``: diffuse 3e-5, GGX 0.2
1.0e-3, GGX 0.5 1.2e-4 relative RMSE; ``sub = 2``: 1.2e-4, 5.4e-3, 6.0e-4.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from sgbake.render.reference import _ggx_terms


@numba.njit(cache=True)
def _quad_cosine(normals, dirs, values, omega, out):
    """``out[p] = Σ_d values[d] max(0, n_p·d) Ω_d`` (irradiance of tabulated radiance)."""
    for p in range(normals.shape[0]):
        a0 = a1 = a2 = 0.0
        for d in range(dirs.shape[0]):
            c = normals[p, 0] * dirs[d, 0] + normals[p, 1] * dirs[d, 1] + normals[p, 2] * dirs[d, 2]
            if c > 0.0:
                w = c * omega[d]
                a0 += values[d, 0] * w
                a1 += values[d, 1] * w
                a2 += values[d, 2] * w
        out[p, 0], out[p, 1], out[p, 2] = a0, a1, a2


@numba.njit(cache=True)
def _quad_ggx(normals, wo, dirs, values, omega, alpha, f0, fresnel, out):
    """``out[p] = Σ_d L_d f_s(d, wo) max(0, n·d) Ω_d``, GGX with height-correlated Smith."""
    for p in range(normals.shape[0]):
        n0, n1, n2 = normals[p, 0], normals[p, 1], normals[p, 2]
        v0, v1, v2 = wo[p, 0], wo[p, 1], wo[p, 2]
        nv = n0 * v0 + n1 * v1 + n2 * v2
        a0 = a1 = a2 = 0.0
        if nv > 0.0:
            for d in range(dirs.shape[0]):
                l0, l1, l2 = dirs[d, 0], dirs[d, 1], dirs[d, 2]
                nl = n0 * l0 + n1 * l1 + n2 * l2
                if nl <= 0.0:
                    continue
                h0, h1, h2 = l0 + v0, l1 + v1, l2 + v2
                hl = math.sqrt(h0 * h0 + h1 * h1 + h2 * h2)
                h0, h1, h2 = h0 / hl, h1 / hl, h2 / hl
                nh = n0 * h0 + n1 * h1 + n2 * h2
                vh = v0 * h0 + v1 * h1 + v2 * h2
                spec, _ = _ggx_terms(nl, nv, nh, vh, alpha, False)
                w = spec * nl * omega[d]
                fw = (1.0 - max(vh, 0.0)) ** 5 if fresnel else 0.0
                a0 += values[d, 0] * w * (f0[0] + (1.0 - f0[0]) * fw)
                a1 += values[d, 1] * w * (f0[1] + (1.0 - f0[1]) * fw)
                a2 += values[d, 2] * w * (f0[2] + (1.0 - f0[2]) * fw)
        out[p, 0], out[p, 1], out[p, 2] = a0, a1, a2


@numba.njit(cache=True)
def _quad_lobes(normals, axis, eta, dirs, values, omega, sphere_out, hemi_out):
    """Per lobe (J, N): ``sphere_out = (Σ L G Ω, Σ G Ω)`` over all cells and ``hemi_out = Σ L G Ω``
    over cells above the point's horizon; ``G = exp(-η |d - ξ|²/2)`` (unit amplitude), windowed
    where ``η (1 - cos) > 40`` (below e^-40 of the peak)."""
    for j in range(axis.shape[0]):
        for p in range(axis.shape[1]):
            x0, x1, x2 = axis[j, p, 0], axis[j, p, 1], axis[j, p, 2]
            e = eta[j, p]
            s0 = s1 = s2 = s3 = h0 = h1 = h2 = 0.0
            for d in range(dirs.shape[0]):
                c = x0 * dirs[d, 0] + x1 * dirs[d, 1] + x2 * dirs[d, 2]
                t = e * (1.0 - c)
                if t > 40.0:
                    continue
                g = math.exp(-t) * omega[d]
                s0 += values[d, 0] * g
                s1 += values[d, 1] * g
                s2 += values[d, 2] * g
                s3 += g
                if normals[p, 0] * dirs[d, 0] + normals[p, 1] * dirs[d, 1] + normals[p, 2] * dirs[d, 2] > 0.0:
                    h0 += values[d, 0] * g
                    h1 += values[d, 1] * g
                    h2 += values[d, 2] * g
            sphere_out[j, p, 0], sphere_out[j, p, 1], sphere_out[j, p, 2], sphere_out[j, p, 3] = s0, s1, s2, s3
            hemi_out[j, p, 0], hemi_out[j, p, 1], hemi_out[j, p, 2] = h0, h1, h2


def cells(latlong, sub: int = 4):
    """Directions ``(M, 3)``, radiance ``(M, 3)`` and exact solid angles ``(M,)`` of the map's
    texels split ``sub × sub`` (each cell keeps its texel's radiance: the piecewise-constant map)."""
    from sgbake.sphere import latlong_directions, latlong_solid_angles

    img = np.asarray(latlong, np.float64)[..., :3]
    h, w = img.shape[:2]
    dirs = latlong_directions(w * sub, h * sub).reshape(-1, 3)
    omega = np.broadcast_to(latlong_solid_angles(w * sub, h * sub), (h * sub, w * sub)).reshape(-1)
    values = np.repeat(np.repeat(img, sub, axis=0), sub, axis=1).reshape(-1, 3)
    return np.ascontiguousarray(dirs), np.ascontiguousarray(values), np.ascontiguousarray(omega)


def exact_irradiance(normals, dirs, values, omega):
    """``E(n) = Σ L max(0, n·d) Ω`` at ``normals (N, 3)``: ``(N, 3)``."""
    out = np.empty((len(normals), 3))
    _quad_cosine(np.ascontiguousarray(normals, np.float64), dirs, np.ascontiguousarray(values, np.float64),
                 omega, out)
    return out


def exact_specular(normals, wo, roughness, f0, dirs, values, omega, fresnel=True):
    """The GGX term of eq. (15) by quadrature: ``(N, 3)`` (alpha = max(roughness, 0.05)^2, as
    the reference)."""
    from sgbake.render.reference import ROUGHNESS_MIN

    out = np.empty((len(normals), 3))
    alpha = max(float(roughness), ROUGHNESS_MIN) ** 2
    _quad_ggx(np.ascontiguousarray(normals, np.float64), np.ascontiguousarray(wo, np.float64), dirs, values,
              omega, alpha, np.asarray(f0, np.float64) * np.ones(3), bool(fresnel), out)
    return out


def lobe_convolutions(normals, axis, sharpness, dirs, values, omega):
    """``∫ L G_j`` over the sphere, ``∫ G_j`` (same quadrature) and ``∫_H L G_j`` over the
    point's upper hemisphere, for lobes ``axis (J, N, 3)``, ``sharpness (J, N)`` of unit
    amplitude: ``(J, N, 3), (J, N), (J, N, 3)``."""
    j, n = sharpness.shape
    sph = np.empty((j, n, 4))
    hemi = np.empty((j, n, 3))
    _quad_lobes(np.ascontiguousarray(normals, np.float64), np.ascontiguousarray(axis, np.float64),
                np.ascontiguousarray(sharpness, np.float64), dirs, values, omega, sph, hemi)
    return sph[..., :3], sph[..., 3], hemi


def exact_image(latlong, hits, size: int, material) -> np.ndarray:
    """The reference integral of eq. (13) on primary ``hits`` (:class:`sgbake.render.reference.Hits`
    of a ``size x size`` camera) by texel quadrature of ``latlong``: no Monte Carlo noise, exact
    for an unoccluded convex object. ``material``: a dict with ``kd``, ``f0``, ``roughness``.
    Returns ``(size, size, 4)`` like ``render_reference`` (alpha 1 where a ray hit)."""
    m = material
    sub = 4 if m["roughness"] < 0.35 and max(m["f0"]) > 0 else 2  # finer cells for sharp lobes
    dirs, vals, om = cells(latlong, sub)
    rgb = np.asarray(m["kd"]) / np.pi * exact_irradiance(hits.shading_normals, dirs, vals, om)
    if max(m["f0"]) > 0:
        rgb = rgb + exact_specular(hits.shading_normals, hits.wo, m["roughness"], m["f0"], dirs, vals, om)
    img = np.zeros((size * size, 4))
    img[hits.mask, :3] = rgb
    img[hits.mask, 3] = 1.0
    return img.reshape(size, size, 4)


def relative_rmse(a, b) -> float:
    """``sqrt(Σ (a - b)^2 / Σ b^2)`` over points and channels (metrics.relative_rmse on arrays)."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    return float(np.sqrt(np.sum((a - b) ** 2) / np.sum(b ** 2)))
