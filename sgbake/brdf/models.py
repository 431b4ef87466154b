"""Analytic BRDF models, vectorised, float64, broadcasting over leading dimensions.

Every function takes unit directions of shape ``(..., 3)`` in the world frame: ``wi`` towards the
light, ``wo`` towards the viewer, ``normal`` the shading normal. A BRDF value is returned WITHOUT
the cosine factor ``max(0, n.wi)``; it is 0 where ``n.wi <= 0`` or ``n.wo <= 0``.

Roughness is the artist-facing parameter in [0, 1]; every microfacet model uses
``alpha = roughness**2`` (Burley 2012, "Physically based shading at Disney", section 5.4).
A roughness below :data:`ROUGHNESS_MIN` is clamped to it: alpha -> 0 is a delta distribution that
no finite sampling can represent, and at the clamp the GGX lobe is already narrower (about 0.3
degrees at normal incidence) than a texel of a 1k lat-long map (0.35 degrees).

Fresnel: ``f0=None`` means F = 1 (the mode that matches Mitsuba's ``roughconductor`` without a
material); a scalar or an RGB ``(..., 3)`` ``f0`` selects Schlick's approximation, and an RGB
``f0`` gives an RGB result ``(..., 3)``.
"""

from __future__ import annotations

import numpy as np

#: Smallest roughness the models evaluate (see the module docstring for the reason).
ROUGHNESS_MIN = 0.05

_INV_PI = 1.0 / np.pi

#: Cosines below this are raised to it where a model divides by them (keeps values finite).
_COS_EPS = 1e-9


def _f64(x):
    return np.asarray(x, dtype=np.float64)


def _dot(a, b):
    return np.sum(a * b, axis=-1)


def _normalize(v):
    n = np.sqrt(np.sum(v * v, axis=-1, keepdims=True))
    return v / np.where(n > 0.0, n, 1.0)


def alpha_from_roughness(roughness):
    """``alpha = max(roughness, ROUGHNESS_MIN)**2`` (Burley 2012, section 5.4)."""
    r = np.clip(_f64(roughness), ROUGHNESS_MIN, 1.0)
    return r * r


def _half_vector(wi, wo):
    return _normalize(wi + wo)


def _apply_fresnel(value, f0, cos_d):
    """``value * F`` with ``F = 1`` for ``f0=None``, else Schlick; RGB ``f0`` adds an axis."""
    if f0 is None:
        return value
    f0 = _f64(f0)
    if f0.ndim >= 1 and f0.shape[-1] == 3:
        return value[..., None] * f_schlick(cos_d[..., None], f0)
    return value * f_schlick(cos_d, f0)


# --------------------------------------------------------------------------------------------
# GGX terms (Filament naming: the name says which term)
# --------------------------------------------------------------------------------------------

def d_ggx(cos_h, alpha):
    """GGX / Trowbridge-Reitz normal distribution ``D(h)``.

    Walter et al. 2007, "Microfacet models for refraction through rough surfaces", eq. (33):
    ``D = alpha^2 / (pi (cos_h^2 (alpha^2 - 1) + 1)^2)`` for ``cos_h = n.h > 0``, else 0.
    Normalised so that ``∫ D(h) (n.h) dh = 1`` over the hemisphere (tested).

    Parameters
    ----------
    cos_h : ndarray of shape (...)
        ``n.h``.
    alpha : ndarray of shape (...)
        ``roughness**2`` (not the roughness).
    """
    cos_h, alpha = _f64(cos_h), _f64(alpha)
    a2 = alpha * alpha
    d = cos_h * cos_h * (a2 - 1.0) + 1.0
    return np.where(cos_h > 0.0, a2 / (np.pi * d * d), 0.0)


def lambda_ggx(cos_v, alpha):
    """Smith's auxiliary function ``Lambda`` for GGX (Heitz 2014, "Understanding the
    masking-shadowing function in microfacet-based BRDFs", eq. (72)):
    ``Lambda = (-1 + sqrt(1 + alpha^2 tan^2 theta)) / 2``, written without ``tan`` as
    ``(sqrt(alpha^2 + (1 - alpha^2) c^2) / c - 1) / 2``."""
    c, alpha = np.clip(_f64(cos_v), 1e-300, 1.0), _f64(alpha)
    a2 = alpha * alpha
    return 0.5 * (np.sqrt(a2 + (1.0 - a2) * c * c) / c - 1.0)


def g1_smith_ggx(cos_v, alpha):
    """Smith masking ``G1 = 1 / (1 + Lambda) = 2c / (c + sqrt(alpha^2 + (1 - alpha^2) c^2))``
    (Heitz 2014, eq. (43) with (72)); 0 for ``c <= 0``."""
    c, alpha = _f64(cos_v), _f64(alpha)
    a2 = alpha * alpha
    cc = np.maximum(c, 0.0)
    denom = cc + np.sqrt(a2 + (1.0 - a2) * cc * cc)
    return np.where(c > 0.0, 2.0 * cc / np.where(denom > 0.0, denom, 1.0), 0.0)


def v_smith_ggx_correlated(cos_v, cos_l, alpha):
    """Height-correlated Smith visibility ``V = G2 / (4 n.v n.l)``.

    Heitz 2014, eq. (99), ``G2 = 1 / (1 + Lambda(v) + Lambda(l))``, divided by ``4 n.v n.l`` and
    rearranged as in Filament (Karis/Lagarde, "Moving Frostbite to PBR" 2014, listing 2):
    ``V = 0.5 / (n.l sqrt(n.v^2 (1 - a2) + a2) + n.v sqrt(n.l^2 (1 - a2) + a2))``, exact.
    0 where either cosine is <= 0.
    """
    cv, cl, alpha = _f64(cos_v), _f64(cos_l), _f64(alpha)
    a2 = alpha * alpha
    # Cosines below _COS_EPS are raised to it: V ~ 1/cos at grazing would overflow float64 near
    # cos = 1e-300; the product V cos (what any integral uses) changes by less than 1e-9.
    cvp, clp = np.maximum(cv, _COS_EPS), np.maximum(cl, _COS_EPS)
    gv = clp * np.sqrt(cvp * cvp * (1.0 - a2) + a2)
    gl = cvp * np.sqrt(clp * clp * (1.0 - a2) + a2)
    denom = gv + gl
    ok = (cv > 0.0) & (cl > 0.0)
    return np.where(ok, 0.5 / np.where(denom > 0.0, denom, 1.0), 0.0)


def f_schlick(cos_d, f0):
    """Schlick 1994, "An inexpensive BRDF model for physically-based rendering", eq. (15):
    ``F = f0 + (1 - f0) (1 - cos_d)^5`` with ``cos_d = h.wi`` (= ``h.wo``).

    Linear in ``f0``: ``F = f0 (1 - s) + s`` with ``s = (1 - cos_d)^5``, which is why a LUT can
    store a Fresnel-linear amplitude pair (A, B) and never refit for a coloured ``f0``.
    """
    s = (1.0 - np.clip(_f64(cos_d), 0.0, 1.0)) ** 5
    return _f64(f0) * (1.0 - s) + s


def schlick_weight(cos_d):
    """``s = (1 - cos_d)^5``, the Fresnel weight of the B term: ``F = f0 (1 - s) + s``."""
    return (1.0 - np.clip(_f64(cos_d), 0.0, 1.0)) ** 5


# --------------------------------------------------------------------------------------------
# BRDFs (without the cosine)
# --------------------------------------------------------------------------------------------

def ggx(wi, wo, normal, roughness, f0=None):
    """GGX microfacet specular BRDF ``D V F`` (no cosine factor).

    ``rho = D(h) G2(wi, wo) F(wi.h) / (4 n.wi n.wo) = D V F`` (Walter et al. 2007, eq. (20)),
    with :func:`d_ggx`, the height-correlated :func:`v_smith_ggx_correlated` and
    :func:`f_schlick` (``f0=None``: F = 1), ``alpha = roughness^2``.

    Parameters
    ----------
    wi, wo, normal : ndarray of shape (..., 3)
        Unit directions (broadcast).
    roughness : float or ndarray of shape (...)
        In [0, 1]; clamped below at :data:`ROUGHNESS_MIN`.
    f0 : None, float, ndarray of shape (...) or (..., 3)

    Returns
    -------
    ndarray of shape (...) or (..., 3), float64
    """
    wi, wo, n = _f64(wi), _f64(wo), _f64(normal)
    alpha = alpha_from_roughness(roughness)
    h = _half_vector(wi, wo)
    cl, cv = _dot(n, wi), _dot(n, wo)
    value = d_ggx(_dot(n, h), alpha) * v_smith_ggx_correlated(cv, cl, alpha)
    value = np.where((cl > 0.0) & (cv > 0.0), value, 0.0)
    return _apply_fresnel(value, f0, _dot(wi, h))


def blinn_phong_exponent(roughness):
    """Blinn-Phong exponent equivalent to a Beckmann/GGX width: ``n = 2 / alpha^2 - 2``
    (Walter et al. 2007, section 5.2, the Phong-Beckmann correspondence), ``alpha = roughness^2``.
    """
    alpha = alpha_from_roughness(roughness)
    return 2.0 / (alpha * alpha) - 2.0


def blinn_phong(wi, wo, normal, roughness, exponent=None, f0=None):
    """Normalised Blinn-Phong ``(n + 8) / (8 pi) (n.h)^n`` (no cosine factor).

    Akenine-Möller, Haines, Hoffman 2008, "Real-Time Rendering" 3rd ed., eq. (7.49). The
    exponent is :func:`blinn_phong_exponent` of ``roughness`` unless given. The ``(n+8)/(8 pi)``
    factor is the book's approximate energy normalisation. Measured albedo ``∫ rho cos`` at normal
    incidence: 1.000 (roughness 0.1), 1.008 (0.3), 1.048 (0.5); having no ``1 / (4 n.wo)`` term, it
    falls about as ``cos^2 theta_o`` at oblique views (0.59 at 40 degrees) (tests/brdf).
    """
    wi, wo, n = _f64(wi), _f64(wo), _f64(normal)
    e = blinn_phong_exponent(roughness) if exponent is None else _f64(exponent)
    h = _half_vector(wi, wo)
    cl, cv, ch = _dot(n, wi), _dot(n, wo), _dot(n, h)
    # power through exp/log of the clipped cosine: no 0**0 warning, exactly 0 below the horizon
    value = (e + 8.0) / (8.0 * np.pi) * np.exp(e * np.log(np.clip(ch, 1e-300, 1.0)))
    value = np.where((cl > 0.0) & (cv > 0.0) & (ch > 0.0), value, 0.0)
    return _apply_fresnel(value, f0, _dot(wi, h))


def ward(wi, wo, normal, roughness, f0=None):
    """Isotropic Ward BRDF (no cosine factor).

    Ward 1992, "Measuring and modeling anisotropic reflection", eq. (4):
    ``rho = exp(-tan^2 theta_h / alpha^2) / (4 pi alpha^2 sqrt(cos theta_i cos theta_o))`` with
    ``alpha = roughness^2`` (Ward's RMS slope). ``tan^2 theta_h = (1 - c^2) / c^2``. Ward's
    normalisation is approximate: measured albedo at normal incidence 1.000 (roughness 0.1), 0.976
    (0.3), 0.846 (0.5) (tests/brdf). The value grows without bound as ``cos theta_i cos theta_o -> 0``.
    """
    wi, wo, n = _f64(wi), _f64(wo), _f64(normal)
    alpha = alpha_from_roughness(roughness)
    h = _half_vector(wi, wo)
    cl, cv, ch = _dot(n, wi), _dot(n, wo), _dot(n, h)
    ok = (cl > 0.0) & (cv > 0.0) & (ch > 0.0)
    chs = np.where(ok, np.maximum(ch, _COS_EPS), 1.0)
    tan2 = (1.0 - chs * chs) / (chs * chs)
    a2 = alpha * alpha
    # The 1/sqrt(cos_i cos_o) singularity is evaluated with both cosines raised to _COS_EPS, so the
    # value stays finite (at most 1e9 / (4 pi alpha^2)) where Ward's model is non-physical anyway.
    cc = np.where(ok, np.maximum(cl, _COS_EPS) * np.maximum(cv, _COS_EPS), 1.0)
    value = np.exp(-tan2 / a2) / (4.0 * np.pi * a2 * np.sqrt(cc))
    value = np.where(ok, value, 0.0)
    return _apply_fresnel(value, f0, _dot(wi, h))


def lambert(wi, wo, normal, roughness=None, f0=None):
    """Lambert ``1 / pi`` above both horizons (Lambert 1760); ``roughness`` and ``f0`` ignored.

    Albedo exactly 1.
    """
    wi, wo, n = _f64(wi), _f64(wo), _f64(normal)
    cl, cv = _dot(n, wi), _dot(n, wo)
    return np.where((cl > 0.0) & (cv > 0.0), _INV_PI, 0.0)


# --------------------------------------------------------------------------------------------
# GGX visible-normal sampling
# --------------------------------------------------------------------------------------------

def _local_frame(normal):
    from sgbake.sphere import orthonormal_basis

    return orthonormal_basis(_f64(normal))


def sample_ggx_vndf(normal, wo, roughness, u1, u2):
    """Sample ``wi`` by reflecting ``wo`` about a GGX visible normal.

    Heitz 2018, "Sampling the GGX distribution of visible normals" (JCGT 7(4)), listing 1:
    stretch ``wo`` by alpha, sample the projected hemisphere of the stretched view, unstretch.
    The density of the returned ``wi`` is :func:`pdf_ggx_vndf`.

    Parameters
    ----------
    normal, wo : ndarray of shape (..., 3)
    roughness : float or ndarray of shape (...)
    u1, u2 : ndarray of shape (...)
        Uniform numbers in [0, 1).

    Returns
    -------
    wi : ndarray of shape (..., 3)
        Unit; may point below the horizon (the BRDF is 0 there). For ``n.wo <= 0`` the view is
        first mirrored above the horizon (its pdf is 0 anyway).
    """
    n, wo = _f64(normal), _f64(wo)
    u1, u2 = _f64(u1), _f64(u2)
    alpha = alpha_from_roughness(roughness)
    shape = np.broadcast_shapes(n.shape, wo.shape, np.shape(alpha) + (1,), u1.shape + (1,), u2.shape + (1,))
    n = np.broadcast_to(n, shape)
    wo = np.broadcast_to(wo, shape)
    alpha = np.broadcast_to(alpha, shape[:-1])
    t, b = _local_frame(n)
    ve = np.stack([_dot(wo, t), _dot(wo, b), np.abs(_dot(wo, n))], axis=-1)
    vh = _normalize(np.stack([alpha * ve[..., 0], alpha * ve[..., 1], ve[..., 2]], axis=-1))
    lensq = vh[..., 0] ** 2 + vh[..., 1] ** 2
    inv = np.where(lensq > 0.0, 1.0 / np.sqrt(np.where(lensq > 0.0, lensq, 1.0)), 0.0)
    t1 = np.where((lensq > 0.0)[..., None],
                  np.stack([-vh[..., 1] * inv, vh[..., 0] * inv, np.zeros_like(inv)], axis=-1),
                  np.array([1.0, 0.0, 0.0]))
    t2 = np.cross(vh, t1)
    r = np.sqrt(u1)
    phi = 2.0 * np.pi * u2
    p1 = r * np.cos(phi)
    p2 = r * np.sin(phi)
    s = 0.5 * (1.0 + vh[..., 2])
    p2 = (1.0 - s) * np.sqrt(np.maximum(1.0 - p1 * p1, 0.0)) + s * p2
    nh = (p1[..., None] * t1 + p2[..., None] * t2
          + np.sqrt(np.maximum(1.0 - p1 * p1 - p2 * p2, 0.0))[..., None] * vh)
    ne = _normalize(np.stack([alpha * nh[..., 0], alpha * nh[..., 1],
                              np.maximum(nh[..., 2], 1e-12)], axis=-1))
    m = ne[..., 0:1] * t + ne[..., 1:2] * b + ne[..., 2:3] * n
    wo_up = ve[..., 0:1] * t + ve[..., 1:2] * b + ve[..., 2:3] * n
    wi = 2.0 * _dot(wo_up, m)[..., None] * m - wo_up
    return _normalize(wi)


def pdf_ggx_vndf(wi, wo, normal, roughness):
    """Density (per solid angle of ``wi``) of :func:`sample_ggx_vndf`.

    Heitz 2018, eq. (3) and (17): the visible-normal density is
    ``D_wo(h) = G1(wo) max(0, wo.h) D(h) / (n.wo)`` and reflection has the Jacobian
    ``1 / (4 wo.h)``, so ``pdf(wi) = G1(wo) D(h) / (4 n.wo)`` with ``h = normalize(wi + wo)``.
    It integrates to 1 over the sphere (tested); 0 for ``n.wo <= 0``.
    """
    wi, wo, n = _f64(wi), _f64(wo), _f64(normal)
    alpha = alpha_from_roughness(roughness)
    h = _half_vector(wi, wo)
    cv = _dot(n, wo)
    cvs = np.where(cv > 0.0, cv, 1.0)
    pdf = g1_smith_ggx(cv, alpha) * d_ggx(_dot(n, h), alpha) / (4.0 * cvs)
    return np.where((cv > 0.0) & (_dot(wo, h) > 0.0), pdf, 0.0)


# --------------------------------------------------------------------------------------------
# registry
# --------------------------------------------------------------------------------------------

#: model name -> BRDF function ``f(wi, wo, normal, roughness, f0=None)``.
MODELS = {
    "ggx": ggx,
    "blinn-phong": blinn_phong,
    "ward": ward,
    "lambert": lambert,
}


def evaluate(model: str, wi, wo, normal, roughness, f0=None):
    """The BRDF ``model`` (a key of :data:`MODELS`) at ``(wi, wo)``, without the cosine."""
    from sgbake.errors import UsageError

    try:
        func = MODELS[model]
    except KeyError:
        raise UsageError(f"unknown BRDF model {model!r}; expected one of {', '.join(MODELS)}") from None
    return func(wi, wo, normal, roughness, f0=f0)
