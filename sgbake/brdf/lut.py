"""The BRDF lobe LUT: fit every (cos theta_o, roughness) texel, store, read, rebuild world lobes.

Grid
----
``n_cos x n_rough`` nodes at texel centres: node ``i`` of the cosine axis is ``cos theta_o =
i / (n_cos - 1)`` (node 0 is fitted at :data:`COS_MIN`: the view exactly at the horizon is
clamped, since there the seed's warp ``eta / (4 n.v)`` and Ward's ``1/sqrt(n.v)`` diverge), node
``k`` of the roughness axis is ``roughness = r0 (r1 / r0)^(k / (n_rough - 1))`` (a logarithmic
axis, ``sgbake:roughnessAxis = "log"``) with ``r0 = ROUGHNESS_MIN`` (0.05; see
:mod:`sgbake.brdf.models` for why smaller roughness is clamped) and ``r1 = 1``. The lobe sharpness
goes as ``alpha^-2 = roughness^-4``, so its log is linear in ``log(roughness)``: on a linear axis a
16-row table spans a factor 25 in sharpness between its first two rows, on the log axis every row
step is the same factor ``20^(4 / (n_rough - 1))``.
Between nodes the parameters are interpolated bilinearly; the error that adds is measured by
:func:`sgbake.brdf.accuracy.interpolation_error`, not assumed.

Stored per lobe ``j`` (the texture layout ``"lobes-side-by-side"``: an RGBA float32 image of
``n_rough`` rows and ``J * n_cos`` columns, lobe ``j`` in columns ``j n_cos .. (j+1) n_cos - 1``,
row 0 = smallest roughness):

====  ===================================================================================
R     ``delta``: polar angle of the axis minus ``theta_o``, radians, in the plane of incidence
      on the mirror side (the axis is ``cos(theta_o + delta) n - sin(theta_o + delta) t`` with
      ``t`` the unit tangent towards the view)
G     ``log(eta)``: natural log of the sharpness (interpolated geometrically)
B     ``E_A = A 4 pi expm1_over_x(-2 eta)``: the lobe integral of the f0 part
A     ``E_B``: the same for the f0-independent part
====  ===================================================================================

so the amplitude is ``mu = (f0 E_A + E_B) / (4 pi expm1_over_x(-2 eta))`` (Iwasaki 2013, eq. (7)).
Energies, not peak amplitudes, are stored because they vary slowly with roughness (the peak grows
as ``1 / alpha^2``), so bilinear interpolation stays accurate. The texture is prescaled data: the
shader (``runtime_glsl/sgbake/brdf.glsl``) applies only these definitions, no fitted constants.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import dataclass, field

import numpy as np

from sgbake import FORMAT_VERSION
from sgbake.brdf import fit as _fit
from sgbake.brdf import models
from sgbake.errors import AssetError, InputError, UsageError, check_range

#: Cosine at which the grazing node (cos theta_o = 0) is fitted (theta_o = 89.4 degrees).
COS_MIN = 0.01

#: What the lobes stand for (``sgbake:variant``); the first is the default
#: (docs/decisions/150-brdf-exact-cosine-lobes.md says why it is not exact-cosine yet).
#: ``"exact-cosine"``: the lobes times the
#: clamped cosine ``max(0, n.wi)``, which the runtime applies exactly (Tokuyoshi's SG
#: irradiance), approximate ``rho_s max(0, n.wi)``; ``"cosine-weighted"``: the lobes alone do
#: (tables of contract version 1); ``"seed"``: the seed's rho_s lobes times the cosine SG.
VARIANTS = ("cosine-weighted", "exact-cosine", "seed")
#: Lobes per node at most: the runtime's table layout and ``SGBAKE_BRDF_MAX_LOBES`` (brdf.glsl).
MAX_LOBES = 6
LAYOUT = "lobes-side-by-side"
CHANNELS = ("delta", "logSharpness", "energyA", "energyB")
#: The table's contract version (``sgbake:brdfContract``). 2: the ``exact-cosine`` variant
#: (the runtime multiplies the lobes by the clamped cosine) and up to 6 lobes. A header without
#: it is version 1 (cosine-weighted or seed tables, read as before); a newer one is refused.
CONTRACT_VERSION = 2
#: Bumped when the fitting changes, so cached LUTs are rebuilt (part of :func:`lut_key`); 4: the
#: worst-case term's weight is 1 instead of 10 (:data:`sgbake.brdf.fit.WORST_WEIGHT`); 5: the
#: exact-cosine variant (lobes cut by the clamped cosine, a start pointing away from the mirror).
FIT_VERSION = 5


def _check_lobes(lobes):
    return int(check_range("lobes", lobes, 1, MAX_LOBES, integer=True))


def _check_variant(variant):
    if variant not in VARIANTS:
        raise UsageError(f"variant must be one of {', '.join(VARIANTS)}, got {variant!r}")
    return variant


def _check_resolution(resolution):
    try:
        n_cos, n_rough = (int(v) for v in resolution)
    except (TypeError, ValueError):
        raise UsageError(f"resolution must be two whole numbers (cos, roughness), got {resolution!r}") from None
    check_range("resolution (cos theta)", n_cos, 2, 1024, integer=True)
    check_range("resolution (roughness)", n_rough, 1, 1024, integer=True)
    return n_cos, n_rough


def _check_model(model):
    if model not in models.MODELS:
        raise UsageError(f"unknown BRDF model {model!r}; expected one of {', '.join(models.MODELS)}")
    return model


def lut_key(model: str, lobes: int, resolution=(64, 64), variant: str = VARIANTS[0]) -> str:
    """A stable 16-hex-digit key of everything that determines a LUT's contents, for caching."""
    payload = {"model": model, "lobes": int(lobes), "resolution": [int(v) for v in resolution],
               "variant": variant, "format": FORMAT_VERSION, "fit": FIT_VERSION,
               "roughnessMin": models.ROUGHNESS_MIN, "cosMin": COS_MIN,
               "energyWeight": _fit.ENERGY_WEIGHT, "smoothness": _fit.SMOOTHNESS,
               "worstWeight": _fit.WORST_WEIGHT}
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:16]


def cos_nodes(n_cos: int):
    """``cos theta_o`` of the nodes as stored (node 0 is 0) and as fitted (node 0 is COS_MIN)."""
    stored = np.arange(n_cos) / (n_cos - 1)
    return stored, np.maximum(stored, COS_MIN)


def roughness_nodes(n_rough: int, roughness_min: float = models.ROUGHNESS_MIN):
    """Roughness of the nodes: logarithmic from ``roughness_min`` to 1 (module docstring)."""
    if n_rough == 1:
        return np.array([1.0])
    return roughness_min * (1.0 / roughness_min) ** (np.arange(n_rough) / (n_rough - 1))


def roughness_coordinate(roughness, roughness_range, n_rough: int):
    """Continuous node coordinate in ``[0, n_rough - 1]`` of a roughness (log axis, clamped)."""
    r0, r1 = roughness_range
    if n_rough == 1 or r1 <= r0:
        return np.zeros(np.shape(roughness))
    r = np.clip(np.asarray(roughness, np.float64), r0, r1)
    return np.log(r / r0) / math.log(r1 / r0) * (n_rough - 1)


def _energy(sharpness, amplitude):
    from sgbake.sg import integral

    return integral(sharpness, amplitude)


def cosine_lobes(axis, sharpness, amplitude, normal):
    """An exact-cosine table's lobes as the runtime integrates them (twin of ``sgBrdfCosineLobe``,
    brdf.glsl): ``(lookup axis, lookup sharpness, ∫ G max(0, n.w) dw)``, the axis and sharpness
    those of ``G`` times the cosine SG about ``normal`` (Wang et al. 2009's 2.133), the integral
    by Tokuyoshi's fit (:func:`sgbake.sg.irradiance_tokuyoshi`). Shapes as :meth:`Lut.lobes`
    returns them (``normal`` broadcasts against ``axis``); ``amplitude`` ``(L, ...)`` or
    ``(L, ..., 3)``."""
    from sgbake import sg

    axis = np.asarray(axis, np.float64)
    eta = np.asarray(sharpness, np.float64)
    n = np.broadcast_to(np.asarray(normal, np.float64), axis.shape)
    factor = sg.irradiance_tokuyoshi(axis, eta, np.ones(eta.shape), n)
    amp = np.asarray(amplitude, np.float64)
    integral = amp * (factor[..., None] if amp.ndim == axis.ndim else factor)
    pv = eta[..., None] * axis + sg.COSINE_SHARPNESS * n
    pr = np.linalg.norm(pv, axis=-1)
    look = np.where(pr[..., None] > 1e-6, pv / np.maximum(pr, 1e-300)[..., None], n)
    return look, np.maximum(pr, 1e-4), integral


# --------------------------------------------------------------------------------------------
# the LUT object
# --------------------------------------------------------------------------------------------

@dataclass
class Lut:
    """A fitted lobe table.

    Attributes
    ----------
    data : ndarray of shape (n_rough, n_cos, J, 4), float32
        Per node and lobe: ``delta``, ``log eta``, ``E_A``, ``E_B`` (module docstring).
    model, variant : str
    roughness_range : (float, float)
    fit_error : ndarray of shape (n_rough, n_cos), float32
        Relative L2 error of each node's fit on its own quadrature grid (F = 1).
    """

    data: np.ndarray
    model: str
    #: (a table built or loaded states its variant; data without one is contract 1's meaning)
    variant: str = "cosine-weighted"
    roughness_range: tuple = (models.ROUGHNESS_MIN, 1.0)
    fit_error: np.ndarray | None = None
    build_seconds: float = float("nan")
    attributes: dict = field(default_factory=dict)

    @property
    def lobe_count(self) -> int:
        return int(self.data.shape[2])

    @property
    def exact_cosine(self) -> bool:
        """Whether the runtime multiplies the lobes by the clamped cosine (``"exact-cosine"``)."""
        return self.variant == "exact-cosine"

    @property
    def resolution(self):
        """``(n_cos, n_rough)``."""
        return int(self.data.shape[1]), int(self.data.shape[0])

    def texture(self):
        """The RGBA image ``(n_rough, J * n_cos, 4)`` float32 of the layout "lobes-side-by-side"."""
        n_rough, n_cos, nl, _ = self.data.shape
        return np.ascontiguousarray(self.data.transpose(0, 2, 1, 3).reshape(n_rough, nl * n_cos, 4),
                                    dtype=np.float32)

    def header(self) -> dict:
        n_cos, n_rough = self.resolution
        return {
            "sgbake:content": "brdf-lut",
            "sgbake:model": self.model,
            "sgbake:lobes": self.lobe_count,
            "sgbake:brdfContract": CONTRACT_VERSION,
            "sgbake:layout": LAYOUT,
            "sgbake:channels": list(CHANNELS),
            "sgbake:resolution": [n_cos, n_rough],
            "sgbake:cosThetaRange": [0.0, 1.0],
            "sgbake:cosThetaFitMin": COS_MIN,
            "sgbake:roughnessRange": [float(self.roughness_range[0]), float(self.roughness_range[1])],
            "sgbake:roughnessAxis": "log",
            "sgbake:variant": self.variant,
            "sgbake:key": lut_key(self.model, self.lobe_count, self.resolution, self.variant),
        }

    # -- reconstruction -----------------------------------------------------------------------
    def interpolate(self, cos_o, roughness):
        """Bilinearly interpolated node parameters ``(..., J, 4)`` at ``cos_o``, ``roughness``.

        Texel-centre nodes and clamping at the edges, the same arithmetic as the GLSL twin.
        """
        n_rough, n_cos = self.data.shape[:2]
        x = np.clip(np.asarray(cos_o, np.float64), 0.0, 1.0) * (n_cos - 1)
        y = roughness_coordinate(roughness, self.roughness_range, n_rough)
        x, y = np.broadcast_arrays(x, y)
        i0 = np.clip(np.floor(x).astype(int), 0, max(n_cos - 2, 0))
        k0 = np.clip(np.floor(y).astype(int), 0, max(n_rough - 2, 0))
        fx = (x - i0)[..., None, None]
        fy = (y - k0)[..., None, None]
        i1 = np.minimum(i0 + 1, n_cos - 1)
        k1 = np.minimum(k0 + 1, n_rough - 1)
        d = self.data.astype(np.float64)
        top = d[k0, i0] * (1.0 - fx) + d[k0, i1] * fx
        bottom = d[k1, i0] * (1.0 - fx) + d[k1, i1] * fx
        return top * (1.0 - fy) + bottom * fy

    def lobes(self, normal, view, roughness, f0=None):
        """World-space lobes for a surface ``normal``, a ``view`` direction and a roughness.

        Parameters
        ----------
        normal, view : ndarray of shape (..., 3)
            Unit vectors (broadcast); ``view`` points from the surface to the viewer.
        roughness : float or ndarray of shape (...)
            In [0, 1] (below the LUT's range it is clamped, see the module docstring).
        f0 : None, float, ndarray of shape (...) or (..., 3)
            Schlick's f0; ``None`` means F = 1 (``amplitude = E_A + E_B`` normalised).

        Returns
        -------
        axis : ndarray of shape (J, ..., 3)
        sharpness : ndarray of shape (J, ...)
        amplitude : ndarray of shape (J, ...) or (J, ..., 3)
            So that ``Σ_j ∫ G_j L`` approximates ``∫ rho_s L max(0, n.wi)`` (cosine-weighted
            variant: by construction; seed variant: the cosine SG product is already applied);
            for the ``exact-cosine`` variant (:attr:`exact_cosine`) ``Σ_j ∫ G_j max(0, n.wi) L``
            does: use :meth:`response`, or multiply by the cosine as the runtime does.

        Notes
        -----
        Accuracy (GGX, J = 3, 64 x 64, against quadrature of the exact BRDF; tables from
        ``python -m benchmarks --full --stage brdf``, docs/brdf.md): under single-SG lights
        (sharpness 1 to 1e4) within 1.2 % at normal incidence for roughness 0.1-0.5, up to 9 %
        at 60 degrees for roughness 0.1-0.25 and 41 % at roughness 0.5, 21-64 % at 80 degrees
        (isotropic lobes cannot follow the anisotropy of the reflected lobe), 7-15 % at roughness
        0.75 and 19-41 % at roughness 1 (a positive SG sum is convex where the slice is concave).
        The lobes are not clipped at the horizon: multiply by visibility (which includes the
        local horizon) or they gather light from below the surface.

        The view below the horizon (``n.v < 0``) is treated as ``n.v = 0``. At normal incidence
        the plane of incidence is undefined; the tangent then comes from
        :func:`sgbake.sphere.orthonormal_basis` (every stored ``delta`` is 0 at ``cos = 1``, so
        the lobes do not depend on it).
        """
        from sgbake.sphere import orthonormal_basis

        rough = np.asarray(roughness, np.float64)
        if np.any(~np.isfinite(rough)) or np.any(rough < 0.0) or np.any(rough > 1.0):
            bad = rough[~((rough >= 0.0) & (rough <= 1.0))].ravel()[0]
            raise UsageError(f"roughness must be in [0, 1], got {float(bad)!r}")
        n = np.asarray(normal, np.float64)
        v = np.asarray(view, np.float64)
        n, v = np.broadcast_arrays(n, v)
        cos_o = np.clip(np.sum(n * v, axis=-1), 0.0, 1.0)
        p = self.interpolate(cos_o, rough)  # (..., J, 4)
        shape = np.broadcast_shapes(cos_o.shape, rough.shape)
        p = np.broadcast_to(p, shape + p.shape[-2:])
        n = np.broadcast_to(n, shape + (3,))
        v = np.broadcast_to(v, shape + (3,))
        cos_o = np.broadcast_to(cos_o, shape)
        sin_o = np.sqrt(np.maximum(1.0 - cos_o * cos_o, 0.0))
        tangent = v - cos_o[..., None] * n
        length = np.linalg.norm(tangent, axis=-1, keepdims=True)
        fallback = orthonormal_basis(n)[0]
        # Below 1e-7 (theta_o < 2e-5 degrees) the projected view is rounding noise.
        tangent = np.where(length > 1e-7, tangent / np.where(length > 0, length, 1.0), fallback)
        p = np.moveaxis(p, -2, 0)  # (J, ..., 4)
        delta, log_eta, e_a, e_b = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
        cd, sd = np.cos(delta), np.sin(delta)
        c = cos_o * cd - sin_o * sd  # cos(theta_o + delta)
        s = sin_o * cd + cos_o * sd  # sin(theta_o + delta)
        axis = c[..., None] * n[None] - s[..., None] * tangent[None]
        axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
        sharpness = np.exp(log_eta)
        from sgbake.sg import normalized_amplitude

        norm = normalized_amplitude(sharpness)
        if f0 is None:
            amplitude = (e_a + e_b) * norm
        else:
            f0 = np.asarray(f0, np.float64)
            if f0.ndim >= 1 and f0.shape[-1] == 3:
                amplitude = (f0 * e_a[..., None] + e_b[..., None]) * norm[..., None]
            else:
                amplitude = (f0 * e_a + e_b) * norm
        return axis, sharpness, amplitude

    def response(self, normal, view, roughness, f0, light_axis, light_sharpness):
        """The table's reflected radiance under a unit-amplitude SG light
        ``exp(eta_L (w.light_axis - 1))``, whatever its variant: ``Σ_j ∫ G_j L`` by exact SG
        inner products (Iwasaki 2013, eq. (8)-(9)); for ``exact-cosine``
        ``Σ_j ∫ G_j L max(0, n.w)``, the product SG (Iwasaki 2013, eq. (2)-(5)) times the clamped
        cosine by Tokuyoshi's fit (:func:`sgbake.sg.irradiance_tokuyoshi`, at most 0.0013 of the
        product lobe's energy off), as the runtime evaluates it.

        ``normal``, ``view``, ``light_axis`` ``(..., 3)`` (unit), ``roughness`` and
        ``light_sharpness`` ``(...)`` broadcast; ``f0`` as in :meth:`lobes` (``None``: F = 1).
        Returns ``(...)``, or ``(..., 3)`` for an RGB f0. Lobes of the other variants are not cut
        at the horizon (the runtime's visibility does that).
        """
        from sgbake import sg

        ls = np.asarray(light_sharpness, np.float64)
        if np.any(~np.isfinite(ls)) or np.any(ls <= 0.0):
            raise UsageError("light sharpness must be positive and finite")
        axis, eta, amp = self.lobes(normal, view, roughness, f0)
        la = np.asarray(light_axis, np.float64)
        rgb = amp.ndim == axis.ndim
        shape = np.broadcast_shapes(eta.shape, la.shape[:-1], (1,) + ls.shape)
        ax = np.broadcast_to(axis, shape + (3,))
        e = np.broadcast_to(eta, shape)
        la = np.broadcast_to(la, shape + (3,))
        lsb = np.broadcast_to(ls, shape)
        one = np.ones(shape)
        amp_b = np.broadcast_to(amp, shape + ((3,) if rgb else ()))
        if self.exact_cosine:
            n = np.broadcast_to(np.asarray(normal, np.float64), shape + (3,))
            pa, ps, pm = sg.product(ax, e, one, la, lsb, one)
            out = sg.irradiance_tokuyoshi(pa, ps, pm, n)
        else:
            out = sg.inner_product(ax, e, one, la, lsb, one)
        out = out[..., None] * amp_b if rgb else out * amp_b
        return out.sum(axis=0)


# --------------------------------------------------------------------------------------------
# building
# --------------------------------------------------------------------------------------------

def _reorder(res, order):
    """A :class:`~sgbake.brdf.fit.SliceFit` with its lobes permuted."""
    return _fit.SliceFit(res.delta[order], res.sharpness[order], res.a[order], res.b[order],
                         res.shape_params.reshape(-1, 3)[order].ravel(), res.error, res.loss)


def _fit_row(args):
    """Fit one roughness row from ``cos = 1`` down to the grazing node (a pool task)."""
    model, lobes, variant, rough, cos_fit, start, brdf = args
    n_cos = cos_fit.size
    out = np.zeros((n_cos, lobes, 4))
    err = np.zeros(n_cos)
    warm = start
    prev_error = None
    for i in range(n_cos - 1, -1, -1):
        res = _fit.fit_slice(model, float(cos_fit[i]), float(rough), lobes, variant, warm=warm, brdf=brdf)
        if prev_error is not None and res.loss > 1.3 * prev_error + 0.01:
            # The warm start got stuck (its error jumped from the neighbour's): a fresh fit, kept
            # if clearly better, with its lobes put in the slots they are closest to.
            fresh = _fit.fit_slice(model, float(cos_fit[i]), float(rough), lobes, variant, brdf=brdf)
            if fresh.loss < 0.9 * res.loss:
                res = _reorder(fresh, _fit.match_order(fresh.shape_params, res.shape_params))
        warm, prev_error = res.shape_params, res.loss
        out[i, :, 0] = res.delta
        out[i, :, 1] = np.log(res.sharpness)
        out[i, :, 2] = _energy(res.sharpness, res.a)
        out[i, :, 3] = _energy(res.sharpness, res.b)
        err[i] = res.error
    return out, err


def _align_slots(data):
    """Permute each node's lobes (in place) to sit in the slots of its neighbours' lobes.

    Every row is fitted as its own warm-started chain, so two rows can hold the same lobes in
    different slots; bilinear interpolation between them would then blend unrelated lobes (the
    error between nodes rose well above the error at the nodes around them).
    Rows are aligned from the smoothest (lowest roughness) up, each node against the node below
    it and its already aligned neighbour towards normal incidence: the permutation (of all J!)
    with the least ``Σ_j (Δdelta_j^2 + Δlog eta_j^2)`` to both, the cost of
    :func:`sgbake.brdf.fit.match_order` (the row below is shifted by the median log-sharpness step
    between the rows, about the same for every lobe). A node's lobe sum is unchanged.
    """
    import itertools

    n_rough, n_cos, nl, _ = data.shape
    perms = np.array(list(itertools.permutations(range(nl))))  # (P, J), the identity first
    for k in range(1, n_rough):
        shift = np.median(data[k, :, :, 1] - data[k - 1, :, :, 1])
        below = data[k - 1, :, :, :2].copy()
        below[..., 1] += shift
        for i in range(n_cos - 1, -1, -1):
            cand = data[k, i][perms][..., :2]  # (P, J, 2): delta, log eta
            cost = np.sum((cand - below[i]) ** 2, axis=(1, 2))
            if i < n_cos - 1:
                cost = cost + np.sum((cand - data[k, i + 1, :, :2]) ** 2, axis=(1, 2))
            data[k, i] = data[k, i][perms[int(np.argmin(cost))]]


def _tick(progress):
    """One roughness row done: ``progress.update(1)`` or ``progress(1)``."""
    if progress is None:
        return
    if hasattr(progress, "update"):
        progress.update(1)
    else:
        progress(1)


def _normal_incidence_column(model, lobes, variant, rough, cos_fit, brdf, brdf_alpha):
    """Step 1 of :func:`build_lut`: the normal-incidence column, roughest first. Yields
    ``(k, row task)`` as each row's start is known, so that the rows (step 2) can run while the
    column goes on."""
    warm = None
    prev_alpha = None
    for k in range(len(rough) - 1, -1, -1):
        alpha = float(models.alpha_from_roughness(rough[k])) if brdf_alpha is None else float(brdf_alpha)
        if warm is not None:
            warm = warm.copy()
            scale = 2.0 * math.log(prev_alpha / alpha)
            warm[1::3] += scale
            warm[2::3] += scale
        res = _fit.fit_slice(model, 1.0, float(rough[k]), lobes, variant, warm=warm, brdf=brdf, alpha=alpha)
        if warm is not None:
            # a warm start that lost to a fresh one (lobes merging) is retried fresh, its lobes
            # put in the slots of the lobes they are closest to
            fresh = _fit.fit_slice(model, 1.0, float(rough[k]), lobes, variant, brdf=brdf, alpha=alpha)
            if fresh.loss < res.loss * 0.98:
                res = _reorder(fresh, _fit.match_order(fresh.shape_params, res.shape_params))
        warm, prev_alpha = res.shape_params, alpha
        yield k, (model, lobes, variant, rough[k], cos_fit, res.shape_params, brdf)


def build_lut(model: str = "ggx", lobes: int = 3, resolution=(64, 64), variant: str = VARIANTS[0],
              progress=None, workers: int | None = None, brdf=None, brdf_alpha=None) -> Lut:
    """Fit the lobe LUT of a BRDF model.

    Parameters
    ----------
    model : str
        ``"ggx"``, ``"blinn-phong"``, ``"ward"``, ``"lambert"`` (or a label when ``brdf`` is
        given, e.g. ``"merl"``).
    lobes : int
        J, 1..4.
    resolution : (int, int)
        ``(n_cos, n_rough)``; ``n_rough`` is forced to 1 for a measured ``brdf``.
    variant : {"cosine-weighted", "exact-cosine", "seed"}
        :data:`VARIANTS` (the first is the default).
    progress : callable or object with ``update(n)``, optional
        Told after each roughness row.
    workers : int, optional
        Processes for the rows (default: 2 when there are at least 16 rows, else 1).
    brdf : callable, optional
        A measured BRDF ``(wi (K, 3), wo (3,)) -> rho (K,)`` in the local frame (see
        :mod:`sgbake.brdf.merl`); ``brdf_alpha`` sets the width of its quadrature grid.

    Returns
    -------
    Lut

    Notes
    -----
    Warm starts make the parameters vary smoothly: the normal-incidence column is fitted first,
    from the roughest row down, each node starting from the previous one's shapes with the
    sharpness and amplitude rescaled by ``(alpha_prev / alpha)^2``; then each row is fitted from
    ``cos = 1`` to the grazing node, each node starting from its neighbour.
    """
    import time

    _check_lobes(lobes)
    _check_variant(variant)
    n_cos, n_rough = _check_resolution(resolution)
    if brdf is None:
        _check_model(model)
    else:
        n_rough = 1
    t0 = time.perf_counter()
    stored_cos, cos_fit = cos_nodes(n_cos)
    rough = roughness_nodes(n_rough)
    if workers is None:
        workers = 2 if (n_rough >= 16 and brdf is None and (os.cpu_count() or 1) >= 2) else 1
    data = np.zeros((n_rough, n_cos, lobes, 4))
    err = np.zeros((n_rough, n_cos))
    column = _normal_incidence_column(model, lobes, variant, rough, cos_fit, brdf, brdf_alpha)
    if workers > 1:
        from concurrent.futures import ProcessPoolExecutor
        import multiprocessing

        ctx = multiprocessing.get_context("fork") if hasattr(os, "fork") else None
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            futures = {k: pool.submit(_fit_row, task) for k, task in column}
            for k in range(n_rough - 1, -1, -1):
                data[k], err[k] = futures[k].result()
                _tick(progress)
    else:
        for k, task in column:
            data[k], err[k] = _fit_row(task)
            _tick(progress)
    if n_rough > 1 and lobes > 1:
        _align_slots(data)
    lut = Lut(data=data.astype(np.float32), model=model, variant=variant,
              roughness_range=(float(rough[0]), 1.0) if n_rough > 1 else (1.0, 1.0),
              fit_error=err.astype(np.float32))
    lut.build_seconds = time.perf_counter() - t0
    return lut


# --------------------------------------------------------------------------------------------
# files
# --------------------------------------------------------------------------------------------

def write_lut(lut: Lut, path):
    """Write the LUT as an RGBA float32 EXR with its header (atomic; sgbake.io.images.write_exr)."""
    from sgbake.io.images import write_exr

    return write_exr(path, lut.texture(), lut.header(), compression="zip",
                     channel_names=("R", "G", "B", "A"))


def load_lut(path) -> Lut:
    """Read a LUT written by :func:`write_lut`; an EXR that is not one is an :class:`AssetError`."""
    from sgbake.usd.assets import read_image

    pixels, attrs = read_image(path)  # through USD's asset resolver (a usdz member too)
    if attrs.get("sgbake:content") != "brdf-lut":
        raise AssetError(f"not a BRDF LUT (sgbake:content is {attrs.get('sgbake:content')!r})", path)
    try:
        lobes = int(attrs["sgbake:lobes"])
        n_cos, n_rough = (int(v) for v in attrs["sgbake:resolution"])
        rr = tuple(float(v) for v in attrs["sgbake:roughnessRange"])
        model = str(attrs["sgbake:model"])
        variant = str(attrs.get("sgbake:variant", "cosine-weighted"))
        layout = attrs.get("sgbake:layout")
        axis = attrs.get("sgbake:roughnessAxis", "log")
        # a header without sgbake:brdfContract is version 1 (cosine-weighted or seed lobes)
        contract = int(attrs.get("sgbake:brdfContract", 1))
    except (KeyError, TypeError, ValueError) as exc:
        raise AssetError(f"BRDF LUT header is incomplete or malformed ({exc})", path) from None
    if contract > CONTRACT_VERSION:
        raise AssetError(f"BRDF LUT contract version {contract} is newer than this sgbake reads "
                         f"({CONTRACT_VERSION}); rebuild it with this sgbake's `sgbake brdf`", path)
    if variant not in VARIANTS or (variant == "exact-cosine" and contract < 2):
        raise AssetError(f"unknown BRDF LUT variant {variant!r} for contract version {contract}", path)
    if axis != "log":
        raise AssetError(f"unknown roughness axis {axis!r}, expected 'log'", path)
    if layout != LAYOUT:
        raise AssetError(f"unknown BRDF LUT layout {layout!r}, expected {LAYOUT!r}", path)
    if pixels.shape != (n_rough, lobes * n_cos, 4):
        raise AssetError(f"BRDF LUT is {pixels.shape[1]}x{pixels.shape[0]}x{pixels.shape[2]}, header says "
                         f"{lobes * n_cos}x{n_rough}x4", path)
    if not np.all(np.isfinite(pixels)):
        raise InputError("BRDF LUT contains NaN or infinite values", path)
    data = pixels.reshape(n_rough, lobes, n_cos, 4).transpose(0, 2, 1, 3).copy()
    return Lut(data=data, model=model, variant=variant, roughness_range=rr, attributes=attrs)
