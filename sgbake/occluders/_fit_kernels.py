"""Compiled kernels of the sphere optimiser: a soft union of spheres against labelled samples.

Each sample ``j`` is a ray ``o_j + t d_j`` (``t >= 0``) or, with ``d_j = 0``, a point; its label
``y_j`` says whether the mesh blocks the ray (Embree) or contains the point (ray parity). A sphere
``k`` covers the sample softly, ``s_jk = sigmoid((r_k - dist_jk) / tau)``, with ``dist_jk`` the
distance from the centre to the ray (or point); the union covers it with
``o_j = 1 - prod_k (1 - s_jk)``. The loss is ``sum_j w_j (o_j - y_j)^2``; as ``tau -> 0`` it is
the weighted count of samples the hard spheres get wrong. ``log(1 - s) = -softplus(u)`` keeps the
product exact when a sphere covers a sample fully, and ``d o_j / d u_jk = (1 - o_j) s_jk``.

The samples are summed in :data:`BLOCKS` fixed blocks added in order, so the loss and gradient
are the same bytes on any number of threads (the fit is deterministic).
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


#: The samples are cut into this many blocks, whatever the thread count: each block sums its own
#: loss and gradient, and the blocks are added in order, so the result is the same bytes on any
#: number of threads.
BLOCKS = 64


@numba.njit(cache=True, parallel=True)
def soft_union_loss(spheres, origins, directions, labels, weights, tau):
    """Loss and gradient ``(loss, grad (M, 4))`` of the soft union (module docstring).

    One pass over (sample, sphere) pairs: per sample, the spheres within the cutoff are kept with
    their geometry, ``q_j`` follows, and the sample's gradient goes to its block's buffer.
    """
    n = origins.shape[0]
    m = spheres.shape[0]
    blocks = min(BLOCKS, max(1, n))
    step = (n + blocks - 1) // blocks
    block_loss = np.zeros(blocks)
    block_grad = np.zeros((blocks, m, 4))
    for b in numba.prange(blocks):
        near = np.empty(m, np.int64)
        near_s = np.empty(m)
        near_e = np.empty((m, 4))
        lo = b * step
        hi = min(n, lo + step)
        for j in range(lo, hi):
            count = 0
            log_q = 0.0
            for k in range(m):
                dist, ex, ey, ez = _distance(spheres[k, 0], spheres[k, 1], spheres[k, 2],
                                             origins[j, 0], origins[j, 1], origins[j, 2],
                                             directions[j, 0], directions[j, 1], directions[j, 2])
                u = (spheres[k, 3] - dist) / tau
                if u < CUTOFF:
                    continue
                # -softplus(u), stable on both sides; s = sigmoid(u) from the same exponential
                if u > 0.0:
                    e = np.exp(-u)
                    log_q -= u + np.log1p(e)
                    sk = 1.0 / (1.0 + e)
                else:
                    e = np.exp(u)
                    log_q -= np.log1p(e)
                    sk = e / (1.0 + e)
                near[count] = k
                near_s[count] = sk
                near_e[count, 0] = ex
                near_e[count, 1] = ey
                near_e[count, 2] = ez
                near_e[count, 3] = dist
                count += 1
            q = np.exp(log_q)
            r = (1.0 - q) - labels[j]
            block_loss[b] += weights[j] * r * r
            coef = 2.0 * weights[j] * r * q
            if coef == 0.0:
                continue
            for c in range(count):
                k = near[c]
                dl_du = coef * near_s[c] / tau
                block_grad[b, k, 3] += dl_du
                dist = near_e[c, 3]
                if dist > 0.0:
                    # d dist / d c = (c - p*) / dist (the closest point moves along the ray: no term)
                    block_grad[b, k, 0] -= dl_du * near_e[c, 0] / dist
                    block_grad[b, k, 1] -= dl_du * near_e[c, 1] / dist
                    block_grad[b, k, 2] -= dl_du * near_e[c, 2] / dist
    loss = 0.0
    grad = np.zeros((m, 4))
    for b in range(blocks):
        loss += block_loss[b]
        grad += block_grad[b]
    return loss, grad


@numba.njit(cache=True, inline="always")
def _in_ball(points, j, centres, i, r2):
    """Whether point ``j`` lies in the ball of centre ``i`` and squared radius ``r2``."""
    dx = points[j, 0] - centres[i, 0]
    dy = points[j, 1] - centres[i, 1]
    dz = points[j, 2] - centres[i, 2]
    return dx * dx + dy * dy + dz * dz <= r2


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
            if _in_ball(targets, j, centres, i, r2):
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
                if _in_ball(targets, j, centres, best, r2):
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
            if _in_ball(targets, j, centres, best, r2):
                g += weights[j]
        bound[best] = g
        fresh[best] = n_picked
    return picked[:n_picked]
