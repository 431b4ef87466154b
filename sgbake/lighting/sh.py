"""Spherical harmonics on lat-long maps: projection by FFT + Legendre rows, zonal convolution.

Orthonormal complex harmonics ``Y_lm(theta, a) = P_lm(cos theta) e^{i m a}`` with the normalised
associated Legendre functions ``P_lm`` (no Condon-Shortley phase), ``theta`` the angle from +Y and
``a = 2 pi (0.5 - u)`` the lat-long azimuth (so ``w = (sin theta sin a, cos theta,
sin theta cos a)``, :mod:`sgbake.sphere`). Recurrences (Holmes & Featherstone 2002, "A unified
approach to the Clenshaw summation and the recursive computation of very high degree and order
normalised associated Legendre functions", eq. (11)-(13)):

    P_00 = 1 / sqrt(4 pi),  P_mm = sqrt((2m + 1) / (2m)) sin(theta) P_(m-1)(m-1),
    P_(m+1)m = sqrt(2m + 3) cos(theta) P_mm,
    P_lm = a_lm (cos(theta) P_(l-1)m - b_lm P_(l-2)m),
    a_lm = sqrt((4 l^2 - 1) / (l^2 - m^2)),  b_lm = sqrt(((l - 1)^2 - m^2) / (4 (l - 1)^2 - 1)).

They are stable in float64 to degrees in the thousands; near the poles ``sin^m`` underflows to 0
for large m, where the true values are below 1e-300 anyway.

The projection of a map sampled at texel centres, ``a_lm = sum_j L_j Omega_j conj(Y_lm(w_j))``,
is a sum over rows of ``Omega_r P_lm(cos theta_r)`` times the row's DFT: it is the same discrete
sum as a brute-force integral over the texels, so a zonal convolution through these coefficients
equals the brute-force texel sum with the kernel truncated at degree L (addition theorem), and
nothing else (:func:`zonal_convolve_latlong`).
"""

from __future__ import annotations

import numba
import numpy as np
import scipy.fft

from sgbake import sphere


def _recurrence_tables(lmax: int):
    """``a_lm``, ``b_lm`` of the module's recurrence as ``[m, l]`` tables, and
    ``log P_mm / sin^m`` as ``[m]`` (so ``P_mm = exp(logc_m + m log sin theta)``, which underflows
    to 0 gracefully instead of going subnormal step by step)."""
    l = np.arange(lmax + 1, dtype=np.float64)[None, :]
    m = np.arange(lmax + 1, dtype=np.float64)[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        a = np.sqrt((4.0 * l * l - 1.0) / (l * l - m * m))
        b = np.sqrt(((l - 1.0) ** 2 - m * m) / (4.0 * (l - 1.0) ** 2 - 1.0))
    a = np.where(l >= m + 2, a, 0.0)
    b = np.where(l >= m + 2, b, 0.0)
    mm = np.arange(1, lmax + 1, dtype=np.float64)
    logc = np.concatenate([[0.0], np.cumsum(0.5 * np.log((2.0 * mm + 1.0) / (2.0 * mm)))])
    logc += -0.5 * np.log(4.0 * np.pi)
    return np.ascontiguousarray(a), np.ascontiguousarray(b), logc


@numba.njit(cache=True, parallel=True)
def _project_columns(theta, weight, cre, cim, lmax, a, b, logc):
    """``A[m, l, c] = sum_r weight_r P_lm(theta_r) C[r, m, c]`` (real and imaginary parts, 4
    channels), for rows symmetric about the equator.

    ``P_lm(pi - theta) = (-1)^(l+m) P_lm(theta)``, so each northern row and its mirror are
    summed together: even ``l + m`` takes their sum, odd their difference (half the
    recurrences). Parallel over m, pairing m with lmax - m so both threads get equal work.
    """
    nrow = theta.shape[0]
    half_rows = (nrow + 1) // 2
    are = np.zeros((lmax + 1, lmax + 1, 4))
    aim = np.zeros((lmax + 1, lmax + 1, 4))
    npair = (lmax + 2) // 2
    for i in numba.prange(npair):
        sr = np.zeros(4)
        si = np.zeros(4)
        dr = np.zeros(4)
        di = np.zeros(4)
        for side in range(2):
            ii = np.int64(i)
            m = ii if side == 0 else np.int64(lmax) - ii
            if side == 1 and m == ii:
                continue
            for r in range(half_rows):
                rm = nrow - 1 - r
                for c in range(4):
                    if rm == r:
                        sr[c] = weight[r] * cre[r, m, c]
                        si[c] = weight[r] * cim[r, m, c]
                        dr[c] = sr[c]
                        di[c] = si[c]
                    else:
                        sr[c] = weight[r] * cre[r, m, c] + weight[rm] * cre[rm, m, c]
                        si[c] = weight[r] * cim[r, m, c] + weight[rm] * cim[rm, m, c]
                        dr[c] = weight[r] * cre[r, m, c] - weight[rm] * cre[rm, m, c]
                        di[c] = weight[r] * cim[r, m, c] - weight[rm] * cim[rm, m, c]
                ct = np.cos(theta[r])
                st = np.sin(theta[r])
                pmm = np.exp(logc[m] + m * np.log(st)) if m > 0 else np.exp(logc[0])
                p2 = 0.0
                p1 = pmm
                for c in range(4):
                    are[m, m, c] += pmm * sr[c]
                    aim[m, m, c] += pmm * si[c]
                if m + 1 <= lmax:
                    p0 = np.sqrt(2.0 * m + 3.0) * ct * pmm
                    for c in range(4):
                        are[m, m + 1, c] += p0 * dr[c]
                        aim[m, m + 1, c] += p0 * di[c]
                    p2 = p1
                    p1 = p0
                for l in range(m + 2, lmax + 1):
                    p0 = a[m, l] * (ct * p1 - b[m, l] * p2)
                    p2 = p1
                    p1 = p0
                    if (l - m) % 2 == 0:
                        for c in range(4):
                            are[m, l, c] += p0 * sr[c]
                            aim[m, l, c] += p0 * si[c]
                    else:
                        for c in range(4):
                            are[m, l, c] += p0 * dr[c]
                            aim[m, l, c] += p0 * di[c]
    return are, aim


@numba.njit(cache=True, parallel=True)
def _synthesise_columns(theta, are, aim, kernel, lmax, a, b, logc):
    """``F[r, m, c] = sum_l kernel_l A[m, l, c] P_lm(theta_r)`` for rows symmetric about the
    equator (even and odd ``l + m`` summed apart, then combined for a row and its mirror)."""
    nrow = theta.shape[0]
    half_rows = (nrow + 1) // 2
    fre = np.zeros((nrow, lmax + 1, 4))
    fim = np.zeros((nrow, lmax + 1, 4))
    npair = (lmax + 2) // 2
    for i in numba.prange(npair):
        kr = np.zeros((lmax + 1, 4))
        ki = np.zeros((lmax + 1, 4))
        er = np.zeros(4)
        ei = np.zeros(4)
        orr = np.zeros(4)
        oi = np.zeros(4)
        for side in range(2):
            ii = np.int64(i)
            m = ii if side == 0 else np.int64(lmax) - ii
            if side == 1 and m == ii:
                continue
            for l in range(m, lmax + 1):
                for c in range(4):
                    kr[l, c] = kernel[l] * are[m, l, c]
                    ki[l, c] = kernel[l] * aim[m, l, c]
            for r in range(half_rows):
                ct = np.cos(theta[r])
                st = np.sin(theta[r])
                pmm = np.exp(logc[m] + m * np.log(st)) if m > 0 else np.exp(logc[0])
                for c in range(4):
                    er[c] = pmm * kr[m, c]
                    ei[c] = pmm * ki[m, c]
                    orr[c] = 0.0
                    oi[c] = 0.0
                p2 = 0.0
                p1 = pmm
                if m + 1 <= lmax:
                    p0 = np.sqrt(2.0 * m + 3.0) * ct * pmm
                    for c in range(4):
                        orr[c] += p0 * kr[m + 1, c]
                        oi[c] += p0 * ki[m + 1, c]
                    p2 = p1
                    p1 = p0
                for l in range(m + 2, lmax + 1):
                    p0 = a[m, l] * (ct * p1 - b[m, l] * p2)
                    p2 = p1
                    p1 = p0
                    if (l - m) % 2 == 0:
                        for c in range(4):
                            er[c] += p0 * kr[l, c]
                            ei[c] += p0 * ki[l, c]
                    else:
                        for c in range(4):
                            orr[c] += p0 * kr[l, c]
                            oi[c] += p0 * ki[l, c]
                rm = nrow - 1 - r
                for c in range(4):
                    fre[r, m, c] = er[c] + orr[c]
                    fim[r, m, c] = ei[c] + oi[c]
                    if rm != r:
                        fre[rm, m, c] = er[c] - orr[c]
                        fim[rm, m, c] = ei[c] - oi[c]
    return fre, fim


def _row_theta(height: int):
    return np.pi * (np.arange(height) + 0.5) / height


#: Source texels per block of :func:`project_latlong` (row pairs about the equator): bounds its
#: working memory to about 0.6 GB of complex spectra however large the map (a 16384 x 8192 map
#: in float64 with its spectrum would need 6 GB at once).
PROJECT_BLOCK_TEXELS = 1 << 22


def _project_rows(img, rows, weight, lmax, ones):
    """The part of :func:`project_latlong`'s sums from ``rows`` (symmetric about the equator)."""
    w = img.shape[1]
    block = np.asarray(img[rows], np.float64)
    nch = block.shape[2] + (1 if ones else 0)
    pad = [block] + ([np.ones(block.shape[:2] + (1,))] if ones else [])
    pad.append(np.zeros(block.shape[:2] + (4 - nch,)))
    block = np.concatenate(pad, axis=2)
    m = np.arange(lmax + 1)
    # sum_c L e^{-i m a_c}, a_c = pi - 2 pi (c + 0.5)/W  ->  (-1)^m e^{i pi m / W} sum_c L e^{2 pi i m c / W}
    if lmax <= w // 2:
        # real rows: sum_c L e^{+2 pi i k c/W} = conj(rfft)[k], half the work of a complex FFT
        spec = np.conj(np.fft.rfft(block, axis=1))
        cm = spec[:, m, :] * (((-1.0) ** m) * np.exp(1j * np.pi * m / w))[None, :, None]
    else:
        spec = np.fft.ifft(block, axis=1) * w                # [r, k, c] = sum_c L e^{+2 pi i k c/W}
        cm = spec[:, m % w, :] * (((-1.0) ** m) * np.exp(1j * np.pi * m / w))[None, :, None]
    a, b, logc = _recurrence_tables(int(lmax))
    theta = _row_theta(img.shape[0])[rows]
    are, aim = _project_columns(theta, weight[rows], np.ascontiguousarray(cm.real),
                                np.ascontiguousarray(cm.imag), int(lmax), a, b, logc)
    return are + 1j * aim, nch


def project_latlong(latlong, lmax: int, *, ones: bool = False):
    """SH coefficients ``a[m, l, c]`` (m >= 0; m < 0 follow by conjugate symmetry) of a map.

    ``a_lm = sum_texels L Omega conj(Y_lm)`` with exact texel solid angles. Cost
    ``H (W log W + lmax^2)``. ``ones`` appends a channel of ones (the discrete normaliser of
    :mod:`sgbake.lighting.prefilter`) without copying the map. Large maps are summed in blocks
    of row pairs (:data:`PROJECT_BLOCK_TEXELS`), read from ``latlong`` in its own dtype.
    """
    h, w, nch = latlong.shape
    if nch + (1 if ones else 0) > 4:
        raise ValueError("at most 4 channels")
    weight = sphere.latlong_solid_angles(w, h)[:, 0]
    half = h // 2
    step = max(1, PROJECT_BLOCK_TEXELS // (2 * w))
    if h % 2 or step >= half:
        out, n = _project_rows(latlong, np.arange(h), weight, lmax, ones)
        return out[..., :n]
    out = 0.0
    for lo in range(0, half, step):
        hi = min(half, lo + step)
        rows = np.concatenate([np.arange(lo, hi), np.arange(h - hi, h - lo)])
        part, n = _project_rows(latlong, rows, weight, lmax, ones)
        out = out + part
    return out[..., :n]


def synthesise_latlong(coeff, kernel, width: int, height: int | None = None):
    """``f(theta, a) = sum_lm kernel_l a_lm Y_lm`` on the texel centres of a lat-long grid.

    ``coeff`` is ``[m, l, c]`` as :func:`project_latlong` returns it.

    Returns ``(height, width, C)`` float64 (the field is real: m < 0 is the conjugate of m > 0).
    """
    height = width // 2 if height is None else int(height)
    lmax = coeff.shape[0] - 1
    a, b, logc = _recurrence_tables(lmax)
    coeff = np.asarray(coeff)
    nch = coeff.shape[2]
    if nch < 4:
        coeff = np.concatenate([coeff, np.zeros(coeff.shape[:2] + (4 - nch,), coeff.dtype)], axis=2)
    fre, fim = _synthesise_columns(_row_theta(height), np.ascontiguousarray(coeff.real),
                                   np.ascontiguousarray(coeff.imag),
                                   np.ascontiguousarray(kernel, np.float64), lmax, a, b, logc)
    m = np.arange(lmax + 1)
    # sum_m F_m e^{i m a_c}, a_c = pi - 2 pi (c + 0.5)/W -> (-1)^m e^{-i pi m/W} e^{-2 pi i m c/W}
    phase = ((-1.0) ** m) * np.exp(-1j * np.pi * m / width)
    if lmax < width // 2:
        # 2 Re sum_m g_m e^{-2 pi i m c/W} - Re g_0 is W irfft(conj g): half the work of a
        # complex FFT and no folding (no two orders share a frequency). conj(g) = conj(F) conj(phase)
        # is written into the spectrum's real and imaginary parts without complex temporaries.
        spec = np.zeros((height, width // 2 + 1, nch), np.complex128)
        cr = phase.real[None, :, None]
        ci = -phase.imag[None, :, None]
        fr, fi = fre[..., :nch], fim[..., :nch]
        spec.real[:, :lmax + 1] = fr * cr + fi * ci
        spec.imag[:, :lmax + 1] = fr * ci - fi * cr
        return scipy.fft.irfft(spec, n=width, axis=1, norm="forward", overwrite_x=True,
                               workers=numba.get_num_threads())
    f = (fre + 1j * fim)[..., :nch]                                         # (H, M, C)
    g = f * phase[None, :, None]
    folded = np.zeros((height, width, f.shape[2]), np.complex128)
    np.add.at(folded, (slice(None), m % width), g)
    series = np.fft.fft(folded, axis=1)
    return 2.0 * series.real - f[:, None, 0, :].real


def sg_zonal_kernel(sharpness: float, lmax: int):
    """``k_l = i_l(eta) / i_0(eta)``: the degree-l Funk-Hecke factor of the normalised SG.

    ``2 pi int_{-1}^{1} e^{eta (t - 1)} P_l(t) dt = 4 pi e^{-eta} i_l(eta)`` (modified spherical
    Bessel function of the first kind; Abramowitz & Stegun 10.2.2 with the Legendre integral of
    the plane wave), divided by the lobe's integral (l = 0). Computed with scipy's exponentially
    scaled ``ive`` (``i_l(z) = sqrt(pi / 2z) I_{l+1/2}(z)``), finite for eta up to 1e7.
    """
    from scipy.special import ive

    eta = float(sharpness)
    l = np.arange(lmax + 1, dtype=np.float64)
    if eta < 1e-8:
        out = np.zeros(lmax + 1)
        out[0] = 1.0
        return out
    return ive(l + 0.5, eta) / ive(0.5, eta)


def sg_band_limit(sharpness: float, tolerance: float = 1e-6) -> int:
    """Smallest L with ``k_l < tolerance`` for all l > L (the SG kernel truncated at L).

    ``k_l ≈ exp(-l (l + 1) / (2 eta))`` for large eta, so ``L ≈ sqrt(2 eta ln(1/tol))``; the exact
    ratio is checked and L grown until it holds.
    """
    eta = float(sharpness)
    guess = int(np.ceil(np.sqrt(2.0 * eta * np.log(1.0 / tolerance)))) + 4
    guess = max(guess, 4)
    k = sg_zonal_kernel(eta, guess + 64)
    above = np.nonzero(k >= tolerance)[0]
    return int(above[-1] + 1) if above.size else 1


def real_sh_basis(directions, lmax: int):
    """Real orthonormal SH ``(N, (lmax+1)^2)`` in (l, m = -l..l) order, from the module's P_lm.

    ``Y_l0 = P_l0``, ``Y_lm = sqrt(2) P_lm cos(m a)``, ``Y_l(-m) = sqrt(2) P_lm sin(m a)``.
    """
    d = np.asarray(directions, np.float64).reshape(-1, 3)
    ct = np.clip(d[:, 1], -1.0, 1.0)
    st = np.hypot(d[:, 0], d[:, 2])
    a = np.arctan2(d[:, 0], d[:, 2])
    out = np.empty((d.shape[0], (lmax + 1) ** 2))
    # vectorised over directions: the recurrence column by column
    P = np.zeros((lmax + 1, lmax + 1, d.shape[0]))
    pmm = np.full(d.shape[0], 1.0 / np.sqrt(4.0 * np.pi))
    for m in range(lmax + 1):
        if m > 0:
            pmm = pmm * np.sqrt((2.0 * m + 1.0) / (2.0 * m)) * st
        P[m, m] = pmm
        if m + 1 <= lmax:
            P[m + 1, m] = np.sqrt(2.0 * m + 3.0) * ct * pmm
        for l in range(m + 2, lmax + 1):
            aa = np.sqrt((4.0 * l * l - 1.0) / (l * l - m * m))
            bb = np.sqrt(((l - 1.0) ** 2 - m * m) / (4.0 * (l - 1.0) ** 2 - 1.0))
            P[l, m] = aa * (ct * P[l - 1, m] - bb * P[l - 2, m])
    for l in range(lmax + 1):
        base = l * l + l
        out[:, base] = P[l, 0]
        for m in range(1, l + 1):
            out[:, base + m] = np.sqrt(2.0) * P[l, m] * np.cos(m * a)
            out[:, base - m] = np.sqrt(2.0) * P[l, m] * np.sin(m * a)
    return out
