"""Compiled inner loops of the lighting stage (numba, float64), parallel over samples.

Every SG is evaluated as ``exp(-0.5 eta |w - xi|^2)`` (docs/method.md, "Stable forms": no
overflow, no cancellation near the axis). Terms with exponent below ``-_CUT`` are skipped: they are
below ``exp(-40) = 4e-18`` of the lobe's peak, far under float32 storage precision.
"""

from __future__ import annotations

import contextlib

import numba
import numpy as np

_CUT = 40.0


def _chunks(n: int) -> int:
    return max(1, min(n, 4 * numba.get_num_threads()))


@contextlib.contextmanager
def threads(n: int):
    """Run numba's parallel loops on ``n`` threads inside the block (thread-local setting).

    The fit calls its kernels hundreds of times for a few milliseconds each; on a busy machine a
    two-thread OpenMP region of that size waits for a descheduled thread and was measured 250
    times slower than one thread (0.46 s against 1.8 ms), so short regions run on one.
    """
    old = numba.get_num_threads()
    numba.set_num_threads(max(1, min(int(n), numba.config.NUMBA_NUM_THREADS)))
    try:
        yield
    finally:
        numba.set_num_threads(old)


@numba.njit(cache=True, parallel=True)
def mixture_evaluate(dirs, axis, eta, mu):
    """``f(w_j) = sum_k mu_k G_k(w_j)``: ``(N, 3)`` float64 for directions ``(N, 3)``."""
    n = dirs.shape[0]
    k = axis.shape[0]
    out = np.zeros((n, 3))
    for j in numba.prange(n):
        wx, wy, wz = dirs[j, 0], dirs[j, 1], dirs[j, 2]
        for i in range(k):
            dx = wx - axis[i, 0]
            dy = wy - axis[i, 1]
            dz = wz - axis[i, 2]
            e = 0.5 * eta[i] * (dx * dx + dy * dy + dz * dz)
            if e <= _CUT:
                gi = np.exp(-e)
                out[j, 0] += mu[i, 0] * gi
                out[j, 1] += mu[i, 1] * gi
                out[j, 2] += mu[i, 2] * gi
    return out


@numba.njit(cache=True, inline="always", fastmath=True)
def exp_neg(e):
    """``exp(-e)`` for ``0 <= e <= _CUT`` in plain arithmetic, so that loops calling it vectorise
    (numba's ``np.exp`` is a scalar libm call here: no SVML). ``exp(-e / 64)`` by its Taylor
    series to degree 15 (remainder under ``0.625^16 / 16! = 3e-17``), squared six times.
    Measured relative error against ``math.exp`` on ``[0, 40]``: at most 1.5e-14 (the squarings
    multiply the rounding error by 64); :mod:`tests.lighting.test_kernels` checks it. Horner's
    steps are written out: a loop over a tuple of the coefficients does not vectorise (measured
    16 against 1.6 ms for :func:`mixture_evaluate_store` on 16k samples x 32 lobes)."""
    x = e * (1.0 / 64.0)
    p = -1.0 / 1307674368000.0
    p = p * x + 1.0 / 87178291200.0
    p = p * x - 1.0 / 6227020800.0
    p = p * x + 1.0 / 479001600.0
    p = p * x - 1.0 / 39916800.0
    p = p * x + 1.0 / 3628800.0
    p = p * x - 1.0 / 362880.0
    p = p * x + 1.0 / 40320.0
    p = p * x - 1.0 / 5040.0
    p = p * x + 1.0 / 720.0
    p = p * x - 1.0 / 120.0
    p = p * x + 1.0 / 24.0
    p = p * x - 1.0 / 6.0
    p = p * x + 0.5
    p = p * x - 1.0
    p = p * x + 1.0
    p = p * p
    p = p * p
    p = p * p
    p = p * p
    p = p * p
    return p * p


@numba.njit(cache=True, fastmath=True)
def mixture_evaluate_store(dirs, axis_t, eta, mu_t, g):
    """The mixture at ``dirs (N, 3)`` (``(N, 3)``), writing every lobe's value ``g[j, i] =
    G_i(w_j)`` (0 past ``_CUT``) for :func:`mixture_grad_stored`. Lobes are passed transposed
    (``axis_t (3, K)``, ``mu_t (3, K)``) and the inner loop over lobes is branch-free, so it
    vectorises: measured 1.6 ms against 4.2-6.2 ms for :func:`mixture_evaluate` on one thread
    (16k samples, the 32 lobes of a fit). Serial: the fit runs it on one thread anyway."""
    n = dirs.shape[0]
    k = axis_t.shape[1]
    out = np.zeros((n, 3))
    x0, x1, x2 = axis_t[0], axis_t[1], axis_t[2]
    m0, m1, m2 = mu_t[0], mu_t[1], mu_t[2]
    for j in range(n):
        wx, wy, wz = dirs[j, 0], dirs[j, 1], dirs[j, 2]
        a0 = 0.0
        a1 = 0.0
        a2 = 0.0
        gj = g[j]
        for i in range(k):
            dx = wx - x0[i]
            dy = wy - x1[i]
            dz = wz - x2[i]
            e = 0.5 * eta[i] * (dx * dx + dy * dy + dz * dz)
            gi = exp_neg(min(e, _CUT))
            gi = gi if e <= _CUT else 0.0
            gj[i] = gi
            a0 += m0[i] * gi
            a1 += m1[i] * gi
            a2 += m2[i] * gi
        out[j, 0] = a0
        out[j, 1] = a1
        out[j, 2] = a2
    return out


@numba.njit(cache=True, parallel=True)
def latlong_convolve_windowed(latlong, band_omega, out_dirs, eta):
    """``sum_texels L(w) Omega(w) exp(eta (w . xi - 1))`` over a lat-long map, windowed.

    For each output direction only the rows whose polar angle is within the lobe's window
    (``eta (1 - cos) <= 40``) are visited, and in each row only the azimuth interval that can
    reach the window; everything skipped is below ``exp(-40)`` of the peak. Exact otherwise
    (texel-centre quadrature with exact texel solid angles, ``band_omega`` of shape ``(H,)``).
    Returns ``(M, 4)``: the three channels and, last, the kernel's own texel sum
    ``sum Omega G`` (the discrete normaliser).
    """
    h = latlong.shape[0]
    w = latlong.shape[1]
    m = out_dirs.shape[0]
    out = np.zeros((m, 4))
    # half-angle of the window: 1 - cos(rad) = CUT / eta
    cosr = 1.0 - _CUT / eta
    rad = np.pi if cosr <= -1.0 else np.arccos(cosr)
    for i in numba.prange(m):
        xx, xy, xz = out_dirs[i, 0], out_dirs[i, 1], out_dirs[i, 2]
        th0 = np.arctan2(np.sqrt(xx * xx + xz * xz), xy)
        a0 = np.arctan2(xx, xz)
        r_lo = max(0, int(np.floor((th0 - rad) / np.pi * h)) - 1)
        r_hi = min(h - 1, int(np.floor((th0 + rad) / np.pi * h)) + 1)
        acc0 = 0.0
        acc1 = 0.0
        acc2 = 0.0
        acc3 = 0.0
        for r in range(r_lo, r_hi + 1):
            theta = np.pi * (r + 0.5) / h
            st = np.sin(theta)
            ct = np.cos(theta)
            # azimuth window: w.xi = st*sin(th0) cos(da) + ct cos(th0) >= cosr
            sp = st * np.sin(th0)
            base = ct * np.cos(th0)
            full = True
            half = np.pi
            if sp > 1e-12 and rad < np.pi:
                cda = (cosr - base) / sp
                if cda > 1.0:
                    continue
                if cda > -1.0:
                    half = np.arccos(cda)
                    full = False
            if full:
                c_lo = 0
                c_hi = w - 1
            else:
                # column c has azimuth a = 2 pi (0.5 - (c + 0.5)/w)
                ucen = 0.5 - a0 / (2.0 * np.pi)
                du = half / (2.0 * np.pi)
                c_lo = int(np.floor((ucen - du) * w - 0.5)) - 1
                c_hi = int(np.floor((ucen + du) * w - 0.5)) + 1
                if c_hi - c_lo + 1 >= w:
                    c_lo = 0
                    c_hi = w - 1
            om = band_omega[r]
            for cc in range(c_lo, c_hi + 1):
                col = cc % w
                a = 2.0 * np.pi * (0.5 - (col + 0.5) / w)
                dx = st * np.sin(a) - xx
                dy = ct - xy
                dz = st * np.cos(a) - xz
                e = 0.5 * eta * (dx * dx + dy * dy + dz * dz)
                if e <= _CUT:
                    gi = np.exp(-e) * om
                    acc0 += latlong[r, col, 0] * gi
                    acc1 += latlong[r, col, 1] * gi
                    acc2 += latlong[r, col, 2] * gi
                    acc3 += gi
        out[i, 0] = acc0
        out[i, 1] = acc1
        out[i, 2] = acc2
        out[i, 3] = acc3
    return out


@numba.njit(cache=True)
def _keys(t):
    # Keys 1981 cubic convolution weights (a = -0.5): third-order accurate interpolation
    # ("Cubic convolution interpolation for digital image processing", eq. (15)).
    t2 = t * t
    t3 = t2 * t
    w0 = -0.5 * t3 + t2 - 0.5 * t
    w1 = 1.5 * t3 - 2.5 * t2 + 1.0
    w2 = -1.5 * t3 + 2.0 * t2 + 0.5 * t
    w3 = 0.5 * t3 - 0.5 * t2
    return w0, w1, w2, w3


@numba.njit(cache=True, parallel=True)
def bicubic_sample(grid, rows, cols):
    """Keys cubic interpolation of ``grid (H, W, C)`` at fractional ``(rows, cols)`` (texel
    units, texel ``i`` centred at ``i``); the caller pads the grid so every tap is inside."""
    n = rows.shape[0]
    nch = grid.shape[2]
    out = np.zeros((n, nch))
    for i in numba.prange(n):
        r = rows[i]
        c = cols[i]
        r0 = int(np.floor(r))
        c0 = int(np.floor(c))
        wr = _keys(r - r0)
        wc = _keys(c - c0)
        for a in range(4):
            for b in range(4):
                wgt = wr[a] * wc[b]
                for ch in range(nch):
                    out[i, ch] += wgt * grid[r0 - 1 + a, c0 - 1 + b, ch]
    return out


@numba.njit(cache=True, fastmath=True)
def mixture_grad_stored(dirs, sens, axis_t, eta, mu_t, g):
    """:func:`mixture_grad` from the lobe values ``g`` that :func:`mixture_evaluate_store` wrote
    at the same parameters (no exponentials; lobes transposed as there; vectorised over lobes)."""
    n = dirs.shape[0]
    k = axis_t.shape[1]
    x0, x1, x2 = axis_t[0], axis_t[1], axis_t[2]
    m0, m1, m2 = mu_t[0], mu_t[1], mu_t[2]
    d_axis = np.zeros((3, k))
    d_eta = np.zeros(k)
    d_mu = np.zeros((3, k))
    da0, da1, da2 = d_axis[0], d_axis[1], d_axis[2]
    dm0, dm1, dm2 = d_mu[0], d_mu[1], d_mu[2]
    for j in range(n):
        wx, wy, wz = dirs[j, 0], dirs[j, 1], dirs[j, 2]
        s0, s1, s2 = sens[j, 0], sens[j, 1], sens[j, 2]
        gj = g[j]
        for i in range(k):
            gi = gj[i]
            dx = wx - x0[i]
            dy = wy - x1[i]
            dz = wz - x2[i]
            h = 0.5 * (dx * dx + dy * dy + dz * dz)
            dm0[i] += s0 * gi
            dm1[i] += s1 * gi
            dm2[i] += s2 * gi
            rg = (s0 * m0[i] + s1 * m1[i] + s2 * m2[i]) * gi
            d_eta[i] -= rg * h
            t = rg * eta[i]
            da0[i] += t * wx
            da1[i] += t * wy
            da2[i] += t * wz
    return d_axis.T.copy(), d_eta, d_mu.T.copy()


@numba.njit(cache=True, parallel=True)
def mixture_grad(dirs, sens, axis, eta, mu, nchunks):
    """Gradient of ``sum_j sum_c sens_jc f_c(w_j)`` with respect to the lobe parameters.

    ``sens (N, 3)`` is the derivative of a loss with respect to the mixture's value at each
    sample (``2 Omega r`` for a weighted squared error). Returns ``d_axis (K, 3)`` (free
    3-vector), ``d_eta (K,)``, ``d_mu (K, 3)``.
    """
    n = dirs.shape[0]
    k = axis.shape[0]
    part_axis = np.zeros((nchunks, k, 3))
    part_eta = np.zeros((nchunks, k))
    part_mu = np.zeros((nchunks, k, 3))
    step = (n + nchunks - 1) // nchunks
    for c in numba.prange(nchunks):
        for j in range(c * step, min(n, (c + 1) * step)):
            wx, wy, wz = dirs[j, 0], dirs[j, 1], dirs[j, 2]
            s0, s1, s2 = sens[j, 0], sens[j, 1], sens[j, 2]
            for i in range(k):
                dx = wx - axis[i, 0]
                dy = wy - axis[i, 1]
                dz = wz - axis[i, 2]
                h = 0.5 * (dx * dx + dy * dy + dz * dz)
                e = eta[i] * h
                if e > _CUT:
                    continue
                gi = np.exp(-e)
                part_mu[c, i, 0] += s0 * gi
                part_mu[c, i, 1] += s1 * gi
                part_mu[c, i, 2] += s2 * gi
                rg = (s0 * mu[i, 0] + s1 * mu[i, 1] + s2 * mu[i, 2]) * gi
                part_eta[c, i] -= rg * h
                t = rg * eta[i]
                part_axis[c, i, 0] += t * wx
                part_axis[c, i, 1] += t * wy
                part_axis[c, i, 2] += t * wz
    d_axis = np.zeros((k, 3))
    d_eta = np.zeros(k)
    d_mu = np.zeros((k, 3))
    for c in range(nchunks):
        d_axis += part_axis[c]
        d_eta += part_eta[c]
        d_mu += part_mu[c]
    return d_axis, d_eta, d_mu
