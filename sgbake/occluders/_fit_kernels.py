"""Compiled kernels of the sphere optimiser: a soft union of spheres against labelled samples.

Each sample ``j`` is a ray ``o_j + t d_j`` (``t >= 0``) or, with ``d_j = 0``, a point; its label
``y_j`` says whether the mesh blocks the ray (Embree) or contains the point (ray parity). A sphere
``k`` covers the sample softly, ``s_jk = sigmoid((r_k - dist_jk) / tau)``, with ``dist_jk`` the
distance from the centre to the ray (or point); the union covers it with
``o_j = 1 - prod_k (1 - s_jk)``. The loss is ``sum_j w_j (o_j - y_j)^2``; as ``tau -> 0`` it is
the weighted count of samples the hard spheres get wrong. ``log(1 - s) = -softplus(u)`` keeps the
product exact when a sphere covers a sample fully, and ``d o_j / d u_jk = (1 - o_j) s_jk``.

Pass one runs over samples, pass two over spheres, each summing in a fixed order, so the loss and
gradient are the same bytes on any number of threads (the fit is deterministic).
"""

from __future__ import annotations

import numba
import numpy as np

#: Below this ``u = (r - dist) / tau`` a sphere's soft cover is under ``e^-10`` (4.5e-5) and is
#: skipped: the loss changes by less than that per sample.
CUTOFF = -10.0


@numba.njit(cache=True, inline="always")
def _distance(c0, c1, c2, ox, oy, oz, dx, dy, dz):
    """Distance from centre ``c`` to the ray (or point when d = 0) and the closest point offset."""
    vx, vy, vz = c0 - ox, c1 - oy, c2 - oz
    t = vx * dx + vy * dy + vz * dz
    if t < 0.0:
        t = 0.0
    ex, ey, ez = vx - t * dx, vy - t * dy, vz - t * dz
    return np.sqrt(ex * ex + ey * ey + ez * ez), ex, ey, ez


@numba.njit(cache=True, parallel=True)
def soft_union_loss(spheres, origins, directions, labels, weights, tau):
    """Loss and gradient ``(loss, grad (M, 4))`` of the soft union (module docstring)."""
    n = origins.shape[0]
    m = spheres.shape[0]
    per_sample = np.zeros(n)
    coef = np.zeros(n)
    for j in numba.prange(n):
        log_q = 0.0
        for k in range(m):
            dist, _, _, _ = _distance(spheres[k, 0], spheres[k, 1], spheres[k, 2], origins[j, 0],
                                      origins[j, 1], origins[j, 2], directions[j, 0],
                                      directions[j, 1], directions[j, 2])
            u = (spheres[k, 3] - dist) / tau
            if u < CUTOFF:
                continue
            # -softplus(u), stable on both sides
            if u > 0.0:
                log_q -= u + np.log1p(np.exp(-u))
            else:
                log_q -= np.log1p(np.exp(u))
        q = np.exp(log_q)
        o = 1.0 - q
        r = o - labels[j]
        per_sample[j] = weights[j] * r * r
        coef[j] = 2.0 * weights[j] * r * q
    grad = np.zeros((m, 4))
    for k in numba.prange(m):
        g0 = 0.0
        g1 = 0.0
        g2 = 0.0
        g3 = 0.0
        for j in range(n):
            if coef[j] == 0.0:
                continue
            dist, ex, ey, ez = _distance(spheres[k, 0], spheres[k, 1], spheres[k, 2], origins[j, 0],
                                         origins[j, 1], origins[j, 2], directions[j, 0],
                                         directions[j, 1], directions[j, 2])
            u = (spheres[k, 3] - dist) / tau
            if u < CUTOFF:
                continue
            s = 1.0 / (1.0 + np.exp(-u))
            dl_du = coef[j] * s / tau
            g3 += dl_du
            if dist > 0.0:
                # d dist / d c = (c - p*) / dist (the closest point moves along the ray: no term)
                g0 -= dl_du * ex / dist
                g1 -= dl_du * ey / dist
                g2 -= dl_du * ez / dist
        grad[k, 0] = g0
        grad[k, 1] = g1
        grad[k, 2] = g2
        grad[k, 3] = g3
    return per_sample.sum(), grad


@numba.njit(cache=True)
def greedy_cover(centres, radii, targets, weights, count):
    """Greedy weighted set cover (lazy, after Minoux 1978): pick ``count`` candidate spheres
    ``centres (C, 3), radii (C,)`` that cover the most weight of ``targets (T, 3)``.

    Returns the picked candidate indices ``(<= count,)`` in the order picked; stops early when
    nothing uncovered is left within reach. ``O(C T)`` distances for the first bounds, then one
    candidate's ``T`` per re-evaluation.
    """
    c = centres.shape[0]
    t = targets.shape[0]
    covered = np.zeros(t, np.bool_)
    bound = np.zeros(c)
    for i in range(c):
        r2 = radii[i] * radii[i]
        g = 0.0
        for j in range(t):
            dx = targets[j, 0] - centres[i, 0]
            dy = targets[j, 1] - centres[i, 1]
            dz = targets[j, 2] - centres[i, 2]
            if dx * dx + dy * dy + dz * dz <= r2:
                g += weights[j]
        bound[i] = g
    fresh = np.zeros(c, np.int64) - 1
    picked = np.empty(count, np.int64)
    n_picked = 0
    while n_picked < count:
        best = int(np.argmax(bound))
        if bound[best] <= 0.0:
            break
        if fresh[best] == n_picked:
            picked[n_picked] = best
            r2 = radii[best] * radii[best]
            for j in range(t):
                dx = targets[j, 0] - centres[best, 0]
                dy = targets[j, 1] - centres[best, 1]
                dz = targets[j, 2] - centres[best, 2]
                if dx * dx + dy * dy + dz * dz <= r2:
                    covered[j] = True
            bound[best] = 0.0
            n_picked += 1
            continue
        # gains only fall as more is covered, so a fresh gain that still leads is the best
        r2 = radii[best] * radii[best]
        g = 0.0
        for j in range(t):
            if covered[j]:
                continue
            dx = targets[j, 0] - centres[best, 0]
            dy = targets[j, 1] - centres[best, 1]
            dz = targets[j, 2] - centres[best, 2]
            if dx * dx + dy * dy + dz * dz <= r2:
                g += weights[j]
        bound[best] = g
        fresh[best] = n_picked
    return picked[:n_picked]
