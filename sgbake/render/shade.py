"""Python twin of ``runtime_glsl/sgbake/shade.glsl``: ``sg_shade`` ↔ ``sgShade``, float64.

The same math, term by term, so a GL render can be checked pixel by pixel (tests/render/
test_shade_parity.py) and so pipelines can shade points without a GPU:

* diffuse (Iwasaki 2013, eq. (14), (16)-(17)): ``kd/pi Σ_k E_k(n) V_k`` with ``E_k`` from
  :func:`sgbake.sg.irradiance_tokuyoshi` (or :func:`sgbake.sg.irradiance_inner_product`, the
  seed's cosine SG) and ``V_k`` asked for the product lobe ``G_k × cosine SG``;
* specular (eq. (15), (18)-(21)): lobes from :meth:`sgbake.brdf.lut.Lut.lobes` (the twin of
  ``sgBrdfLobe``), each ``∫G_j P(xi_j, eta_j) V_j``;
* ``P``: the chain's seamless bilinear levels (:meth:`sgbake.lighting.PrefilteredEnvironment.sample_level`)
  blended between the two levels that bracket ``eta`` linearly in ``sqrt(eta)`` (the twin of
  lighting.glsl's ``sgPrefilteredSqrtBlend``, shade.glsl's default) or in ``log eta``
  (``blend="log"``: the chain reader's ``sample``, the twin of ``sgPrefiltered``), clamped at
  the ends; with no chain (``lighting.prefiltered is None``) the
  specular term is 0, as the GPU's J = 0.

Visibility is a callable ``visibility(axis, sharpness) -> (...)`` (default: 1, unoccluded), the
twin of the ``SGBAKE_SHADE_VISIBILITY`` hook.
"""

from __future__ import annotations

import numpy as np

from sgbake import sg
from sgbake.errors import UsageError


def prefiltered(lighting, axis, sharpness, blend: str = "log"):
    """``P(xi, eta)`` from the lighting's chain at ``axis (..., 3)``, ``sharpness (...)``:
    ``(..., 3)`` float64.

    ``blend="log"``: the chain reader's own lookup (linear in ``log eta`` between the bracketing
    levels, the twin of lighting.glsl's ``sgPrefiltered``); ``blend="sqrt"``: the same two levels
    blended linearly in ``sqrt(eta)``, the twin of ``sgPrefilteredSqrtBlend`` (why, and its
    measured error, in lighting.glsl and docs/runtime.md "Error budget").
    """
    if blend not in ("log", "sqrt"):
        raise UsageError(f"blend must be log or sqrt, got {blend!r}")
    env = lighting.prefiltered
    axis = np.asarray(axis, np.float64)
    shape = axis.shape[:-1]
    eta = np.broadcast_to(np.asarray(sharpness, np.float64), shape).reshape(-1)
    d = axis.reshape(-1, 3)
    if blend == "log":
        return env.sample(d, eta).reshape(shape + (3,))
    levels = len(env.levels)
    level_eta = np.asarray(env.sharpness, np.float64)
    m0 = np.clip(np.floor(env.level_coordinate(eta)).astype(int), 0, levels - 1)
    m1 = np.minimum(m0 + 1, levels - 1)
    a, b = np.sqrt(level_eta[m0]), np.sqrt(level_eta[m1])
    t = np.where(m1 > m0, (a - np.sqrt(np.maximum(eta, 0.0))) / np.maximum(a - b, 1e-300), 0.0)
    t = np.clip(t, 0.0, 1.0)[:, None]
    out = np.zeros((len(d), 3))
    for m in np.unique(np.concatenate([m0, m1])):
        for sel, w in ((m0 == m, 1.0 - t), (m1 == m, t)):
            if sel.any():
                out[sel] += w[sel] * env.sample_level(int(m), d[sel])
    return out.reshape(shape + (3,))


def sg_shade(normal, view, kd, f0, roughness, lighting, lut=None, *, irradiance="tokuyoshi",
             visibility=None, blend="sqrt"):
    """Outgoing radiance of ``sgShade`` at ``N`` points: ``(N, 3)`` float64.

    Parameters
    ----------
    normal, view : ndarray of shape (N, 3)
        Unit shading normals and unit directions to the viewer (same hemisphere).
    kd, f0 : ndarray of shape (N, 3) or (3,)
    roughness : float or ndarray of shape (N,)
    lighting : sgbake.render.inputs.Lighting
    lut : sgbake.brdf.lut.Lut or None
    irradiance : {"tokuyoshi", "cosine"}
    visibility : callable, optional
        ``visibility(axis (..., 3), sharpness (...)) -> (...)`` in [0, 1].
    blend : {"sqrt", "log"}
        How ``P`` blends chain levels (:func:`prefiltered`): ``SGBAKE_SHADE_PREFILTERED`` 1
        (default) or 0.
    """
    if irradiance not in ("tokuyoshi", "cosine"):
        raise UsageError(f"irradiance must be tokuyoshi or cosine, got {irradiance!r}")
    n = np.asarray(normal, np.float64)
    v = np.asarray(view, np.float64)
    kd = np.broadcast_to(np.asarray(kd, np.float64), n.shape)
    f0 = np.broadcast_to(np.asarray(f0, np.float64), n.shape)
    vis = visibility or (lambda axis, sharpness: np.ones(np.shape(sharpness)))
    axis, eta, mu = (np.asarray(x, np.float64) for x in (lighting.axis, lighting.sharpness, lighting.amplitude))
    irr = sg.irradiance_tokuyoshi if irradiance == "tokuyoshi" else sg.irradiance_inner_product
    e = irr(axis[None], eta[None], mu[None], n[:, None, :])  # (N, K, 3)
    pv = eta[None, :, None] * axis[None] + 2.133 * n[:, None, :]
    pr = np.linalg.norm(pv, axis=-1)
    paxis = np.where(pr[..., None] > 1e-6, pv / np.maximum(pr, 1e-300)[..., None], n[:, None, :])
    diffuse = kd / np.pi * np.sum(e * vis(paxis, np.maximum(pr, 1e-4))[..., None], axis=1)
    out = diffuse
    if lut is not None and lighting.prefiltered is not None and np.any(f0 > 0):
        la, ls, lm = lut.lobes(n, v, roughness, f0)  # (J, N, 3), (J, N), (J, N, 3)
        incoming = sg.integral(ls, lm) * prefiltered(lighting, la, ls, blend)
        spec = np.sum(incoming * vis(la, ls)[..., None], axis=0)
        out = out + np.where(np.any(f0 > 0, axis=-1, keepdims=True), spec, 0.0)
    return out * np.asarray(lighting.scale, np.float64)
