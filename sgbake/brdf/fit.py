"""Fit J spherical Gaussians to one BRDF slice: the per-texel work of the BRDF LUT.

The slice is fixed by the view angle ``theta_o`` and the roughness, in a local frame with the
normal ``n = +Z`` and the view ``wo = (sin theta_o, 0, cos theta_o)``, so the mirror direction is
``r = (-sin theta_o, 0, cos theta_o)`` and the plane of incidence is ``y = 0``. Lobe ``j`` has its
axis in that plane at the polar angle ``theta_o + delta_j`` on the mirror side,
``a_j = (-sin(theta_o + delta_j), 0, cos(theta_o + delta_j))``, a sharpness ``eta_j`` and a
Fresnel-linear amplitude ``mu_j = f0 A_j + B_j``.

Three variants (Iwasaki 2013, eq. (18)-(20)):

``"exact-cosine"`` (docs/decisions/150-brdf-exact-cosine-lobes.md)
    the lobes times the clamped cosine ``max(0, n.wi)`` are fitted to the cosine-weighted slice;
    the runtime applies that cosine exactly (Tokuyoshi's SG irradiance fit), so a lobe may point
    anywhere in the plane of incidence (below the horizon it is cut) and the sum is no longer
    convex on great circles through ``±y`` (the in-plane floor of
    :func:`sgbake.brdf.accuracy.in_plane_floor` bounds SG sums, not SG sums times the cosine);
``"cosine-weighted"``
    the lobes are fitted to the cosine-weighted slice ``rho_s(wi, wo) max(0, n.wi)`` directly;
``"seed"``
    the seed's way: the lobes are fitted to ``rho_s`` alone, then each is multiplied by the
    single-SG clamped cosine (Wang et al. 2009, sharpness 2.133, amplitude 1.170, axis ``n``)
    with the exact SG product (Iwasaki 2013, eq. (2)-(5)); the stored lobes are the products.

Loss: the L2 distance ``∫ (Σ_j G_j(w) - f(w))^2 dw`` over the sphere, by a quadrature in
half-vector space (below), divided by ``∫ f^2``, plus ``lambda (E - E_t)^2 / E_t^2`` on the
energy (:data:`ENERGY_WEIGHT`; plain L2 loses GGX's long tail), plus ``beta V^2`` with ``V`` a
power mean of the SG-light error measure (:mod:`sgbake.brdf.accuracy`) over a dense family of SG test lights and of the pointwise
error (:class:`WorstCase`, :data:`WORST_WEIGHT`: the L2 fit alone is not a small worst case and
can put a needle-sharp lobe on a slice's peak; a large beta costs the images' L2 error;
docs/decisions/060-brdf-fit-loss-weights.md) and,
from a warm start, a smoothness prior towards the neighbouring texel (:data:`SMOOTHNESS`);
minimised with nlopt's LD_LBFGS on ``(delta_j, log eta_j, log mu_j)`` with the analytic gradient
(numba). Then, with the
lobe shapes fixed, the Fresnel pair comes from two non-negative least-squares fits
(``scipy.optimize.nnls``, L2 and energy) to the two Fresnel-linear parts of the target, which
set how each lobe's amplitude from the shape fit splits between them: Schlick ``F = f0 (1 - s) + s``, ``s = (1 - wi.h)^5``, so
``f = f0 f_A + f_B`` with ``f_A = rho_1 (1 - s) cos`` and ``f_B = rho_1 s cos`` (``rho_1``: the
BRDF with F = 1). Non-negative A and B keep every lobe non-negative for any f0 in [0, 1].

Quadrature: the half vector ``h`` on the hemisphere about ``n`` in polar coordinates
``(t = 1 - n.h, phi)``, ``t`` in panels graded geometrically from ``1 / (16 eta_h)`` to 1 with
``eta_h = 2 / alpha^2`` (the sharpness of GGX's D as an SG, Wang et al. 2009) and 4 Gauss-Legendre
nodes per panel, ``phi`` in [0, pi] with midpoint nodes (the slice and the lobes are symmetric
about the plane of incidence, so the half circle counts twice); ``wi = 2 (wo.h) h - wo`` with the
Jacobian ``dwi = 4 (wo.h) dh`` (Walter et al. 2007, eq. (14)). Half vectors with ``wo.h <= 0`` map
nowhere and are dropped; directions whose half vector is below the horizon of ``n`` (where every
target is 0) get 512 spherical-Fibonacci points of equal weight, so no lobe can hide there. The
measured error of this grid on the albedo is below 1 % (tests/brdf/test_fit.py). The accuracy of the fitted lobes is measured against independent
quadrature in ``sgbake.brdf.accuracy``, not assumed from this grid.
"""

from __future__ import annotations

import math

import nlopt
import numba
import numpy as np
from scipy.optimize import nnls

from sgbake.brdf import models
from sgbake.sg import COSINE_AMPLITUDE, COSINE_SHARPNESS  # the seed variant's single-SG clamped cosine

#: Bounds of the fitted parameters: a lobe axis stays within 90 degrees of the mirror direction,
#: sharpness in [1e-3, 1e8] (wider than any model needs; the bounds only stop runaway steps).
DELTA_BOUND = 0.5 * math.pi
LOG_SHARPNESS_BOUNDS = (math.log(1e-3), math.log(1e8))
LOG_AMPLITUDE_BOUNDS = (-60.0, 40.0)
#: The exact-cosine fit's largest lobe sharpness, as a multiple of the warped NDF lobe's
#: ``2 / alpha^2 / (4 max(cos theta_o, 0.02))`` (Wang et al. 2009). Its worst-case term has no
#: test lights (their responses would need the cosine), and the pointwise and L2 terms alone
#: put needle lobes on a slice's peak (285 x the warped sharpness in a 32 x 32 table), which
#: read the chain's sharpest level and blow a small bright light up into a spot
#: (tests/brdf/test_lut.py::test_the_bake_s_table_has_no_needle_lobes). The cosine-weighted
#: fit's lobes stay within 20.3 x with its test lights.
NEEDLE_LIMIT = 32.0

#: Weight lambda of the energy term of the loss (see :func:`_loss_grad`): without it the L2 fit
#: misses GGX's long tail (up to 30 % of a slice's energy with three lobes); with it the lobes'
#: energy stays within 3 % of the slice's at the slices measured (docs/decisions/060-brdf-fit-loss-weights.md).
ENERGY_WEIGHT = 16.0

#: kappa of the smoothness prior towards the warm start (see :func:`fit_shapes`): it keeps lobes in
#: the same slots between neighbouring texels, so bilinear lookups blend matching lobes
#: (docs/decisions/060-brdf-fit-loss-weights.md).
SMOOTHNESS = 1e-3

#: The worst-case term of the loss (:class:`WorstCase`, :func:`_loss_grad_worst`): weight beta of
#: ``beta V^2``, the even power of its power mean, the light sharpness values it tests and the
#: largest of them relative to the lobe's sharpness (sharper lights resolve finer than the
#: quadrature; the pointwise part of ``V`` stands for them). beta = 1 (fit version 4): images are
#: judged by an L2 measure, which a large beta costs, while beta = 0 lets the L2 fit park a needle
#: lobe (sharpness ~1e6) on a slice's peak; the bake's J = 4 table has a mean image error of 3.9 %
#: over the benchmark's sphere scenes (docs/decisions/060-brdf-fit-loss-weights.md). The largest
#: SG-light errors are the brdf stage's tables in benchmarks/RESULTS.md.
WORST_WEIGHT = 1.0
WORST_POWER = 8
WORST_LIGHTS = (1.0, 10.0, 100.0, 1e3, 1e4)
WORST_LIGHT_LIMIT = 4.0
#: Relative tolerance on the loss that ends a fit with the worst-case term (the loss is O(0.1-1);
#: 1e-10 as for the plain fit spent evaluations on changes far below the measured errors).
WORST_FTOL = 1e-7

#: nlopt's generic failure class (a SWIG wrapper, not a RuntimeError in every build).
_NLOPT_FAILURE = getattr(nlopt, "runtime_error", RuntimeError)

_GL4_X, _GL4_W = np.polynomial.legendre.leggauss(4)


def _fibonacci(n):
    from sgbake.sphere import fibonacci_directions

    return fibonacci_directions(n)


_FIB = _fibonacci(512)


# --------------------------------------------------------------------------------------------
# the slice and its quadrature
# --------------------------------------------------------------------------------------------

def view_vector(cos_o):
    """``wo`` in the local frame for ``n.wo = cos_o``: ``(sin, 0, cos)``."""
    cos_o = float(np.clip(cos_o, 0.0, 1.0))
    return np.array([math.sqrt(max(1.0 - cos_o * cos_o, 0.0)), 0.0, cos_o])


def slice_nodes(cos_o: float, alpha: float, n_azimuth: int = 16):
    """Quadrature nodes for one slice: directions ``wi`` ``(K, 3)`` and weights ``(K,)``.

    See the module docstring. Weights include the half-circle doubling and the reflection Jacobian.
    """
    wo = view_vector(cos_o)
    eta_h = 2.0 / max(alpha * alpha, 1e-12)
    t0 = 1.0 / (16.0 * eta_h)
    edges = [0.0]
    e = t0
    while e < 1.0:
        edges.append(e)
        e *= 2.0
    edges.append(1.0)
    edges = np.asarray(edges)
    a, b = edges[:-1, None], edges[1:, None]
    t = (0.5 * (b - a) * _GL4_X[None] + 0.5 * (b + a)).ravel()
    wt = (0.5 * (b - a) * _GL4_W[None]).ravel()
    phi = (np.arange(n_azimuth) + 0.5) * (math.pi / n_azimuth)
    wphi = 2.0 * math.pi / n_azimuth  # half circle, counted twice
    cos_h = 1.0 - t
    sin_h = np.sqrt(np.maximum(t * (2.0 - t), 0.0))
    h = np.stack([sin_h[:, None] * np.cos(phi)[None], sin_h[:, None] * np.sin(phi)[None],
                  np.broadcast_to(cos_h[:, None], (t.size, n_azimuth))], axis=-1).reshape(-1, 3)
    w_h = np.repeat(wt * wphi, n_azimuth)
    wo_h = h @ wo
    keep = wo_h > 1e-12
    h, w_h, wo_h = h[keep], w_h[keep], wo_h[keep]
    wi = 2.0 * wo_h[:, None] * h - wo[None]
    wi /= np.linalg.norm(wi, axis=-1, keepdims=True)
    # The rest of the sphere (half vector below the horizon, where every target is 0) gets coarse
    # equal-weight points, so that a lobe cannot park there with an unconstrained amplitude.
    rest = _FIB
    hr = rest + wo[None]
    rest = rest[(hr[:, 2] <= 0.0)]
    w_rest = np.full(rest.shape[0], 4.0 * math.pi / _FIB.shape[0])
    return np.concatenate([wi, rest]), np.concatenate([w_h * 4.0 * wo_h, w_rest])


def slice_targets(model: str, cos_o: float, roughness: float, wi, variant: str, brdf=None):
    """The two Fresnel-linear parts ``(f_A, f_B)`` of the target at ``wi`` ``(K, 3)``.

    ``"cosine-weighted"``: ``rho_1 (1 - s) cos`` and ``rho_1 s cos``; ``"seed"``: the same
    without the cosine. ``brdf`` (a callable ``(wi, wo) -> rho_1``) replaces the model, for
    measured BRDFs, whose colour and Fresnel are in the data: then ``f_A = 0`` and ``f_B`` is all.
    """
    wo = view_vector(cos_o)
    n = np.array([0.0, 0.0, 1.0])
    cos_i = np.maximum(wi[:, 2], 0.0)
    weight = np.ones_like(cos_i) if variant == "seed" else cos_i
    if brdf is not None:
        rho = brdf(wi, wo)
        return np.zeros_like(rho), rho * weight
    rho = models.evaluate(model, wi, wo[None], n[None], roughness)
    if model == "lambert":
        # Lambert has no Fresnel: all of it goes to B (amplitude independent of f0).
        return np.zeros_like(rho), rho * weight
    h = wi + wo[None]
    h /= np.linalg.norm(h, axis=-1, keepdims=True)
    s = models.schlick_weight(np.sum(wi * h, axis=-1))
    return rho * (1.0 - s) * weight, rho * s * weight


# --------------------------------------------------------------------------------------------
# loss and gradient
# --------------------------------------------------------------------------------------------

@numba.njit(cache=True, fastmath=False)
def _lobe_terms(params, theta_o):
    """Per lobe of ``params = [delta, log eta, log mu] * J``: the axis ``(ax, 0, az)`` at polar
    angle ``theta_o + delta`` on the mirror side, its derivative ``(dx, 0, dz)`` by ``delta``,
    ``eta`` and ``log mu``."""
    nlobes = params.size // 3
    ax = np.empty(nlobes)
    az = np.empty(nlobes)
    dx = np.empty(nlobes)
    dz = np.empty(nlobes)
    eta = np.empty(nlobes)
    logmu = np.empty(nlobes)
    for j in range(nlobes):
        ang = theta_o + params[3 * j]
        ax[j] = -math.sin(ang)
        az[j] = math.cos(ang)
        dx[j] = -math.cos(ang)
        dz[j] = -math.sin(ang)
        eta[j] = math.exp(params[3 * j + 1])
        logmu[j] = params[3 * j + 2]
    return ax, az, dx, dz, eta, logmu


@numba.njit(cache=True, fastmath=False)
def _lobe_energy(eta, logmu, eg):
    """``Σ_j mu_j I(eta_j)`` over the sphere; adds its derivatives by ``log eta_j`` and ``log mu_j``
    into ``eg`` (``[delta, log eta, log mu] * J``). ``I(eta) = 2 pi (1 - e^{-2 eta}) / eta = 4 pi
    expm1_over_x(-2 eta)``, ``dI/dlog eta = 2 pi (2 eta e^{-2 eta} - (1 - e^{-2 eta})) / eta``."""
    energy = 0.0
    for j in range(eta.size):
        e2 = math.exp(-2.0 * eta[j])
        om = -math.expm1(-2.0 * eta[j])
        integral = 2.0 * math.pi * om / eta[j]
        mu = math.exp(logmu[j])
        energy += mu * integral
        eg[3 * j + 1] += mu * 2.0 * math.pi * (2.0 * eta[j] * e2 - om) / eta[j]
        eg[3 * j + 2] += mu * integral
    return energy


@numba.njit(cache=True, fastmath=False)
def _lobes_at(ax, az, eta, logmu, x, z, g, c1):
    """``Σ_j G_j`` at the in-plane direction ``(x, ., z)``, writing each lobe's value ``g[j]`` and
    its exponent's factor ``c1[j] = a_j.w - 1`` for the gradient."""
    total = 0.0
    for j in range(ax.shape[0]):
        c = ax[j] * x + az[j] * z - 1.0
        c1[j] = c
        g[j] = math.exp(logmu[j] + eta[j] * c)
        total += g[j]
    return total


@numba.njit(cache=True, fastmath=False)
def _loss_grad(params, theta_o, wi, weight, eweight, target, scale, energy_weight, target_energy, grad):
    """Loss and gradient in ``params = [delta, log eta, log mu] * J``.

    ``loss = Σ_k w_k (Σ_j G_j(wi_k) - f_k)^2 / scale + lambda (E - E_t)^2 / E_t^2`` with the
    lobes' exact energy ``E = Σ_j mu_j 2 pi (1 - e^{-2 eta_j}) / eta_j`` (Iwasaki 2013, eq. (7);
    over the whole sphere, so a lobe's leak below the horizon counts, and a lobe between
    quadrature nodes cannot hide a large amplitude) and the target's ``E_t = Σ_k e_k f_k``
    (``w``: the L2 weights, ``e``: the solid-angle weights, unused here but kept for the caller).
    ``G_j = exp(log mu_j + eta_j (a_j.w - 1))``; ``dG/dlog mu = G``,
    ``dG/dlog eta = G eta (a.w - 1)``, ``dG/ddelta = G eta (da/ddelta . w)`` with
    ``da/ddelta = (-cos, 0, -sin)`` of the lobe's polar angle.
    """
    nlobes = params.size // 3
    k_count = wi.shape[0]
    eg = np.zeros(params.size)
    for p in range(params.size):
        grad[p] = 0.0
    ax, az, dx, dz, eta, logmu = _lobe_terms(params, theta_o)
    g = np.empty(nlobes)
    c1 = np.empty(nlobes)
    loss = 0.0
    for k in range(k_count):
        x, z = wi[k, 0], wi[k, 2]
        total = _lobes_at(ax, az, eta, logmu, x, z, g, c1)
        res = total - target[k]
        wr = weight[k] * res
        loss += wr * res
        for j in range(nlobes):
            gj = 2.0 * wr * g[j]
            grad[3 * j] += gj * eta[j] * (dx[j] * x + dz[j] * z)
            grad[3 * j + 1] += gj * eta[j] * c1[j]
            grad[3 * j + 2] += gj
    energy = _lobe_energy(eta, logmu, eg)
    rel = (energy - target_energy) / target_energy
    for p in range(params.size):
        grad[p] = grad[p] / scale + 2.0 * energy_weight * rel * eg[p] / target_energy
    return loss / scale + energy_weight * rel * rel


@numba.njit(cache=True, fastmath=False)
def _loss_grad_worst(params, theta_o, wi, weight, target, scale, energy_weight, target_energy,
                     beta, power, fpk, dirs, light_eta, light_scale, light_target, light_u, point_u,
                     grad, cosw, node_energy):
    """:func:`_loss_grad` plus ``beta V^2`` with the worst-case term ``V`` of :class:`WorstCase`.

    ``cosw``: a factor per node on the lobes' value (1, or ``max(0, n.wi)`` for the exact-cosine
    variant, whose lobes the runtime multiplies by the clamped cosine); ``node_energy``: the
    energy term's ``E`` is ``Σ_k w_k cosw_k Σ_j G_j`` on the nodes instead of the lobes' exact
    energy over the sphere (a lobe below the horizon is cut by the cosine, so its energy there
    does not count).

    ``V = (Σ_k u_k (r_k / f_r)^p + Σ_d u_d e_d^p)^(1/p)``: ``r_k`` the pointwise residual at the
    nodes, ``e_d = (Σ_j ∫ G_j L_d - T_d)`` for test light ``d`` (``T_d`` its target response, both
    divided by the response to the same light at the mirror direction). The lobes' responses are
    exact SG inner products (Iwasaki 2013, eq. (8)) ``2 pi mu (e^{R-s} - e^{-R-s}) / R`` with
    ``R = |eta a + eta_L d|``, ``s = eta + eta_L``; their derivatives: ``dR/d eta = (eta +
    eta_L a.d) / R``, ``dR/d delta = eta eta_L (da/d delta . d) / R``, ``d/d s = -1``.
    """
    nlobes = params.size // 3
    eg = np.zeros(params.size)
    gw = np.zeros(params.size)
    for p in range(params.size):
        grad[p] = 0.0
    ax, az, dx, dz, eta, logmu = _lobe_terms(params, theta_o)
    g = np.empty(nlobes)
    c1 = np.empty(nlobes)
    loss = 0.0
    ssum = 0.0
    node_e = 0.0
    for k in range(wi.shape[0]):
        x, z = wi[k, 0], wi[k, 2]
        total = _lobes_at(ax, az, eta, logmu, x, z, g, c1)
        cw = cosw[k]
        total *= cw
        for j in range(nlobes):
            g[j] *= cw
        if node_energy:
            node_e += weight[k] * total
            for j in range(nlobes):
                ew = weight[k] * g[j]
                eg[3 * j] += ew * eta[j] * (dx[j] * x + dz[j] * z)
                eg[3 * j + 1] += ew * eta[j] * c1[j]
                eg[3 * j + 2] += ew
        res = total - target[k]
        wr = weight[k] * res
        loss += wr * res
        q = res / fpk
        qpm = 1.0
        for _ in range(power - 1):
            qpm *= q
        ssum += point_u[k] * qpm * q
        dq = point_u[k] * power * qpm / fpk
        for j in range(nlobes):
            gj = 2.0 * wr * g[j] / scale
            gq = dq * g[j]
            da = eta[j] * (dx[j] * x + dz[j] * z)
            grad[3 * j] += gj * da
            grad[3 * j + 1] += gj * eta[j] * c1[j]
            grad[3 * j + 2] += gj
            gw[3 * j] += gq * da
            gw[3 * j + 1] += gq * eta[j] * c1[j]
            gw[3 * j + 2] += gq
    mus = np.empty(nlobes)
    sd = np.empty(nlobes)
    for j in range(nlobes):
        mus[j] = math.exp(logmu[j])
    for d in range(dirs.shape[0]):
        el = light_eta[d]
        px, py, pz = dirs[d, 0], dirs[d, 1], dirs[d, 2]
        resp = 0.0
        for j in range(nlobes):
            vx = eta[j] * ax[j] + el * px
            vy = el * py
            vz = eta[j] * az[j] + el * pz
            rr = math.sqrt(vx * vx + vy * vy + vz * vz)
            sj = eta[j] + el
            mu = mus[j] * light_scale[d]
            if rr > 1e-8:
                ep = math.exp(rr - sj)
                em = math.exp(-rr - sj) if rr + sj < 700.0 else 0.0
                h = (ep - em) / rr
                dh = ((ep + em) * rr - (ep - em)) / (rr * rr)
                dr_eta = (eta[j] + el * (ax[j] * px + az[j] * pz)) / rr
                dr_delta = eta[j] * el * (dx[j] * px + dz[j] * pz) / rr
            else:
                h = 2.0 * math.exp(-sj)
                dh = 0.0
                dr_eta = 0.0
                dr_delta = 0.0
            val = 2.0 * math.pi * mu * h
            resp += val
            g[j] = val
            c1[j] = 2.0 * math.pi * mu * (dh * dr_eta - h) * eta[j]  # d/d log eta
            sd[j] = 2.0 * math.pi * mu * dh * dr_delta  # d/d delta
        e = resp - light_target[d]
        epm = 1.0
        for _ in range(power - 1):
            epm *= e
        ssum += light_u[d] * epm * e
        de = light_u[d] * power * epm
        for j in range(nlobes):
            gw[3 * j] += de * sd[j]
            gw[3 * j + 1] += de * c1[j]
            gw[3 * j + 2] += de * g[j]
    if node_energy:
        energy = node_e
    else:
        energy = _lobe_energy(eta, logmu, eg)
    rel = (energy - target_energy) / target_energy
    vw = 0.0
    if ssum > 0.0:
        vw = ssum ** (1.0 / power)
    fac = 0.0
    if ssum > 0.0:
        fac = 2.0 * beta * vw * vw / (power * ssum)
    for p in range(params.size):
        grad[p] = grad[p] + 2.0 * energy_weight * rel * eg[p] / target_energy + fac * gw[p]
    return loss / scale + energy_weight * rel * rel + beta * vw * vw


class _PointOnly:
    """The pointwise part of :class:`WorstCase` alone, without its weight (beta = 0)."""

    def __init__(self, n):
        self.fpk, self.point_u, self.points_share = 1.0, np.full(n, 1.0 / n), 1.0


def _point_only(n):
    return _PointOnly(n)


class WorstCase:
    """Test lights of the worst-case term of the loss: the SG-light error measure, densely.

    For an SG light ``L`` of sharpness ``eta_L`` at ``d`` the error is
    ``|Σ_j ∫ G_j L - ∫ f L| / ∫ f L_r`` with ``L_r`` the same light at the mirror direction. The
    target responses ``∫ f L`` are sums over the slice's quadrature nodes, computed once; the
    lobes' are exact SG inner products. Lights: every ``eta_L`` of :data:`WORST_LIGHTS` up to
    :data:`WORST_LIGHT_LIMIT` times the lobe's sharpness ``eta_b = 1 / (2 alpha^2 cos theta_o)`` (sharper ones resolve
    finer than the nodes; the pointwise term below stands for them) and always the broadest, at
    the mirror direction and on rings about it at 0.5, 1, ... 2.5 combined widths
    ``sqrt(1/eta_b + 1/eta_L)`` (at most 90 degrees), 5 azimuths over the half circle (the slice
    is symmetric about the plane of incidence); and the limit of a light much sharper than the
    lobe, ``r_k / f(mirror)`` at every node. :func:`_loss_grad_worst` takes the power mean of all
    of these errors (each light's group and the pointwise group weighted equally), a smooth
    stand-in for the largest one.
    """

    def __init__(self, theta_o, cos_o, alpha, wi, weight, target, f_mirror):
        r = np.array([-math.sin(theta_o), 0.0, math.cos(theta_o)])
        eta_b = 1.0 / (2.0 * alpha * alpha * max(cos_o, 0.1))
        fpk = f_mirror if f_mirror > 0 else (float(target.max()) if target.size and target.max() > 0 else 1.0)
        u_t = np.array([r[2], 0.0, -r[0]])
        v_t = np.array([0.0, 1.0, 0.0])
        dirs_all, eta_all, scale_all, tgt_all, u_all = [], [], [], [], []
        for eta_l in WORST_LIGHTS:
            if eta_l > WORST_LIGHT_LIMIT * eta_b and eta_l != WORST_LIGHTS[0]:
                continue
            width = math.sqrt(1.0 / eta_b + 1.0 / eta_l)
            dirs = [r]
            for k in np.arange(1, 6) * 0.5:
                ang = min(k * width, 0.5 * math.pi)
                for phi in np.linspace(0.0, math.pi, 5):
                    dirs.append(math.cos(ang) * r + math.sin(ang) * (math.cos(phi) * u_t + math.sin(phi) * v_t))
            dirs = np.asarray(dirs)
            # the nodes cover the half space y >= 0 with double weights (the slice is symmetric
            # about the plane of incidence), so a light off the plane is averaged with its mirror
            mirror = dirs * np.array([1.0, -1.0, 1.0])
            kernel = 0.5 * (np.exp(eta_l * (dirs @ wi.T - 1.0)) + np.exp(eta_l * (mirror @ wi.T - 1.0)))
            resp = (kernel * weight[None]) @ target
            ref = float(resp[0])
            if not ref > 0:
                continue
            # dividing the lobes' response by ref is the same as dividing the light's amplitude
            dirs_all.append(dirs)
            eta_all.append(np.full(dirs.shape[0], eta_l))
            scale_all.append(np.full(dirs.shape[0], 1.0 / ref))
            tgt_all.append(resp / ref)
            u_all.append(np.full(dirs.shape[0], 1.0 / dirs.shape[0]))
        total = len(dirs_all) + 1
        cat = (lambda parts, shape: np.concatenate(parts) if parts else np.zeros(shape))
        self.dirs = cat(dirs_all, (0, 3))
        self.light_eta = cat(eta_all, 0)
        self.light_scale = cat(scale_all, 0)
        self.light_target = cat(tgt_all, 0)
        self.light_u = cat(u_all, 0) / total
        self.point_u = np.full(wi.shape[0], 1.0 / (wi.shape[0] * total))
        #: the factor that makes the pointwise group's weights sum to 1 (the exact-cosine fit
        #: uses that group alone)
        self.points_share = float(total)
        self.fpk = fpk


def _lobe_basis(params, theta_o, wi, cosine=False):
    """Unit-amplitude lobe values ``(K, J)`` for the shape parameters (``cosine``: times
    ``max(0, n.wi)``, the exact-cosine variant)."""
    nlobes = params.size // 3
    delta = params[0::3]
    eta = np.exp(params[1::3])
    ang = theta_o + delta
    axes = np.stack([-np.sin(ang), np.zeros(nlobes), np.cos(ang)], axis=-1)
    out = np.exp(eta[None] * (wi @ axes.T - 1.0))
    return out * np.maximum(wi[:, 2], 0.0)[:, None] if cosine else out


# --------------------------------------------------------------------------------------------
# one slice
# --------------------------------------------------------------------------------------------

def initial_guess(lobes: int, cos_o: float, alpha: float, target_peak: float):
    """A starting point: lobes at the mirror direction with sharpness spread by factors of 3
    about the reflected-NDF sharpness ``2 / alpha^2 / (4 cos_o)`` (the warp of Wang et al. 2009),
    sharing the peak value."""
    eta0 = 2.0 / (alpha * alpha) / (4.0 * max(cos_o, 0.1))
    eta0 = float(np.clip(eta0, 0.5, 1e7))
    spread = 3.0 ** (np.arange(lobes) - 0.5 * (lobes - 1))
    params = np.empty(3 * lobes)
    params[0::3] = 0.0
    params[1::3] = np.log(eta0 * spread)
    params[2::3] = math.log(max(target_peak, 1e-30) / lobes)
    return params


def fit_shapes(params0, theta_o, wi, weight, target, *, fix_delta=False, maxeval=300,
               energy_weight=None, eweight=None, anchor=None, smoothness=0.0, worst=None, cosine=False,
               max_sharpness=None):
    """Minimise the loss from ``params0``; returns ``(params, sqrt(loss))`` (without the prior).

    ``worst``: a :class:`WorstCase` adds its term (``beta V^2``, :data:`WORST_WEIGHT`).
    ``cosine``: the exact-cosine variant (the lobes times ``max(0, n.wi)`` are fitted to the
    target, the energy term on the nodes, the worst-case term pointwise only: its test lights'
    responses are exact SG inner products, which a cosine-cut lobe does not have).
    ``fix_delta``: False, True (every delta 0) or an array of fixed deltas (normal incidence of
    the exact-cosine variant: each lobe coaxial with ``n``, pointing up (0) or down (pi)).

    With an ``anchor`` (the neighbouring texel's parameters) the loss gets the smoothness prior
    ``kappa Σ_j ((delta_j - delta'_j)^2 + (log eta_j - log eta'_j)^2)``, ``kappa = smoothness``:
    it keeps each lobe in its slot from texel to texel, so bilinear interpolation between texels
    blends like with like. The returned error is the L2 error alone.

    nlopt's LD_LBFGS; a ``RoundoffLimited`` stop (the loss is flat to rounding) keeps the best
    point seen, which is what the objective records.
    """
    if energy_weight is None:
        energy_weight = ENERGY_WEIGHT
    scale = float(np.sum(weight * target * target))
    scale = scale if scale > 0 else 1.0
    if eweight is None:
        eweight = weight
    target_energy = float(np.sum(eweight * target))
    target_energy = target_energy if target_energy > 0 else 1.0
    n = params0.size
    best = {"f": np.inf, "x": params0.copy(), "l2": np.inf}
    gbuf = np.empty(n)

    mask = np.zeros(n)
    mask[0::3] = 1.0
    mask[1::3] = 1.0
    anchor_v = None if anchor is None else np.asarray(anchor, float)

    cosw = np.maximum(wi[:, 2], 0.0) if cosine else np.ones(wi.shape[0])
    no_lights = np.zeros((0, 3)), np.zeros(0)

    def objective(x, grad):
        if cosine:
            wc = worst if worst is not None else _point_only(wi.shape[0])
            f = _loss_grad_worst(x, theta_o, wi, weight, target, scale, energy_weight, target_energy,
                                 WORST_WEIGHT if worst is not None else 0.0, WORST_POWER, wc.fpk,
                                 no_lights[0], no_lights[1], no_lights[1], no_lights[1], no_lights[1],
                                 wc.point_u * wc.points_share, gbuf, cosw, True)
        elif worst is None:
            f = _loss_grad(x, theta_o, wi, weight, eweight, target, scale, energy_weight, target_energy, gbuf)
        else:
            f = _loss_grad_worst(x, theta_o, wi, weight, target, scale, energy_weight, target_energy,
                                 WORST_WEIGHT, WORST_POWER, worst.fpk, worst.dirs, worst.light_eta,
                                 worst.light_scale, worst.light_target, worst.light_u, worst.point_u, gbuf,
                                 cosw, False)
        if anchor_v is not None and smoothness > 0.0:
            dx = (x - anchor_v) * mask
            f_total = f + smoothness * float(dx @ dx)
            g_total = gbuf + 2.0 * smoothness * dx
        else:
            f_total, g_total = f, gbuf
        if grad.size > 0:
            grad[:] = g_total
        if f_total < best["f"]:
            best["f"], best["x"], best["l2"] = f_total, x.copy(), f
        return f_total

    lb, ub = _shape_bounds(n, theta_o, fix_delta, cosine, max_sharpness)
    _run_lbfgs(objective, np.clip(params0, lb, ub), lb, ub, 1e-10 if worst is None else WORST_FTOL, maxeval)
    return best["x"], math.sqrt(max(best["l2"], 0.0))


def _shape_bounds(n, theta_o, fix_delta, cosine, max_sharpness):
    """Lower and upper bounds ``(n,)`` of the packed ``(delta, log eta, log mu)`` per lobe."""
    lb = np.empty(n)
    ub = np.empty(n)
    # The axis's polar angle theta_o + delta stays within [-pi/2, pi/2]: above the horizon,
    # inside the region the quadrature covers (a lobe below it would only leak light).
    if fix_delta is not False and fix_delta is not None:
        fixed = np.zeros(n // 3) if fix_delta is True else np.asarray(fix_delta, float)
        lb[0::3], ub[0::3] = fixed - 1e-12, fixed + 1e-12
    elif cosine:
        # the clamped cosine cuts a lobe at the horizon: any polar angle in the plane is allowed
        lb[0::3], ub[0::3] = -math.pi - theta_o, math.pi - theta_o
    else:
        lb[0::3], ub[0::3] = -DELTA_BOUND, DELTA_BOUND - theta_o
    lb[1::3], ub[1::3] = LOG_SHARPNESS_BOUNDS
    if max_sharpness is not None:
        ub[1::3] = min(LOG_SHARPNESS_BOUNDS[1], math.log(max_sharpness))
    lb[2::3], ub[2::3] = LOG_AMPLITUDE_BOUNDS
    return lb, ub


def _run_lbfgs(objective, x0, lb, ub, ftol, maxeval):
    """nlopt's LD_LBFGS from ``x0``; the objective records the best point it sees. A
    ``RoundoffLimited`` stop, a NaN objective (ValueError) and nlopt's generic failure when a line
    search cannot progress from a boundary (RuntimeError) end the run: the best point is kept."""
    opt = nlopt.opt(nlopt.LD_LBFGS, x0.size)
    opt.set_lower_bounds(lb)
    opt.set_upper_bounds(ub)
    opt.set_min_objective(objective)
    opt.set_ftol_rel(ftol)
    opt.set_xtol_rel(1e-8)
    opt.set_maxeval(maxeval)
    try:
        opt.optimize(x0)
    except (nlopt.RoundoffLimited, ValueError, RuntimeError, _NLOPT_FAILURE):
        pass


def fresnel_pair(params, theta_o, wi, weight, target_a, target_b, energy_weight=None, eweight=None,
                 cosine=False):
    """With the shapes fixed, non-negative least squares for the amplitudes ``A_j``, ``B_j``.

    The same loss as :func:`fit_shapes` (L2 plus the energy term, one extra row of the system),
    solved once for ``f_A`` and once for ``f_B``; since the loss is linear in the amplitudes, their
    sum is the F = 1 fit.
    """
    if energy_weight is None:
        energy_weight = ENERGY_WEIGHT
    if eweight is None:
        eweight = weight
    target = target_a + target_b
    scale = float(np.sum(weight * target * target)) or 1.0
    total_energy = float(np.sum(eweight * target)) or 1.0
    basis = _lobe_basis(params, theta_o, wi, cosine)
    rows = basis * np.sqrt(weight / scale)[:, None]
    # exact lobe integrals (Iwasaki 2013, eq. (7)), as in the shape fit's energy term (on the
    # nodes for the exact-cosine variant)
    from sgbake.sg import integral

    if cosine:
        energy_row = math.sqrt(energy_weight) / total_energy * (eweight @ basis)
    else:
        energy_row = math.sqrt(energy_weight) / total_energy * integral(np.exp(params[1::3]), 1.0)
    system = np.vstack([rows, energy_row[None]])
    out = []
    for part in (target_a, target_b):
        rhs = np.concatenate([part * np.sqrt(weight / scale),
                              [math.sqrt(energy_weight) / total_energy * float(eweight @ part)]])
        out.append(nnls(system, rhs)[0])
    return out[0], out[1]


def seed_product(theta_o, delta, sharpness, amplitude_a, amplitude_b):
    """The seed variant's product with the cosine SG about ``n`` (Iwasaki 2013, eq. (2)-(5)).

    In the plane of incidence, with the polar angle ``phi = theta_o + delta`` of a lobe:
    ``v = eta a + eta_c n``, new sharpness ``|v|``, new polar angle ``atan2(-v_x, v_z)``, and
    the amplitude factor ``mu_c exp(|v| - eta - eta_c)`` with the exponent in the stable form
    ``-eta eta_c |a - n|^2 / (|v| + eta + eta_c)`` (sgbake.sg.product).
    """
    from sgbake import sg

    phi = theta_o + np.asarray(delta)
    axes = np.stack([-np.sin(phi), np.zeros_like(phi), np.cos(phi)], axis=-1)
    nrm = np.broadcast_to(np.array([0.0, 0.0, 1.0]), axes.shape)
    ax, eta, fa = sg.product(axes, sharpness, amplitude_a, nrm, np.full(np.shape(sharpness), COSINE_SHARPNESS),
                             np.full(np.shape(sharpness), COSINE_AMPLITUDE))
    fb = sg.product(axes, sharpness, amplitude_b, nrm, np.full(np.shape(sharpness), COSINE_SHARPNESS),
                    np.full(np.shape(sharpness), COSINE_AMPLITUDE))[2]
    new_phi = np.arctan2(-ax[..., 0], ax[..., 2])
    return new_phi - theta_o, eta, fa, fb


def _share_merged(params, a, b, tol=1e-2):
    """Lobes whose shapes coincide (``|d log eta|`` and ``sqrt(eta) |d delta|`` below ``tol``)
    share their amplitudes equally.

    Where the fit merges lobes (a broad slice that one lobe fits as well as three), NNLS gives the
    whole amplitude to an arbitrary one of them, a different one from texel to texel; bilinear
    interpolation between such texels would mix a live lobe's energy with a dead lobe's shape.
    Equal shares make the split the same everywhere; the sum of the lobes is unchanged.
    """
    p = np.asarray(params, float).reshape(-1, 3)
    a, b = a.copy(), b.copy()
    n = p.shape[0]
    group = list(range(n))
    for i in range(n):
        for j in range(i):
            eta = math.exp(0.5 * (p[i, 1] + p[j, 1]))
            if abs(p[i, 1] - p[j, 1]) < tol and math.sqrt(eta) * abs(p[i, 0] - p[j, 0]) < tol:
                group[i] = group[j]
                break
    for g in set(group):
        members = [k for k in range(n) if group[k] == g]
        if len(members) > 1:
            a[members] = a[members].mean()
            b[members] = b[members].mean()
    return a, b


def match_order(params, reference):
    """Permute the lobes of ``params`` (shape parameters, ``3 J``) to sit closest to ``reference``.

    The distance is ``Σ_j (log eta_j - log eta'_j)^2 + (delta_j - delta'_j)^2``, minimised over
    all J! orders (J <= 4). Used where a fresh fit replaces a warm start, so that each LUT slot
    keeps holding the same lobe and bilinear interpolation never mixes two different lobes.
    """
    import itertools

    p = np.asarray(params, float).reshape(-1, 3)
    q = np.asarray(reference, float).reshape(-1, 3)
    best, best_cost = None, np.inf
    for perm in itertools.permutations(range(p.shape[0])):
        pp = p[list(perm)]
        cost = float(np.sum((pp[:, 1] - q[:, 1]) ** 2 + (pp[:, 0] - q[:, 0]) ** 2))
        if cost < best_cost:
            best, best_cost = list(perm), cost
    return best


#: An exact-cosine lobe of which less than this fraction of ``∫ G`` lies above the horizon
#: (``∫ G max(0, n.w) / ∫ G``, Tokuyoshi's fit) is dropped (its energy set to 0): the nodes see
#: almost nothing of it, so neither the L2 nor the energy term bounds its amplitude (a fit put
#: e^40 there), while the runtime's cosine integral is only within 0.0013 of ``∫ G`` and the
#: table's bilinear interpolation can turn the lobe up between nodes (a glossy sphere went to
#: 215 % image error). At 1e-2 that error is at most 13 % of what a kept lobe contributes.
HIDDEN_FRACTION = 1e-2


def _drop_hidden(params, theta_o, a, b):
    """``a, b`` with the lobes the horizon hides (:data:`HIDDEN_FRACTION`) set to 0."""
    from sgbake import sg

    phi = theta_o + params[0::3]
    eta = np.exp(params[1::3])
    axes = np.stack([-np.sin(phi), np.zeros_like(phi), np.cos(phi)], axis=-1)
    frac = sg.irradiance_tokuyoshi(axes, eta, np.ones_like(eta), np.broadcast_to([0.0, 0.0, 1.0], axes.shape))
    frac = frac * sg.normalized_amplitude(eta)
    keep = frac >= HIDDEN_FRACTION
    return np.where(keep, a, 0.0), np.where(keep, b, 0.0)


def _down_starts(lobes, cosine):
    """Masks of the lobes that start pointing down: none, and for the exact-cosine variant the
    first (after :func:`initial_guess`, the broadest)."""
    yield np.zeros(lobes, bool)
    if cosine:
        down = np.zeros(lobes, bool)
        down[0] = True
        yield down


class SliceFit:
    """Result of one slice fit: lobe arrays of shape ``(J,)`` and the fit's relative L2 error."""

    __slots__ = ("delta", "sharpness", "a", "b", "shape_params", "error", "loss")

    def __init__(self, delta, sharpness, a, b, shape_params, error, loss=None):
        self.delta, self.sharpness, self.a, self.b = delta, sharpness, a, b
        self.shape_params, self.error = shape_params, error
        #: the square root of the minimised loss (without the smoothness prior), for comparing fits
        self.loss = error if loss is None else loss


def _cold_fit(lobes, cos_o, theta_o, alpha, nodes, fix_delta, worst, cosine, cap):
    """A slice's shapes without a warm start: the best of a few starts, ``(params, error)``."""
    wi, weight, eweight, target = nodes
    peak = float(target.max()) if target.size else 1.0
    params, err = None, np.inf
    for down in _down_starts(lobes, cosine):
        # exact-cosine: the broadest lobe may also start pointing away from the mirror direction
        # (at normal incidence: down, -n), where a rough slice rho_s grows towards the horizon
        # (GGX at roughness 1 and n.v = 1: rho_s = 1 / (2 pi (1 + n.wi)))
        for eta_scale in (1.0, 0.3, 3.0):
            p0 = initial_guess(lobes, cos_o, alpha, peak)
            p0[1::3] += math.log(eta_scale)
            p0[0::3] = np.where(down, math.pi - theta_o, 0.0)
            if down.any():
                p0[1] = math.log(0.5)
            fixed = np.where(down, math.pi, 0.0) if (fix_delta and cosine) else fix_delta
            p, e = fit_shapes(p0, theta_o, wi, weight, target, fix_delta=fixed, maxeval=600,
                              eweight=eweight, worst=worst, cosine=cosine, max_sharpness=cap)
            if e < err:
                params, err = p, e
    return params, err


def _worst_case_pair(params, a, b, slice_share):
    """The Fresnel pair with the worst-case fit's own amplitudes: the shape fit's amplitudes
    minimise the worst-case loss; the least-squares pair ``(a, b)`` only says how each lobe splits
    between the f0 part and the rest (where NNLS leaves a lobe without a finite share, e.g. a lobe
    the cosine cuts to nothing on every node, it takes the slice's own f0 share)."""
    mu = np.exp(params[2::3])
    tot = a + b
    ok = np.isfinite(tot) & (tot > 0)
    share = np.full(tot.shape, slice_share)
    share[ok] = np.clip(a[ok] / tot[ok], 0.0, 1.0)
    return mu * share, mu * (1.0 - share)


def fit_slice(model: str, cos_o: float, roughness: float, lobes: int, variant: str = "cosine-weighted",
              warm=None, brdf=None, n_azimuth: int = 16, alpha=None) -> SliceFit:
    """Fit ``lobes`` SGs to one slice.

    Parameters
    ----------
    model : str
        A key of :data:`sgbake.brdf.models.MODELS` (ignored when ``brdf`` is given).
    cos_o : float
        ``n.wo``, clamped to ``[COS_MIN, 1]`` by the caller.
    roughness : float
    lobes : int
        J, 1..4.
    variant : {"exact-cosine", "cosine-weighted", "seed"}
    warm : ndarray of shape (3 J,), optional
        Shape parameters to start from (a neighbouring texel's); without it a few starts are tried.
    brdf : callable, optional
        ``(wi (K, 3), wo (3,)) -> rho (K,)`` for a measured BRDF in the local frame.
    alpha : float, optional
        The width used for the quadrature grid (default: the model's alpha).

    Returns
    -------
    SliceFit
        Lobes in the stored form: ``delta`` (radians from the mirror direction), ``sharpness``
        and the Fresnel pair ``a``, ``b`` (for the seed variant, after the cosine product).
    """
    if alpha is None:
        alpha = float(models.alpha_from_roughness(roughness))
    theta_o = math.acos(min(max(cos_o, 0.0), 1.0))
    wi, weight = slice_nodes(cos_o, alpha, n_azimuth)
    fa, fb = slice_targets(model, cos_o, roughness, wi, variant, brdf=brdf)
    target = fa + fb
    eweight = weight
    cosine = variant == "exact-cosine"
    cap = NEEDLE_LIMIT * 2.0 / (alpha * alpha) / (4.0 * max(cos_o, 0.02)) if cosine else None
    fix_delta = cos_o >= 1.0 - 1e-12
    worst = None
    if WORST_WEIGHT > 0.0:
        r = np.array([[-math.sqrt(max(1.0 - cos_o * cos_o, 0.0)), 0.0, cos_o]])
        f_mirror = float(sum(slice_targets(model, cos_o, roughness, r, variant, brdf=brdf))[0])
        worst = WorstCase(theta_o, cos_o, alpha, wi, weight, target, f_mirror)
    if warm is not None:
        warm = np.asarray(warm, float)
        if fix_delta and cosine:
            # normal incidence keeps each lobe of the warm start up (0) or down (pi)
            fix_delta = np.where(np.abs(warm[0::3]) > 0.5 * math.pi, math.pi, 0.0)
            warm = warm.copy()
            warm[0::3] = fix_delta
        params, err = fit_shapes(warm, theta_o, wi, weight, target, fix_delta=fix_delta,
                                 eweight=eweight, anchor=warm, smoothness=SMOOTHNESS, worst=worst, cosine=cosine,
                                 max_sharpness=cap)
    else:
        params, err = _cold_fit(lobes, cos_o, theta_o, alpha, (wi, weight, eweight, target), fix_delta,
                                worst, cosine, cap)
    a, b = fresnel_pair(params, theta_o, wi, weight, fa, fb, eweight=eweight, cosine=cosine)
    if worst is not None:
        a, b = _worst_case_pair(params, a, b, float(fa.sum() / max(target.sum(), 1e-300)))
    a, b = _share_merged(params, a, b)
    if cosine:
        a, b = _drop_hidden(params, theta_o, a, b)
    if warm is None:
        # A fresh start orders its lobes by sharpness; warm starts keep their neighbour's order, so
        # a lobe keeps its slot across the LUT (sorting there would swap lobes where two sharpnesses
        # cross, a jump that bilinear interpolation would smear).
        order = np.argsort(params[1::3])
        params = params.reshape(-1, 3)[order].ravel()
        a, b = a[order], b[order]
    delta = params[0::3].copy()
    sharpness = np.exp(params[1::3])
    lobe_sum = _lobe_basis(params, theta_o, wi, cosine) @ (a + b)
    l2 = math.sqrt(float(np.sum(weight * (lobe_sum - target) ** 2)) / max(float(np.sum(weight * target ** 2)), 1e-300))
    if variant == "seed":
        delta, sharpness, a, b = seed_product(theta_o, delta, sharpness, a, b)
    return SliceFit(delta, sharpness, a, b, params, l2, err)
