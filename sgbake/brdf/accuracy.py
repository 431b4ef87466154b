"""Accuracy of a lobe LUT against quadrature of the exact BRDF.

For a light ``L`` the exact reflected radiance is ``∫ rho_s(wi, wo) max(0, n.wi) L(wi) dwi``
(Iwasaki 2013, eq. (15)), computed here by :func:`sgbake.testing.integrate_sphere` (graded
Gauss-Legendre in ``1 - cos`` times a periodic trapezoid in azimuth) on the BRDF itself, sharing
nothing with the fit. The LUT's answer is ``Σ_j ∫ G_j L``: for an SG light the exact SG inner
product (:func:`sgbake.sg.inner_product`, Iwasaki 2013, eq. (8)-(9)), for an environment map the
same quadrature as the exact side (the map is a bilinear function on the sphere, so both converge).

Error measures (docs/brdf.md, "Accuracy"):

* SG light of sharpness ``eta_L``: ``|approx - exact| / exact_r``, where ``exact_r`` is the exact
  response to the same light centred on the mirror direction, maximised over light directions
  (the mirror direction and rings around it at 1 and 2 lobe widths, some below the horizon);
* environment map: the plain relative error of the reflected radiance (luminance), maximised over
  surface orientations; with ``horizon=True`` the lobes are cut at the local horizon first, as
  the runtime's visibility does.

Everything is in the local frame of :mod:`sgbake.brdf.fit` (``n = +Z``, view in the x-z plane)
and goes through the LUT's public :meth:`~sgbake.brdf.lut.Lut.lobes`, so it includes the error
of bilinear interpolation between texels at off-node angles and roughness values.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from sgbake import sg
from sgbake.brdf import models
from sgbake.testing import integrate_sphere

N = np.array([0.0, 0.0, 1.0])


def _frame(cos_o):
    s = math.sqrt(max(1.0 - cos_o * cos_o, 0.0))
    wo = np.array([s, 0.0, cos_o])
    r = np.array([-s, 0.0, cos_o])
    return wo, r


def brdf_sharpness(roughness, cos_o):
    """Rough SG sharpness of the reflected lobe, ``1 / (2 alpha^2 max(cos_o, 0.1))``, used only to
    grade quadrature and size the rings of test lights."""
    a = float(models.alpha_from_roughness(roughness))
    return 1.0 / (2.0 * a * a * max(cos_o, 0.1))


def _cosine_brdf(model, wo, roughness, f0):
    def f(w):
        return models.evaluate(model, w, wo[None], N[None], roughness, f0=f0) * np.maximum(w[:, 2], 0.0)

    return f


def exact_sg_response(model, cos_o, roughness, light_axis, light_sharpness, f0=None, n_azimuth=128):
    """``∫ rho_s cos G_L`` for a unit-amplitude SG light, by quadrature about the sharper of the
    two lobes (the light's axis or the mirror direction)."""
    wo, r = _frame(cos_o)
    eta_b = brdf_sharpness(roughness, cos_o)
    f_brdf = _cosine_brdf(model, wo, roughness, f0)
    light_axis = np.asarray(light_axis, float)

    def f(w):
        return f_brdf(w) * sg.evaluate(w, light_axis, light_sharpness, 1.0)

    if light_sharpness >= eta_b:
        return float(integrate_sphere(f, light_axis, light_sharpness, n_azimuth=n_azimuth))
    return float(integrate_sphere(f, r, eta_b, n_azimuth=n_azimuth))


def lut_sg_response(lut, cos_o, roughness, light_axis, light_sharpness, f0=None):
    """The LUT's response to a unit SG light for a view at ``cos_o``
    (:meth:`sgbake.brdf.lut.Lut.response`: ``Σ_j ∫ G_j G_L``, times the clamped cosine for the
    exact-cosine variant)."""
    wo, _ = _frame(cos_o)
    return float(lut.response(N, wo, roughness, f0, np.asarray(light_axis, float), light_sharpness))


def light_directions(cos_o, roughness, light_sharpness, rings=(1.0, 2.0), azimuths=4):
    """The mirror direction and rings about it at multiples of the combined lobe width
    ``sqrt(1/eta_b + 1/eta_L)`` (radians), ``azimuths`` directions per ring (the first in the
    plane of incidence towards the normal, the rest turned by ``2 pi / azimuths``)."""
    _, r = _frame(cos_o)
    width = math.sqrt(1.0 / brdf_sharpness(roughness, cos_o) + 1.0 / light_sharpness)
    u = np.array([r[2], 0.0, -r[0]])  # in the plane of incidence, perpendicular to r
    v = np.array([0.0, 1.0, 0.0])
    out = [r]
    for k in rings:
        ang = min(k * width, 0.5 * math.pi)
        for m in range(azimuths):
            phi = 2.0 * math.pi * m / azimuths
            out.append(math.cos(ang) * r + math.sin(ang) * (math.cos(phi) * u + math.sin(phi) * v))
    return np.asarray(out)


def sg_light_errors(luts, model, cos_o, roughness, light_sharpness, f0=None, n_azimuth=96):
    """Largest ``|approx - exact| / exact_r`` over :func:`light_directions`, for each LUT.

    The exact responses are computed once and shared by every LUT in ``luts``.
    """
    dirs = light_directions(cos_o, roughness, light_sharpness)
    exact = np.array([exact_sg_response(model, cos_o, roughness, d, light_sharpness, f0, n_azimuth)
                      for d in dirs])
    ref = exact[0] if exact[0] > 0 else max(exact.max(), 1e-300)
    out = []
    for lut in luts:
        approx = np.array([lut_sg_response(lut, cos_o, roughness, d, light_sharpness, f0) for d in dirs])
        out.append(float(np.max(np.abs(approx - exact)) / ref))
    return out


def sg_light_error(lut, model, cos_o, roughness, light_sharpness, f0=None):
    """:func:`sg_light_errors` for one LUT."""
    return sg_light_errors([lut], model, cos_o, roughness, light_sharpness, f0)[0]


# --------------------------------------------------------------------------------------------
# environment maps
# --------------------------------------------------------------------------------------------

def downsample(pixels, height: int):
    """Box-filter a lat-long map ``(H, W, C)`` to ``height`` rows (``2 height`` columns)."""
    pixels = np.asarray(pixels, np.float64)
    h, w = pixels.shape[:2]
    fy, fx = h // height, w // (2 * height)
    pixels = pixels[: height * fy, : 2 * height * fx]
    return pixels.reshape(height, fy, 2 * height, fx, -1).mean(axis=(1, 3))


def latlong_lookup(pixels, directions):
    """Bilinear radiance of a lat-long map at ``directions`` ``(..., 3)`` (wraps in u)."""
    from scipy.ndimage import map_coordinates

    from sgbake.sphere import direction_to_latlong

    h, w = pixels.shape[:2]
    u, v = direction_to_latlong(directions)
    x = u * w - 0.5
    y = np.clip(v * h - 0.5, 0.0, h - 1.0)
    padded = np.concatenate([pixels[:, -1:], pixels, pixels[:, :1]], axis=1)
    coords = np.stack([y.ravel(), (x + 1.0).ravel()])
    out = [map_coordinates(padded[..., c], coords, order=1, mode="nearest") for c in range(pixels.shape[2])]
    return np.stack(out, axis=-1).reshape(np.shape(u) + (pixels.shape[2],))


_LUMA = np.array([0.2126, 0.7152, 0.0722])


def envmap_errors(luts, model, pixels, cos_o, roughness, orientations=4, f0=None, n_azimuth=96,
                  horizon=False):
    """Largest relative error of the reflected luminance over surface ``orientations``, per LUT.

    Each orientation puts the local frame's normal at a spherical-Fibonacci direction (with the
    view azimuth turned by the golden angle), so the lobes meet different parts of the map. The
    exact and every LUT's integrand share one set of quadrature nodes (and map lookups).

    ``horizon=True`` multiplies the lobes by the local horizon ``[n.w > 0]`` first, as the
    runtime's visibility does (docs/conventions.md: visibility includes the local horizon); without it an SG
    lobe also gathers light from below the surface, which the BRDF never does.
    """
    from sgbake.sphere import fibonacci_directions, orthonormal_basis

    luma = (np.asarray(pixels, np.float64)[..., :3] @ _LUMA)[..., None]
    wo, r = _frame(cos_o)
    eta_b = brdf_sharpness(roughness, cos_o)
    lobe_sets = [lut.lobes(N, wo, roughness, f0) for lut in luts]
    f_brdf = _cosine_brdf(model, wo, roughness, f0)
    worst = np.zeros(len(luts))
    for k, normal in enumerate(fibonacci_directions(orientations)):
        t, b = orthonormal_basis(normal)
        phi = 2.399963 * k
        tx = math.cos(phi) * t + math.sin(phi) * b
        ty = np.cross(normal, tx)
        rot = np.stack([tx, ty, normal], axis=-1)  # local -> world (columns)

        def integrand(w):
            light = latlong_lookup(luma, w @ rot.T)[..., 0]
            cols = [f_brdf(w) * light]
            for lut, (axis, eta, amp) in zip(luts, lobe_sets):
                g = sum(sg.evaluate(w, axis[j], eta[j], amp[j]) for j in range(axis.shape[0]))
                if lut.exact_cosine:
                    g = g * np.maximum(w[:, 2], 0.0)
                if horizon:
                    g = np.where(w[:, 2] > 0.0, g, 0.0)
                cols.append(g * light)
            return np.stack(cols, axis=-1)

        values = integrate_sphere(integrand, r, eta_b, n_azimuth=n_azimuth)
        exact = values[0]
        if exact > 0:
            worst = np.maximum(worst, np.abs(values[1:] - exact) / exact)
    return [float(x) for x in worst]


def envmap_error(lut, model, pixels, cos_o, roughness, orientations=4, f0=None):
    """:func:`envmap_errors` for one LUT."""
    return envmap_errors([lut], model, pixels, cos_o, roughness, orientations, f0)[0]


# --------------------------------------------------------------------------------------------
# interpolation
# --------------------------------------------------------------------------------------------

def interpolation_error(lut, model, samples=None):
    """Relative L2 distance between the interpolated lobes at cell midpoints and a direct fit there.

    The L2 norm is taken on the fit's own quadrature grid (:func:`sgbake.brdf.fit.slice_nodes`) and
    divided by the norm of the target. Returns ``{(cos, roughness): (interpolated, direct)}``
    where each value is the lobes' relative L2 error against the target, so their difference is
    what interpolation costs.
    """
    from sgbake.brdf import fit

    n_cos, n_rough = lut.resolution
    if samples is None:
        ci = np.linspace(0, n_cos - 2, 4).astype(int)
        ki = np.linspace(0, n_rough - 2, 4).astype(int)
        samples = [((i + 0.5) / (n_cos - 1),
                    lut.roughness_range[0] + (lut.roughness_range[1] - lut.roughness_range[0]) * (k + 0.5) / (n_rough - 1))
                   for k in ki for i in ci]
    out = {}
    for cos_o, rough in samples:
        cos_o = max(cos_o, 0.05)
        wo, _ = _frame(cos_o)
        alpha = float(models.alpha_from_roughness(rough))
        wi, w = fit.slice_nodes(cos_o, alpha, 32)
        fa, fb = fit.slice_targets(model, cos_o, rough, wi, lut.variant)
        target = fa + fb
        if lut.variant == "seed":
            target = target * np.maximum(wi[:, 2], 0.0)
        norm = math.sqrt(np.sum(w * target * target))

        def rel(axis, eta, amp):
            # (seed lobes already include the cosine SG, so every variant approximates rho cos)
            g = sum(sg.evaluate(wi, axis[j], eta[j], amp[j]) for j in range(axis.shape[0]))
            if lut.exact_cosine:
                g = g * np.maximum(wi[:, 2], 0.0)
            return math.sqrt(np.sum(w * (g - target) ** 2)) / norm

        interp = rel(*lut.lobes(N, wo, rough))
        direct = fit.fit_slice(model, cos_o, rough, lut.lobe_count, lut.variant)
        phi = math.acos(cos_o) + direct.delta
        axes = np.stack([-np.sin(phi), np.zeros_like(phi), np.cos(phi)], axis=-1)
        amp = direct.a + direct.b
        out[(round(cos_o, 4), round(rough, 4))] = (interp, rel(axes, direct.sharpness, amp))
    return out


# --------------------------------------------------------------------------------------------
# a floor under the SG-light error of any in-plane lobe set
# --------------------------------------------------------------------------------------------

@numba.njit(cache=True)
def _concave_gap(u, f):
    """``max (f - env)`` over the points, ``env`` the greatest convex minorant of ``f(u)`` (the lower
    convex hull of the points ``(u, f)``, ``u`` increasing; Andrew's monotone chain)."""
    n = u.shape[0]
    hull = np.empty(n, np.int64)
    m = 0
    for i in range(n):
        while m >= 2:
            a, b = hull[m - 2], hull[m - 1]
            # drop b while it lies on or above the segment a-i (not strictly below: not convex)
            cross = (u[b] - u[a]) * (f[i] - f[a]) - (f[b] - f[a]) * (u[i] - u[a])
            if cross <= 0.0:
                m -= 1
            else:
                break
        hull[m] = i
        m += 1
    gap = 0.0
    k = 0
    for i in range(n):
        while k < m - 2 and u[hull[k + 1]] <= u[i]:
            k += 1
        a, b = hull[k], hull[k + 1]
        env = f[a] + (f[b] - f[a]) * (u[i] - u[a]) / (u[b] - u[a])
        gap = max(gap, f[i] - env)
    return gap


def in_plane_floor(model, cos_o, roughness, f0=None, n_points: int = 1001, n_circles: int = 91):
    """A lower bound on the SG-light error measure for sharp lights, for *any* lobe set whose axes
    lie in the plane of incidence (any J, any sharpness, any positive amplitudes).

    On a great circle through ``±y`` (perpendicular to the plane of incidence),
    ``w(t) = cos t p + sin t y`` with ``p`` in the plane, every in-plane axis ``a`` has
    ``a . w = (a . p) cos t``, so each lobe ``mu exp(eta (a . w - 1))`` is a convex function of
    ``u = cos t`` and so is any positive sum ``g`` of them. If ``|g - f| <= e`` on the circle, then
    for ``u1 < u < u2`` convexity gives ``f(u) - e <= g(u) <= chord_g(u) <= chord_f(u) + e``, so
    ``e >= (f(u) - chord_f(u)) / 2``: half the largest gap between ``f`` and its greatest convex
    minorant. For a light much sharper than the lobes the measure is ``|g - f| / f(r)`` at the
    light's direction (its response divided by the response at the mirror direction ``r``), so
    the returned ``max over circles of gap / (2 f(r))`` bounds it from below. ``f = rho_s cos``.

    GGX at roughness 1 (``alpha = 1``, D constant) at normal incidence gives
    ``f ∝ 2u / (1 + u)`` on every circle: the floor is ``(sqrt 2 - 1)^2 / 2 = 0.0858``
    (tests/brdf/test_accuracy.py). The bound is loose where the lobe is narrow (its curvature
    shows on a scale the sampled circles do not resolve): it says nothing below roughness 0.5.
    """
    wo, r = _frame(cos_o)
    f_brdf = _cosine_brdf(model, wo, roughness, f0)
    f_r = float(f_brdf(r[None])[0])
    if not f_r > 0:
        return 0.0
    y = np.array([0.0, 1.0, 0.0])
    u = np.linspace(-1.0, 1.0, n_points)
    t = np.arccos(u)
    best = 0.0
    for psi in np.linspace(-0.5 * math.pi, 0.5 * math.pi, n_circles):
        p = np.array([-math.sin(psi), 0.0, math.cos(psi)])
        w = np.cos(t)[:, None] * p[None] + np.sin(t)[:, None] * y[None]
        f = np.nan_to_num(f_brdf(w), nan=0.0, posinf=0.0)
        best = max(best, _concave_gap(u, f) / (2.0 * f_r))
    return best
