"""Python twin of ``runtime_glsl/sgbake/shade.glsl``: ``sg_shade`` ↔ ``sgShade``, float64.

The same math, term by term, so a GL render can be checked pixel by pixel (tests/render/
test_shade_parity.py) and so pipelines can shade points without a GPU:

* diffuse (Iwasaki 2013, eq. (14), (16)-(17)): ``kd/pi Σ_k E_k(n) V_k`` with ``E_k`` from
  :func:`sgbake.sg.irradiance_tokuyoshi` (``irradiance="tokuyoshi"``, shade.glsl's
  ``SGBAKE_SHADE_IRRADIANCE_TOKUYOSHI``, the default) or :func:`sgbake.sg.irradiance_inner_product`
  (``"cosine"``, ``SGBAKE_SHADE_IRRADIANCE_COSINE_SG``, the seed's cosine SG) and ``V_k`` asked
  for the product lobe ``G_k × cosine SG``;
* specular (eq. (15), (18)-(21)): lobes from :meth:`sgbake.brdf.lut.Lut.lobes` (the twin of
  ``sgBrdfLobe``), each ``∫G_j P(xi_j, eta_j) V_j``;
* ``P``: the chain's seamless bilinear levels (:meth:`sgbake.lighting.PrefilteredEnvironment.sample_level`),
  ``log P`` quadratic in the level coordinate through the nearest level and its neighbours
  (``blend="quadratic"``, the twin of lighting.glsl's ``sgPrefilteredQuadratic``, shade.glsl's
  ``SGBAKE_SHADE_BLEND_QUADRATIC``, the default), or the two levels that bracket ``eta`` blended
  linearly in ``sqrt(eta)`` (``"sqrt"``, ``sgPrefilteredSqrtBlend``, ``SGBAKE_SHADE_BLEND_SQRT``),
  clamped at the ends (:func:`prefiltered` also has ``"log"``, the chain reader's ``sample``, the
  twin of ``sgPrefiltered``; sgShade no longer offers it: docs/decisions/030-runtime-variants.md);
  with no chain
  (``lighting.prefiltered is None``) the
  specular term is 0, as the GPU's J = 0.

Visibility is a callable ``visibility(axis, sharpness) -> (...)`` (default: 1, unoccluded), the
twin of the ``SGBAKE_SHADE_VISIBILITY`` hook; ``visible_part(axis, sharpness) -> (mean axis
(..., 3), fraction (...))``, the twin of ``SGBAKE_SHADE_VISIBILITY_PART``, gives the specular
lobes their bent lookup (``P`` at the mean direction of the lobe's visible part, e.g.
:func:`sgbake.visibility.runtime.lobe_visible_part`).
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
    blended linearly in ``sqrt(eta)``, the twin of ``sgPrefilteredSqrtBlend``;
    ``blend="quadratic"``: ``log P`` quadratic through three levels, the twin of
    ``sgPrefilteredQuadratic`` (why, and the measured errors:
    docs/decisions/065-three-level-prefiltered-blend.md).
    """
    if blend not in ("log", "sqrt", "quadratic"):
        raise UsageError(f"blend must be log, sqrt or quadratic, got {blend!r}")
    env = lighting.prefiltered
    axis = np.asarray(axis, np.float64)
    shape = axis.shape[:-1]
    eta = np.broadcast_to(np.asarray(sharpness, np.float64), shape).reshape(-1)
    d = axis.reshape(-1, 3)
    levels = len(env.levels)
    if blend == "log" or (blend == "quadratic" and levels < 3):
        return env.sample(d, eta).reshape(shape + (3,))
    if blend == "quadratic":
        return _quadratic(env, d, eta).reshape(shape + (3,))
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


def _quadratic(env, d, eta):
    x = np.clip(env.level_coordinate(eta), 0.0, len(env.levels) - 1)
    c = np.clip(np.floor(x + 0.5), 1, len(env.levels) - 2).astype(int)
    u = (x - c)[:, None]
    values = np.zeros((3,) + d.shape)
    for k in range(3):
        for m in np.unique(c + k - 1):
            sel = c + k - 1 == m
            values[k, sel] = env.sample_level(int(m), d[sel])
    logs = np.log(np.maximum(values, 1e-30))
    q = np.exp(0.5 * u * (u - 1.0) * logs[0] + (1.0 - u) * (1.0 + u) * logs[1] + 0.5 * u * (u + 1.0) * logs[2])
    return np.clip(q, values.min(axis=0), values.max(axis=0))


def _occluder_fraction(position, normal, spheres, axis, sharpness, points_first: bool):
    """:func:`sgbake.occluders.visibility.lobe_visibility` of lobes ``axis (N, K, 3)``
    (``points_first``: the diffuse product lobes) or ``(J, N, 3)`` (the specular lobes) at the
    ``N`` shading points with their normals: ``(N, K)`` or ``(J, N)``."""
    from sgbake.occluders.visibility import lobe_visibility

    axis = np.asarray(axis, np.float64)
    lead = axis.shape[:-1]
    shape = (len(position), 1, 3) if points_first else (1, len(position), 3)
    p = np.broadcast_to(position.reshape(shape), lead + (3,)).reshape(-1, 3)
    nrm = np.broadcast_to(normal.reshape(shape), lead + (3,)).reshape(-1, 3)
    eta = np.broadcast_to(np.asarray(sharpness, np.float64), lead).reshape(-1)
    return lobe_visibility(p, axis.reshape(-1, 3), eta, spheres, nrm).reshape(lead)


def sg_shade(normal, view, kd, f0, roughness, lighting, lut=None, *, irradiance="tokuyoshi",
             visibility=None, blend="quadratic", visible_part=None, position=None, occluders=None):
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
        ``SGBAKE_SHADE_IRRADIANCE_TOKUYOSHI`` (default) or ``_COSINE_SG``.
    visibility : callable, optional
        ``visibility(axis (..., 3), sharpness (...)) -> (...)`` in [0, 1].
    blend : {"quadratic", "sqrt"}
        How ``P`` blends chain levels (:func:`prefiltered`): ``SGBAKE_SHADE_BLEND_QUADRATIC``
        (default) or ``SGBAKE_SHADE_BLEND_SQRT``.
    visible_part : callable, optional
        ``visible_part(axis (..., 3), sharpness (...)) -> (axis (..., 3), fraction (...))`` for
        the specular lobes (bent lookup); default: ``P`` at the lobe axis times ``visibility``.
    position : ndarray of shape (N, 3), optional
        World-space shading points; needed with ``occluders``.
    occluders : ndarray of shape (M, 4), optional
        Dynamic sphere occluders (world-space centre xyz, radius w), the twin of
        ``SGBAKE_SHADE_OCCLUDERS`` and the ``SgbakeOccluders`` block: every lobe's visible
        fraction (the diffuse product lobes' and the specular lobes') is multiplied by
        :func:`sgbake.occluders.visibility.lobe_visibility` at the shading point, with the normal
        (its horizon cull); a bent lookup keeps the direction ``visible_part`` gives.
    """
    if irradiance not in ("tokuyoshi", "cosine"):
        raise UsageError(f"irradiance must be tokuyoshi or cosine, got {irradiance!r}")
    if blend not in ("quadratic", "sqrt"):
        raise UsageError(f"blend must be quadratic or sqrt, got {blend!r}")
    n = np.asarray(normal, np.float64)
    v = np.asarray(view, np.float64)
    kd = np.broadcast_to(np.asarray(kd, np.float64), n.shape)
    f0 = np.broadcast_to(np.asarray(f0, np.float64), n.shape)
    vis = visibility or (lambda axis, sharpness: np.ones(np.shape(sharpness)))
    occ = None  # the spheres' unblocked fraction, lobes (N, K) or (J, N)
    if occluders is not None:
        if position is None:
            raise UsageError("sg_shade: occluders need the shading points (position=)")
        p = np.asarray(position, np.float64).reshape(n.shape)
        spheres = np.asarray(occluders, np.float64)

        def occ(axis, sharpness, points_first):
            return _occluder_fraction(p, n, spheres, axis, sharpness, points_first)
    axis, eta, mu = (np.asarray(x, np.float64) for x in (lighting.axis, lighting.sharpness, lighting.amplitude))
    irr = sg.irradiance_tokuyoshi if irradiance == "tokuyoshi" else sg.irradiance_inner_product
    e = irr(axis[None], eta[None], mu[None], n[:, None, :])  # (N, K, 3)
    pv = eta[None, :, None] * axis[None] + sg.COSINE_SHARPNESS * n[:, None, :]
    pr = np.linalg.norm(pv, axis=-1)
    paxis = np.where(pr[..., None] > 1e-6, pv / np.maximum(pr, 1e-300)[..., None], n[:, None, :])
    peta = np.maximum(pr, 1e-4)
    v_k = np.asarray(vis(paxis, peta), np.float64)
    if occ is not None:
        v_k = v_k * occ(paxis, peta, True)
    diffuse = kd / np.pi * np.sum(e * v_k[..., None], axis=1)
    out = diffuse
    if lut is not None and lighting.prefiltered is not None and np.any(f0 > 0):
        la, ls, lm = lut.lobes(n, v, roughness, f0)  # (J, N, 3), (J, N), (J, N, 3)
        if lut.exact_cosine:
            # the lobes times the clamped cosine (sgBrdfCosineLobe): looked up as their product
            # with the cosine SG, weighted by their cosine-weighted integral
            from sgbake.brdf.lut import cosine_lobes

            la, ls, weight = cosine_lobes(la, ls, lm, n[None])
            lm = weight * sg.normalized_amplitude(ls)[..., None]
        if visible_part is None:
            lookup, fraction = la, vis(la, ls)
        else:
            lookup, fraction = visible_part(la, ls)
        if occ is not None:
            fraction = np.asarray(fraction, np.float64) * occ(la, ls, False)
        incoming = sg.integral(ls, lm) * prefiltered(lighting, lookup, ls, blend)
        spec = np.sum(incoming * np.asarray(fraction)[..., None], axis=0)
        out = out + np.where(np.any(f0 > 0, axis=-1, keepdims=True), spec, 0.0)
    return out * np.asarray(lighting.scale, np.float64)


#: The UsdPreviewSurface inputs sgbake reads, with the specification's fallbacks (UsdPreviewSurface
#: specification, "Inputs": the value a renderer uses where the input is not authored). The one
#: statement of these fallbacks: :class:`sgbake.scene.read.Material` and :func:`preview_surface_terms`
#: take them from here.
PREVIEW_SURFACE_FALLBACKS = {
    "diffuseColor": (0.18, 0.18, 0.18), "specularColor": (0.0, 0.0, 0.0), "metallic": 0.0,
    "roughness": 0.5, "ior": 1.5, "useSpecularWorkflow": 0, "opacity": 1.0, "clearcoat": 0.0,
    "clearcoatRoughness": 0.01,
}


def preview_surface_terms(inputs):
    """``(kd (3,), f0 (3,), roughness)`` of UsdPreviewSurface inputs, float64: the twin of
    shade.glsl's ``sgMaterialFromPreviewSurface``.

    Parameters
    ----------
    inputs : mapping of str to value
        UsdPreviewSurface input names (``diffuseColor``, ``specularColor``, ``metallic``,
        ``roughness``, ``ior``, ``useSpecularWorkflow``); a missing one takes its fallback from
        :data:`PREVIEW_SURFACE_FALLBACKS`.

    Notes
    -----
    Specular workflow (``useSpecularWorkflow`` non-zero): ``kd = diffuseColor``,
    ``f0 = specularColor``. Metallic workflow (the default): with ``k = clamp(metallic, 0, 1)``,
    ``f0 = mix(((1 - ior)/(1 + ior))^2, diffuseColor, k)`` (the dielectric Fresnel reflectance at
    normal incidence, 0.04 at the fallback ior 1.5, blended toward the metal's colour) and
    ``kd = diffuseColor (1 - k)`` (UsdPreviewSurface specification, inputs ``metallic``, ``ior``,
    ``specularColor``). ``roughness`` is clamped to [0, 1]. Exact in float64; the GLSL twin
    agrees to float32 rounding (tests/render/test_material.py).
    """
    kd, f0, roughness = preview_surface_point_terms(inputs, 1)
    return kd[0], f0[0], float(roughness[0])


def preview_surface_point_terms(inputs, count: int):
    """:func:`preview_surface_terms` at ``count`` points whose inputs may vary (textured inputs:
    ``diffuseColor``/``specularColor`` ``(count, 3)``, ``metallic``/``roughness`` ``(count,)``;
    constants broadcast): ``(kd (count, 3), f0 (count, 3), roughness (count,))`` float64, the same
    operations in the same order as the scalar rule (it is this function at one point), so a
    constant input gives bit-identical terms either way."""
    value = {**PREVIEW_SURFACE_FALLBACKS, **{k: v for k, v in dict(inputs).items() if k in PREVIEW_SURFACE_FALLBACKS}}
    diffuse = np.broadcast_to(np.asarray(value["diffuseColor"], np.float64), (count, 3)).copy()
    if int(value["useSpecularWorkflow"]):
        kd = diffuse
        f0 = np.broadcast_to(np.asarray(value["specularColor"], np.float64), (count, 3)).copy()
    else:
        k = np.clip(np.broadcast_to(np.asarray(value["metallic"], np.float64), (count,)), 0.0, 1.0)[:, None]
        ior = float(value["ior"])
        dielectric = ((1.0 - ior) / (1.0 + ior)) ** 2
        f0 = dielectric * (1.0 - k) + diffuse * k
        kd = diffuse * (1.0 - k)
    roughness = np.clip(np.broadcast_to(np.asarray(value["roughness"], np.float64), (count,)), 0.0, 1.0)
    return kd, f0, roughness.copy()
