"""Compiled inner loops of the lighting stage (numba, float64), parallel over samples.

The fit's serial kernels release the GIL (``nogil``): the lobe-count rungs fit on threads of
one process (:func:`sgbake.lighting.select.select_lobes`).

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


@numba.njit(cache=True, fastmath=True, nogil=True)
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


@numba.njit(cache=True, fastmath=True, nogil=True)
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


@numba.njit(cache=True, inline="always")
def _wrap(c, w):
    return c + w if c < 0 else (c - w if c >= w else c)


@numba.njit(cache=True, inline="always")
def _keys_row(grid, rr, shift, c0, wc0, wc1, wc2, wc3):
    """One grid row's part of :func:`_keys_sample`: the four taps from column ``c0 - 1`` on,
    ``shift`` columns around (half a turn past a pole), weighted; 4 channels."""
    w = grid.shape[1]
    ca = _wrap(c0 - 1 + shift, w)
    cb = _wrap(c0 + shift, w)
    cc = _wrap(c0 + 1 + shift, w)
    cd = _wrap(c0 + 2 + shift, w)
    g = grid[rr]
    return (wc0 * g[ca, 0] + wc1 * g[cb, 0] + wc2 * g[cc, 0] + wc3 * g[cd, 0],
            wc0 * g[ca, 1] + wc1 * g[cb, 1] + wc2 * g[cc, 1] + wc3 * g[cd, 1],
            wc0 * g[ca, 2] + wc1 * g[cb, 2] + wc2 * g[cc, 2] + wc3 * g[cd, 2],
            wc0 * g[ca, 3] + wc1 * g[cb, 3] + wc2 * g[cc, 3] + wc3 * g[cd, 3])


@numba.njit(cache=True, inline="always")
def _keys_sample(grid, v, u):
    """Keys cubic interpolation (:func:`_keys`) of the 4-channel lat-long ``grid`` at lat-long
    ``(u, v)`` (texel ``i`` centred at ``(i + 0.5) / n``). The grid is continued across the poles
    (row ``-1 - i`` is row ``i`` half a turn around; the width is even) and periodically in
    azimuth, so the interpolation sees a continuous field, seams included. Returns 4 channels."""
    h = grid.shape[0]
    w = grid.shape[1]
    r = v * h - 0.5
    c = u * w - 0.5
    r0 = int(np.floor(r))
    c0 = int(np.floor(c))
    wr0, wr1, wr2, wr3 = _keys(r - r0)
    wc0, wc1, wc2, wc3 = _keys(c - c0)
    a0 = 0.0
    a1 = 0.0
    a2 = 0.0
    a3 = 0.0
    for a in range(4):
        rr = r0 - 1 + a
        shift = 0
        if rr < 0:
            rr = -1 - rr
            shift = w // 2
        elif rr >= h:
            rr = 2 * h - 1 - rr
            shift = w // 2
        wa = wr0 if a == 0 else (wr1 if a == 1 else (wr2 if a == 2 else wr3))
        s0, s1, s2, s3 = _keys_row(grid, rr, shift, c0, wc0, wc1, wc2, wc3)
        a0 += wa * s0
        a1 += wa * s1
        a2 += wa * s2
        a3 += wa * s3
    return a0, a1, a2, a3


@numba.njit(cache=True, parallel=True)
def cube_level_compensated(grid, neg_lap, size, to_map, omega, table):
    """One SH-path chain level from its lat-long syntheses, in one pass over the cube texels.

    For every texel centre of the ``size``-texel faces (direction as
    :func:`sgbake.sphere.cube_directions`, face table ``table`` = ``sphere._CUBE_TABLE``), turned
    into the map's frame by ``w_map = w @ to_map``: the numerator and normaliser ``grid`` (4
    channels) and their negated Laplacians ``neg_lap`` (4 channels, any lat-long size) by Keys
    cubic interpolation across the poles and the seam, and the bilinear-read compensation
    ``N + (Omega / 12) (-lap N + P lap D)`` with ``P = N / D`` and ``Omega`` the texel's solid
    angle (``omega (S, S)``; :func:`sgbake.lighting.prefilter._sh_level`). Returns
    ``(6, S, S, 4)``: compensated numerator, normaliser.
    """
    out = np.zeros((6, size, size, 4))
    inv2pi = 1.0 / (2.0 * np.pi)
    for idx in numba.prange(6 * size):
        f = idx // size
        j = idx % size
        # the remaining axis (table[f, 4]) is the t axis
        ma, ms, sa, ss, ts = table[f, 0], table[f, 1], table[f, 2], table[f, 3], table[f, 5]
        tc = 2.0 * (j + 0.5) / size - 1.0
        for i in range(size):
            sc = 2.0 * (i + 0.5) / size - 1.0
            # the face table's axes: major ma (sign ms), s along sa (ss), t along ta (ts)
            d0 = ms if ma == 0 else (ss * sc if sa == 0 else ts * tc)
            d1 = ms if ma == 1 else (ss * sc if sa == 1 else ts * tc)
            d2 = ms if ma == 2 else (ss * sc if sa == 2 else ts * tc)
            n = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            x = (d0 * to_map[0, 0] + d1 * to_map[1, 0] + d2 * to_map[2, 0]) / n
            y = (d0 * to_map[0, 1] + d1 * to_map[1, 1] + d2 * to_map[2, 1]) / n
            z = (d0 * to_map[0, 2] + d1 * to_map[1, 2] + d2 * to_map[2, 2]) / n
            u = 0.5 - np.arctan2(x, z) * inv2pi
            u = u - np.floor(u)
            v = np.arctan2(np.sqrt(x * x + z * z), y) / np.pi
            p0, p1, p2, p3 = _keys_sample(grid, v, u)
            q0, q1, q2, q3 = _keys_sample(neg_lap, v, u)
            scale = omega[j, i] / 12.0
            inv = 1.0 / p3 if p3 > 0.0 else 1.0
            out[f, j, i, 0] = p0 + scale * (q0 - p0 * inv * q3)
            out[f, j, i, 1] = p1 + scale * (q1 - p1 * inv * q3)
            out[f, j, i, 2] = p2 + scale * (q2 - p2 * inv * q3)
            out[f, j, i, 3] = p3
    return out


@numba.njit(cache=True, fastmath=True, nogil=True)
def residual_cells(f, radiance, omega, cell, ncell):
    """The fit's residual in one pass: ``r = f - L`` ``(N, 3)``, ``sum_j Omega_j |r_j|^2`` and the
    solid-angle-weighted residual summed into ``ncell`` cells, ``rc[c] = sum_{cell_j = c} Omega_j r_j``
    (the blur terms' input, :func:`sgbake.lighting.fit.optimise`)."""
    n = f.shape[0]
    r = np.empty((n, 3))
    rc = np.zeros((ncell, 3))
    total = 0.0
    for j in range(n):
        o = omega[j]
        c = cell[j]
        for ch in range(3):
            d = f[j, ch] - radiance[j, ch]
            r[j, ch] = d
            total += o * d * d
            rc[c, ch] += o * d
    return r, total, rc


@numba.njit(cache=True, fastmath=True, nogil=True)
def residual_sensitivity(r, omega, cell, back, scale):
    """``Omega_j (scale r_j + back[cell_j])``: the loss's derivative with respect to the mixture's
    value at each sample, from the radiance term (``scale = 2 / |L|^2``) and the blur terms pulled
    back to the cells (``back (ncell, 3)``)."""
    n = r.shape[0]
    out = np.empty((n, 3))
    for j in range(n):
        o = omega[j]
        c = cell[j]
        for ch in range(3):
            out[j, ch] = o * (scale * r[j, ch] + back[c, ch])
    return out


@numba.njit(cache=True, fastmath=True, nogil=True)
def fit_objective(x, dirs, radiance, omega, cell, dense, dense_coef, indptr, indices, data, sparse_coef,
                  norm_e, g, grad):
    """The lobe fit's loss and its gradient in one call (:func:`sgbake.lighting.fit.optimise`).

    ``x`` packs 7 numbers per lobe (a free 3-vector ``v``, ``log eta``, ``log mu``); the loss is
    ``|r|^2 / norm_e + sum_i coef_i |(B rc)_i|^2`` with ``r = f - L`` over the samples, ``rc`` the
    solid-angle-weighted residual summed into cells (:func:`residual_cells`) and the blur rows
    ``B_i`` stacked, dense (``dense (R, ncell)``, ``dense_coef (R,)``) and sparse (CSR
    ``indptr, indices, data``, ``sparse_coef``), each row's coefficient its term's weight over
    its norm. Writes the gradient with respect to ``x`` into ``grad`` when it is not empty and
    the lobes' values into ``g (N, K)``. Returns ``(loss, radiance term)``.
    """
    k = x.shape[0] // 7
    axis_t = np.empty((3, k))
    mu_t = np.empty((3, k))
    eta = np.empty(k)
    vn = np.empty(k)
    for i in range(k):
        n = np.sqrt(x[7 * i] ** 2 + x[7 * i + 1] ** 2 + x[7 * i + 2] ** 2)
        n = max(n, 1e-9)  # |v| -> 0 would leave the axis undefined (as fit._unpack)
        vn[i] = n
        for c in range(3):
            axis_t[c, i] = x[7 * i + c] / n
            mu_t[c, i] = np.exp(x[7 * i + 4 + c])
        eta[i] = np.exp(x[7 * i + 3])
    f = mixture_evaluate_store(dirs, axis_t, eta, mu_t, g)
    ncell = dense.shape[1]
    r, rad, rc = residual_cells(f, radiance, omega, cell, ncell)
    rad = rad / norm_e
    loss = rad
    back = np.zeros((ncell, 3))
    rct = np.ascontiguousarray(rc.T)
    backt = np.zeros((3, ncell))
    for i in range(dense.shape[0]):
        row = dense[i]
        b0 = 0.0
        b1 = 0.0
        b2 = 0.0
        for c in range(ncell):
            b0 += row[c] * rct[0, c]
            b1 += row[c] * rct[1, c]
            b2 += row[c] * rct[2, c]
        loss += dense_coef[i] * (b0 * b0 + b1 * b1 + b2 * b2)
        s0 = 2.0 * dense_coef[i] * b0
        s1 = 2.0 * dense_coef[i] * b1
        s2 = 2.0 * dense_coef[i] * b2
        for c in range(ncell):
            backt[0, c] += s0 * row[c]
            backt[1, c] += s1 * row[c]
            backt[2, c] += s2 * row[c]
    for c in range(ncell):
        for ch in range(3):
            back[c, ch] = backt[ch, c]
    for i in range(indptr.shape[0] - 1):
        b0 = 0.0
        b1 = 0.0
        b2 = 0.0
        for p in range(indptr[i], indptr[i + 1]):
            c = indices[p]
            b0 += data[p] * rc[c, 0]
            b1 += data[p] * rc[c, 1]
            b2 += data[p] * rc[c, 2]
        loss += sparse_coef[i] * (b0 * b0 + b1 * b1 + b2 * b2)
        for p in range(indptr[i], indptr[i + 1]):
            c = indices[p]
            v = 2.0 * sparse_coef[i] * data[p]
            back[c, 0] += v * b0
            back[c, 1] += v * b1
            back[c, 2] += v * b2
    if grad.shape[0] > 0:
        sens = residual_sensitivity(r, omega, cell, back, 2.0 / norm_e)
        d_axis, d_eta, d_mu = mixture_grad_stored(dirs, sens, axis_t, eta, mu_t, g)
        for i in range(k):
            # xi = v / |v|: d xi / d v = (I - xi xi^T) / |v|
            radial = d_axis[i, 0] * axis_t[0, i] + d_axis[i, 1] * axis_t[1, i] + d_axis[i, 2] * axis_t[2, i]
            for c in range(3):
                grad[7 * i + c] = (d_axis[i, c] - radial * axis_t[c, i]) / vn[i]
                grad[7 * i + 4 + c] = d_mu[i, c] * mu_t[c, i]
            grad[7 * i + 3] = d_eta[i] * eta[i]
    return loss, rad
