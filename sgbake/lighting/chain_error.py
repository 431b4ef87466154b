"""Error of a prefiltered chain against quadrature of the *source* lat-long map.

The chain's level m is read as the runtime reads it (seamless bilinear filtering inside the level,
:meth:`sgbake.lighting.chain.PrefilteredEnvironment.sample_level`) at directions ``xi`` anywhere on
the sphere, not only at the level's own texel centres, and compared with

``P(xi, eta_m) = sum_j L_j Omega_j G(w_j; xi, eta_m) / sum_j Omega_j G(w_j; xi, eta_m)``

summed over every texel ``j`` of the source map with its exact solid angle ``Omega_j``
(:func:`sgbake.sphere.latlong_solid_angles`; the windowed numba sum of
:func:`sgbake.lighting.prefilter.brute_force_prefiltered`, exact to ``exp(-40)`` of the lobe's
peak). So the figure holds everything between the source and the pixel: resampling of the source
into the chain, the SH truncation, the level's texel spacing and the bilinear reconstruction.

Directions come in two sets, scored separately:

* ``sphere``: equal-area rings (``z_i = 1 - (2 i + 1) / n``), evenly spaced directions on each with
  a random azimuth shift per ring, so every direction stands for the same solid angle and the
  relative RMSE over them estimates the solid-angle-weighted L2 error over the sphere;
* ``peak``: rings through caps of angular radius ``2 / sqrt(eta_m)`` (two lobe widths) about the
  :data:`PEAK_TEXELS` brightest source texels (largest ``luminance x Omega``: where a sun's
  reflection is), the directions inside each cap.

Figures per level: relative RMSE ``sqrt(sum |c - r|^2 / sum |r|^2)`` over RGB, the mean bias
``sum (c - r) / sum r``, the median and the largest magnitude of the per-direction relative
luminance difference.

How the quadrature is fast without approximation: on a ring of directions at one polar angle, the
texel sum over one source row is a circular correlation of the row with the SG's values along it,
so every direction of a ring costs one FFT per source row inside the lobe's window
(:func:`ring_quadrature`); it equals the direct texel sum to float64 rounding (the tests compare it
with the windowed direct sum). Cost: ``rings x rows in the window x W log W``, 10 to 20 s for
all eight levels of a 1024 x 512 map on two busy cores; it grows with the map (about 8 x per doubling of
the width for the broad levels, whose window is every row).
"""

from __future__ import annotations

import numpy as np

from sgbake import sphere

#: Brightest source texels the ``peak`` set is drawn around.
PEAK_TEXELS = 8


def _luminance(rgb):
    return rgb @ np.array([0.2126, 0.7152, 0.0722])


def _figures(got, ref) -> dict:
    got = np.asarray(got, np.float64)
    ref = np.asarray(ref, np.float64)
    d = got - ref
    den = max(float(np.sum(ref * ref)), 1e-300)
    lum_ref = _luminance(ref)
    ok = lum_ref > 1e-12 * max(float(lum_ref.max(initial=0.0)), 1e-300)
    rel = (_luminance(got)[ok] - lum_ref[ok]) / lum_ref[ok]
    return {"rmse": float(np.sqrt(np.sum(d * d) / den)),
            "bias": float(np.sum(d) / max(float(np.sum(ref)), 1e-300)),
            "median_bias": float(np.median(rel)) if rel.size else 0.0,
            "max_rel": float(np.max(np.abs(rel))) if rel.size else 0.0}


def brightest_directions(latlong, count: int = PEAK_TEXELS):
    """Directions of the ``count`` texels with the largest ``luminance x solid angle``: ``(count, 3)``."""
    img = np.asarray(latlong)
    h, w = img.shape[:2]
    omega = sphere.latlong_solid_angles(w, h)[:, 0]
    power = _luminance(img.reshape(-1, 3).astype(np.float64)).reshape(h, w) * omega[:, None]
    count = min(int(count), h * w)
    flat = np.argpartition(power.ravel(), -count)[-count:]
    rows, cols = np.unravel_index(flat, (h, w))
    return sphere.latlong_to_direction((cols + 0.5) / w, (rows + 0.5) / h).reshape(-1, 3)


def _row_spectra(img):
    """``rfft`` of every source row and channel, with the exact row solid angles: ``(H, W/2+1, 3)``."""
    h, w = img.shape[:2]
    omega = sphere.latlong_solid_angles(w, h)[:, 0]
    return np.fft.rfft(img * omega[:, None, None], axis=1)


def ring_quadrature(spectra, width, cos_theta, shift, eta, block: int = 256):
    """Source quadrature ``P`` at every column of a ring of directions: ``(W, 3)`` float64.

    The ring has polar angle ``arccos(cos_theta)`` and azimuths ``a_j + shift`` (``a_j`` the source
    column centres). The texel sum over a source row is a circular correlation of the row with the
    SG's values along it, so it is evaluated exactly (to float64 rounding, about 1e-16 of the ring's
    largest term) by FFT: ``sum_c L[r, c] g_r(a_c - a_j - shift)``. Only rows inside the lobe's
    window (``eta (1 - cos(theta_r - theta)) <= 40``, the rest below ``exp(-40)``) are visited.
    """
    h = spectra.shape[0]
    w = int(width)
    ct0 = float(np.clip(cos_theta, -1.0, 1.0))
    st0 = np.sqrt(max(1.0 - ct0 * ct0, 0.0))
    theta0 = np.arccos(ct0)
    theta = np.pi * (np.arange(h) + 0.5) / h
    rows = np.nonzero(eta * (1.0 - np.cos(theta - theta0)) <= 40.0 + 1e-9)[0]
    omega = sphere.latlong_solid_angles(w, h)[:, 0]
    delta = -2.0 * np.pi * np.arange(w) / w - float(shift)   # a_c - a_j - shift for c - j = n
    acc = np.zeros((w // 2 + 1, 3), np.complex128)
    norm = 0.0
    for lo in range(0, rows.size, block):
        r = rows[lo:lo + block]
        st, ct = np.sin(theta[r])[:, None], np.cos(theta[r])[:, None]
        # exp(eta (w.xi - 1)) written as exp(-0.5 eta |w - xi|^2) (no cancellation near the axis)
        chord2 = 2.0 * (1.0 - ct * ct0) - 2.0 * st * st0 * np.cos(delta)[None, :]
        g = np.exp(-0.5 * eta * np.maximum(chord2, 0.0))                      # (rows, W)
        gf = np.conj(np.fft.rfft(g, axis=1))
        acc += np.einsum("rf,rfc->fc", gf, spectra[r])
        norm += float(np.sum(g.sum(axis=1) * omega[r]))
    out = np.fft.irfft(acc, n=w, axis=0)
    return out / max(norm, 1e-300)


def ring_directions(width, cos_theta, shift):
    """The directions of :func:`ring_quadrature`'s ring: ``(W, 3)``."""
    u = (np.arange(width) + 0.5) / width - float(shift) / (2.0 * np.pi)
    v = np.full(width, np.arccos(np.clip(cos_theta, -1.0, 1.0)) / np.pi)
    return sphere.latlong_to_direction(np.mod(u, 1.0), v).reshape(-1, 3)


def _sphere_set(spectra, width, eta, rings, per_ring, rng):
    """Equal-area rings (``z_i = 1 - (2 i + 1) / rings``), ``per_ring`` evenly spaced columns each,
    a random azimuth shift per ring: every direction stands for the same solid angle."""
    dirs, ref = [], []
    step = max(1, width // int(per_ring))
    for i in range(int(rings)):
        z = 1.0 - (2.0 * i + 1.0) / rings
        shift = rng.random() * 2.0 * np.pi / width
        dirs.append(ring_directions(width, z, shift)[::step])
        ref.append(ring_quadrature(spectra, width, z, shift, eta)[::step])
    return np.concatenate(dirs), np.concatenate(ref)


def _peak_set(spectra, width, eta, centres, rings, per_ring, rng):
    """Rings through caps of radius ``2 / sqrt(eta)`` about ``centres``; the ring directions inside
    each cap, at most about ``per_ring`` of them per ring (evenly strided)."""
    radius = min(2.0 / np.sqrt(eta), np.pi)
    dirs, ref = [], []
    for c in centres:
        th = np.arccos(np.clip(c[1], -1.0, 1.0))
        zs = np.cos(np.clip(th + radius * rng.uniform(-1.0, 1.0, int(rings)), 0.0, np.pi))
        for z in zs:
            shift = rng.random() * 2.0 * np.pi / width
            d = ring_directions(width, z, shift)
            keep = np.nonzero(d @ c >= np.cos(radius))[0]
            keep = keep[::max(1, keep.size // int(per_ring))]
            if keep.size:
                dirs.append(d[keep])
                ref.append(ring_quadrature(spectra, width, z, shift, eta)[keep])
    return np.concatenate(dirs), np.concatenate(ref)


def chain_source_errors(source, chain, *, rings: int = 48, per_ring: int = 96, peak_rings: int = 12,
                        seed: int = 0) -> list:
    """Per-level errors of ``chain`` against quadrature of ``source`` (module doc).

    Parameters
    ----------
    source : ndarray of shape (H, 2H, 3)
        The lat-long map the chain was baked from, in the chain's frame.
    chain : PrefilteredChain or PrefilteredEnvironment
        ``levels`` (cube levels ``(6, S, S, 3)``) and ``sharpness``.
    rings, per_ring : int
        The ``sphere`` set: ``rings x per_ring`` directions of equal solid angle.
    peak_rings : int
        Rings per bright texel in the ``peak`` set.

    Returns
    -------
    list of dict
        One per level: ``sharpness``, ``size``, ``sphere`` and ``peak`` figures (``rmse``, ``bias``,
        ``median_bias``, ``max_rel``) and ``directions`` (how many each set had).
    """
    from sgbake.lighting.chain import PrefilteredEnvironment

    img = np.asarray(source, np.float64)
    width = img.shape[1]
    env = PrefilteredEnvironment(chain.levels, chain.sharpness)
    spectra = _row_spectra(img)
    bright = brightest_directions(img)
    out = []
    for m, eta in enumerate(env.sharpness):
        rng = np.random.default_rng([seed, m])
        row = {"sharpness": float(eta), "size": int(env.levels[m].shape[1]), "directions": {}}
        sets = {"sphere": _sphere_set(spectra, width, float(eta), rings, per_ring, rng),
                "peak": _peak_set(spectra, width, float(eta), bright, peak_rings, per_ring // 2, rng)}
        for name, (dirs, ref) in sets.items():
            row[name] = _figures(env.sample_level(m, dirs), ref)
            row["directions"][name] = int(dirs.shape[0])
        out.append(row)
    return out


def worst_level_error(errors) -> float:
    """The largest relative RMSE of any level over either direction set."""
    return max(max(r[k]["rmse"] for k in ("sphere", "peak") if k in r) for r in errors)


__all__ = ["chain_source_errors", "worst_level_error", "brightest_directions", "ring_quadrature",
           "ring_directions"]
