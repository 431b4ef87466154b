"""Spherical signed distance functions (SSDF) from binary visibility maps, and their tiles.

Maps are equal-area octahedral (``sgbake.sphere.octahedral_*``), flattened row-major: texel
``t = j * R + i`` is column ``i`` (u), row ``j`` (v).

Definition (Wang et al. 2009, "All-frequency rendering of dynamic, spatially-varying
reflectance", which introduced the SSDF: the
signed angle to the nearest visibility boundary; sgbake's discrete form):

* the ray map of resolution ``R`` says, per texel centre ``c_t``, whether geometry occludes it
  (``hit``); the local horizon is analytic: ``H(w) = asin(n . w)`` is the exact signed angle from
  ``w`` to the tangent plane's great circle;
* a direction ``q`` is *visible* when ``H(q) > 0`` and the texel containing ``q`` is not hit;
* the geometric boundary sits half-way between texel centres of opposite state: the distance from
  ``q`` to the nearest hit region is ``theta_G(q) - h/2``, with ``theta_G`` the exact great-circle
  angle to the nearest centre of a hit texel above the horizon and ``h = sqrt(4 pi) / R`` the mean
  texel pitch (every texel covers ``4 pi / R^2``), so the zero crossing between two adjacent
  centres of opposite state lies half-way between them;
* ``SSDF(q) = min(H(q), theta_G(q) - h/2)`` when ``q`` is visible,
  ``-(theta_V(q) - h/2)`` when it is occluded by geometry above the horizon, and
  ``-max(-H(q), theta_V(q) - h/2)`` below the horizon (``theta_V``: angle to the nearest visible
  texel centre); every value is clamped to ``[-max_distance, max_distance]``.

``theta_G`` and ``theta_V`` are computed exactly: the minimum over texels of the wanted class that
touch another class (8-neighbourhood with the octahedral fold); a test checks it against the
minimum over *all* texels (``tests/visibility/test_ssdf.py``). The candidates are found from the
hit texels' neighbourhoods and from a thin band above the horizon (a texel further above it than
its farthest neighbour cannot touch it), not by testing every texel's neighbours, and the angles
come from a polynomial arcsine (:func:`asin_coefficients`, within 3.6e-12 rad), so the output
equals an ``np.arcsin`` search to float32 (the alternatives measured, and why this one:
docs/decisions/071-ssdf-exact-search.md).

Without a normal (probes in a volume) there is no horizon: ``H = +inf``.
"""

from __future__ import annotations

import functools
import threading

import numba
import numpy as np

from sgbake.sphere import direction_to_octahedral, octahedral_directions

#: Default clamp of the stored distance (radians). It loses nothing: ``sgbake.sg.halfspace_fraction``
#: clamps ``d`` to ``[-pi/2, pi/2]`` itself, and with the horizon no visible direction is further
#: than pi/2 from an occluded one. (The half-space model then caps a fully visible lobe of
#: sharpness 2 at ``T(2, pi/2) = 0.881``: a limit of the model, measured in docs/visibility.md.)
DEFAULT_MAX_DISTANCE = 0.5 * np.pi


def texel_pitch(resolution: int) -> float:
    """Mean angular pitch ``h = sqrt(4 pi) / R`` of an equal-area octahedral map (radians)."""
    return float(np.sqrt(4.0 * np.pi) / resolution)


def fold_octahedral(u, v):
    """Fold coordinates outside [0, 1]^2 back onto the equal-area octahedral square.

    Across the edge ``u = 1`` the map continues at ``(2 - u, 1 - v)`` (and likewise for the other
    edges, the corners meeting at -Z); checked for continuity in ``tests/visibility/test_ssdf.py``.
    """
    u = 2.0 * np.asarray(u, np.float64) - 1.0
    v = 2.0 * np.asarray(v, np.float64) - 1.0
    m = u > 1.0
    u, v = np.where(m, 2.0 - u, u), np.where(m, -v, v)
    m = u < -1.0
    u, v = np.where(m, -2.0 - u, u), np.where(m, -v, v)
    m = v > 1.0
    u, v = np.where(m, -u, u), np.where(m, 2.0 - v, v)
    m = v < -1.0
    u, v = np.where(m, -u, u), np.where(m, -2.0 - v, v)
    return 0.5 * (u + 1.0), 0.5 * (v + 1.0)


def _folded_index(i, j, resolution):
    """Texel index of grid position ``(i, j)`` that may lie one texel outside the square."""
    u, v = fold_octahedral((i + 0.5) / resolution, (j + 0.5) / resolution)
    fi = np.clip(np.floor(u * resolution).astype(np.int64), 0, resolution - 1)
    fj = np.clip(np.floor(v * resolution).astype(np.int64), 0, resolution - 1)
    return fj * resolution + fi


@functools.lru_cache(maxsize=16)
def neighbour_table(resolution: int) -> np.ndarray:
    """The 8 neighbours of every texel with the octahedral fold: ``(R*R, 8)`` int64."""
    j, i = np.meshgrid(np.arange(resolution), np.arange(resolution), indexing="ij")
    i, j = i.reshape(-1), j.reshape(-1)
    out = []
    for dj in (-1, 0, 1):
        for di in (-1, 0, 1):
            if di or dj:
                out.append(_folded_index(i + di, j + dj, resolution))
    return np.stack(out, axis=1)


@functools.lru_cache(maxsize=16)
def map_directions(resolution: int) -> np.ndarray:
    """Texel-centre directions ``(R*R, 3)`` float64, row-major (``t = j R + i``)."""
    return octahedral_directions(resolution).reshape(-1, 3)


def containing_texel(directions, resolution: int) -> np.ndarray:
    """Index of the texel of a ``resolution`` map that contains each direction ``(..., 3)``."""
    u, v = direction_to_octahedral(directions)
    i = np.clip(np.floor(u * resolution).astype(np.int64), 0, resolution - 1)
    j = np.clip(np.floor(v * resolution).astype(np.int64), 0, resolution - 1)
    return j * resolution + i


@numba.njit(cache=True, nogil=True, fastmath=True)
def _min_chord2_many(px, py, pz, count, cx, cy, cz, ncand, best):
    """``best[i]`` = smallest squared chord from ``p_i`` (``i < count``) to the first ``ncand``
    candidates, float32. Candidates outer, points inner: the inner loop runs over contiguous
    arrays and vectorises (the minimum is exact, so the order does not change the result)."""
    for i in range(count):
        best[i] = np.float32(4.0)  # squared chord of antipodal points
    for k in range(ncand):
        ax, ay, az = cx[k], cy[k], cz[k]
        for i in range(count):
            dx = px[i] - ax
            dy = py[i] - ay
            dz = pz[i] - az
            best[i] = min(best[i], dx * dx + dy * dy + dz * dz)


#: Coefficients ``p_0 .. p_7`` of ``asin(y) = y + y^3 P(y^2)`` on ``y`` in ``[0, 1/2]``: the
#: least-squares fit that :func:`asin_coefficients` computes (degree 7, 400 Chebyshev nodes),
#: written out so that numba compiles them as constants; a test refits them and checks the error.
ASIN_P = (0.16666666665689472, 0.07500000588851953, 0.04464235621032816, 0.030397779911881227,
          0.022130185083162696, 0.01932177081000256, 0.005393423997253863, 0.02936606887959052)


def asin_coefficients(degree: int = 7, nodes: int = 400) -> np.ndarray:
    """Fit ``P(w) = (asin(sqrt w) - sqrt w) / w^1.5`` on ``w`` in ``[0, 1/4]`` by least squares.

    With the identity ``asin(x) = pi/2 - 2 asin(sqrt((1 - x) / 2))`` for ``x > 1/2``, the
    polynomial covers ``[-1, 1]``; :func:`_asin` with :data:`ASIN_P` (degree 7) is within 3.6e-12
    rad of ``np.arcsin`` everywhere (measured on 2e6 points, ``tests/visibility/test_ssdf.py``),
    and costs a fraction of libm's call (no branch but a select, so loops over it vectorise).
    """
    k = np.arange(nodes)
    w = 0.125 * (1.0 - np.cos(np.pi * (k + 0.5) / nodes))
    y = np.sqrt(w)
    p = (np.arcsin(y) - y) / (y * w)
    return np.polynomial.Polynomial.fit(w, p, degree, domain=[0.0, 0.25], window=[0.0, 0.25]).coef


@numba.njit(cache=True, nogil=True, fastmath=True, inline="always")
def _asin(x):
    """``asin(x)`` for ``x`` in ``[-1, 1]`` through :data:`ASIN_P` (error at most 3.6e-12 rad)."""
    a = abs(x)
    big = a > 0.5
    y = np.sqrt(max(0.0, 0.5 * (1.0 - a))) if big else a
    w = y * y
    p = ASIN_P[7]
    p = p * w + ASIN_P[6]
    p = p * w + ASIN_P[5]
    p = p * w + ASIN_P[4]
    p = p * w + ASIN_P[3]
    p = p * w + ASIN_P[2]
    p = p * w + ASIN_P[1]
    p = p * w + ASIN_P[0]
    r = y + y * w * p
    r = 0.5 * np.pi - 2.0 * r if big else r
    return r if x >= 0.0 else -r


@numba.njit(cache=True, nogil=True)
def _asin_many(x, out):
    """:func:`_asin` elementwise (tests and the error bound)."""
    for i in range(x.shape[0]):
        out[i] = _asin(x[i])


@functools.lru_cache(maxsize=16)
def horizon_band(resolution: int) -> np.ndarray:
    """Per texel, ``sin`` of the largest angle to one of its 8 neighbours (slightly enlarged).

    A texel whose direction has ``n . w`` above it lies further above the horizon than any of its
    neighbours is from it, so none of them is below the horizon: only texels inside this band can
    touch the below-horizon class (``|H(a) - H(b)| <= angle(a, b)`` for the angle ``H`` to a great
    circle). The margin only widens the band (an exact neighbour test follows).
    """
    d = map_directions(resolution)
    cos_min = np.min(np.sum(d[:, None, :] * d[neighbour_table(resolution)], axis=-1), axis=1)
    delta = np.arccos(np.clip(cos_min, -1.0, 1.0))
    return np.sin(np.minimum(delta * (1.0 + 1e-6) + 1e-9, 0.5 * np.pi))


@numba.njit(cache=True, nogil=True, fastmath=True)
def _centre_distances(chord2, count, n_candidates, half_pitch, out):
    """``out[i]``: angle ``2 asin(|a - b| / 2)`` of the nearest candidate centre of query ``i``,
    less half a texel pitch (the class boundary lies between centres), at least 0; inf without
    candidates (the half-chord form keeps precision at small angles)."""
    if n_candidates == 0:
        for i in range(count):
            out[i] = np.inf
        return
    for i in range(count):
        out[i] = max(2.0 * _asin(min(1.0, 0.5 * np.sqrt(np.float64(chord2[i])))) - half_pitch, 0.0)


@numba.njit(cache=True, nogil=True)
def _ssdf_kernel(hit, normals, has_normal, dirs_soa, nbr, band, qdirs, qcell, half_pitch, max_distance, out):
    """Numba kernel of :func:`ssdf_from_hits`; ``out`` is ``(S, Q)`` float32.

    Per sample: classify texels (0 visible, 1 geometry hit above the horizon, 2 below it); collect
    the candidates for a nearest centre, the texels of class 1 and 0 that touch another class,
    from the hit texels' neighbourhoods and from the band above the horizon
    (:func:`horizon_band`); split the queries into visible ones (nearest class-1 candidate) and the
    others (nearest class-0 candidate), and take exact minimum angles. The minimum runs over
    float32 squared chords: their rounding (about 1e-7 relative) moves an angle by less than 1e-6
    rad, far below the 8/16-bit quantization step. Grouping the queries first lets the chord scan
    vectorise (docs/decisions/071-ssdf-exact-search.md).
    """
    n_samples = hit.shape[0]
    n_texels = dirs_soa.shape[1]
    n_query = qdirs.shape[0]
    dx, dy, dz = dirs_soa[0], dirs_soa[1], dirs_soa[2]
    qx, qy, qz = qdirs[:, 0].copy(), qdirs[:, 1].copy(), qdirs[:, 2].copy()
    cls = np.empty(n_texels, np.int8)
    dots = np.empty(n_texels)
    mark = np.zeros(n_texels, np.int64)  # == s + 1: already a visible candidate of sample s
    # candidate directions of each class, one row per coordinate (contiguous for the scan)
    gc = np.empty((3, n_texels), np.float32)
    vc = np.empty((3, n_texels), np.float32)
    gx, gy, gz = gc[0], gc[1], gc[2]
    vx, vy, vz = vc[0], vc[1], vc[2]
    hq = np.empty(n_query)
    # queries split into visible (a) and not (b): coordinates, query index, nearest chord, angle
    pa = np.empty((3, n_query), np.float32)
    pb = np.empty((3, n_query), np.float32)
    pax, pay, paz = pa[0], pa[1], pa[2]
    pbx, pby, pbz = pb[0], pb[1], pb[2]
    ia = np.empty(n_query, np.int64)
    ib = np.empty(n_query, np.int64)
    best = np.empty((2, n_query), np.float32)
    best_a, best_b = best[0], best[1]
    angle = np.empty(n_query)
    for s in range(n_samples):
        stamp = s + 1
        nx, ny, nz = normals[s, 0], normals[s, 1], normals[s, 2]
        hs = hit[s]
        if has_normal:
            for t in range(n_texels):
                dots[t] = nx * dx[t] + ny * dy[t] + nz * dz[t]
            for t in range(n_texels):
                cls[t] = np.int8(2) if dots[t] <= 0.0 else np.int8(hs[t])
        else:
            for t in range(n_texels):
                cls[t] = np.int8(hs[t])
        ng = 0
        nv = 0
        for t in range(n_texels):
            c = cls[t]
            if c == 1:
                # a hit texel: a candidate if it touches another class; its visible neighbours are
                edge = False
                for k in range(nbr.shape[1]):
                    u = nbr[t, k]
                    cu = cls[u]
                    if cu != 1:
                        edge = True
                        if cu == 0 and mark[u] != stamp:
                            mark[u] = stamp
                            vx[nv], vy[nv], vz[nv] = dx[u], dy[u], dz[u]
                            nv += 1
                if edge:
                    gx[ng], gy[ng], gz[ng] = dx[t], dy[t], dz[t]
                    ng += 1
            elif c == 0 and has_normal and dots[t] <= band[t] and mark[t] != stamp:
                # a visible texel near the horizon: a candidate if it touches the class below
                for k in range(nbr.shape[1]):
                    if cls[nbr[t, k]] == 2:
                        mark[t] = stamp
                        vx[nv], vy[nv], vz[nv] = dx[t], dy[t], dz[t]
                        nv += 1
                        break
        if has_normal:
            for q in range(n_query):
                hq[q] = _asin(min(1.0, max(-1.0, nx * qx[q] + ny * qy[q] + nz * qz[q])))
        else:
            for q in range(n_query):
                hq[q] = np.inf
        na = 0
        nb = 0
        for q in range(n_query):
            if hq[q] > 0.0 and not hs[qcell[q]]:
                pax[na], pay[na], paz[na] = qx[q], qy[q], qz[q]
                ia[na] = q
                na += 1
            else:
                pbx[nb], pby[nb], pbz[nb] = qx[q], qy[q], qz[q]
                ib[nb] = q
                nb += 1
        _min_chord2_many(pax, pay, paz, na, gx, gy, gz, ng, best_a)
        _min_chord2_many(pbx, pby, pbz, nb, vx, vy, vz, nv, best_b)
        _centre_distances(best_a, na, ng, half_pitch, angle)
        for i in range(na):  # visible: distance to the nearest geometry or the horizon
            q = ia[i]
            d = min(hq[q], angle[i])
            out[s, q] = min(max(d, -max_distance), max_distance)
        _centre_distances(best_b, nb, nv, half_pitch, angle)
        for i in range(nb):  # occluded: minus the distance to the nearest visible direction
            q = ib[i]
            h = hq[q]
            d = -angle[i] if h > 0.0 else -max(-h, angle[i])
            out[s, q] = min(max(d, -max_distance), max_distance)


def ssdf_from_hits(hit, normals, resolution: int, stored_resolution: int,
                   max_distance: float = DEFAULT_MAX_DISTANCE, threads: int | None = None):
    """Signed angular distances from binary ray maps (see the module docstring for the definition).

    Parameters
    ----------
    hit : ndarray of shape (S, R*R), bool
        Geometry hit per texel of the ray map (texels below the horizon may be False: untraced).
    normals : ndarray of shape (S, 3) or None
        Sample normals; None for no horizon (probes).
    resolution : int
        Ray map resolution R.
    stored_resolution : int
        Output map resolution Rs (any value; distances are taken at its texel centres).
    max_distance : float
        Clamp, radians.
    threads : int, optional
        Threads over samples (default: every CPU).

    Returns
    -------
    ndarray of shape (S, Rs*Rs), float32, radians
    """
    hit = np.ascontiguousarray(hit, dtype=np.bool_)
    n = hit.shape[0]
    normals = None if normals is None else np.ascontiguousarray(normals, np.float64)
    out = np.empty((n, stored_resolution * stored_resolution), np.float32)

    def work(i):
        lo, hi = bounds[i]
        ssdf_rows(hit[lo:hi], None if normals is None else normals[lo:hi], resolution,
                  stored_resolution, max_distance, out[lo:hi])

    # The kernel releases the GIL (nogil): split the samples over threads like the rays, in
    # several pieces per thread (maps of one region of a mesh cost alike, halves may not).
    from sgbake.visibility.rays import run_tasks

    threads = threads or _default_threads()
    step = max(1, min(1024, -(-n // (4 * threads))))
    bounds = [(lo, min(lo + step, n)) for lo in range(0, n, step)]
    first = 0
    if bounds and not _KERNEL_READY.is_set():
        # The first piece on this thread, under a lock: numba compiles (or loads from its cache)
        # the kernel once, not from several threads at once (a stack of a bake that later stalled
        # showed two ray threads inside the kernel's first compile; docs/decisions/006).
        with _KERNEL_LOCK:
            work(0)
            _KERNEL_READY.set()
        first = 1
    run_tasks(len(bounds) - first, lambda i: work(i + first), threads)
    return out


_KERNEL_LOCK = threading.Lock()
_KERNEL_READY = threading.Event()


@functools.lru_cache(maxsize=16)
def _kernel_tables(resolution: int, stored_resolution: int):
    dirs = map_directions(resolution)
    qdirs = map_directions(stored_resolution)
    return (np.ascontiguousarray(dirs.T), neighbour_table(resolution), horizon_band(resolution), qdirs,
            containing_texel(qdirs, resolution), 0.5 * texel_pitch(resolution))


def ssdf_rows(hit, normals, resolution: int, stored_resolution: int, max_distance: float, out):
    """:func:`ssdf_from_hits` of a few samples on the calling thread, into ``out`` ``(S, Rs*Rs)``
    float32 (each of ``ssdf_from_hits``'s pieces; the kernel releases the GIL)."""
    dirs_soa, nbr, band, qdirs, qcell, half = _kernel_tables(resolution, stored_resolution)
    has_normal = normals is not None
    nrm = np.zeros((hit.shape[0], 3)) if normals is None else normals
    _ssdf_kernel(hit, nrm, has_normal, dirs_soa, nbr, band, qdirs, qcell, half, float(max_distance), out)


def _default_threads():
    from sgbake.visibility.rays import default_threads

    return default_threads()


def ssdf_brute_force(hit, normal, resolution: int, query, max_distance: float = DEFAULT_MAX_DISTANCE):
    """Reference for one sample: the same definition with minima over *all* texels of a class.

    ``query`` is ``(Q, 3)``; returns ``(Q,)`` float64. Plain numpy, O(Q R^2): tests only.
    """
    dirs = map_directions(resolution)
    half = 0.5 * texel_pitch(resolution)
    q = np.asarray(query, np.float64)
    if normal is None:
        above_t = np.ones(len(dirs), bool)
        hq = np.full(len(q), np.inf)
    else:
        above_t = dirs @ normal > 0.0
        hq = np.arcsin(np.clip(q @ normal, -1.0, 1.0))
    g = hit & above_t
    v = above_t & ~hit
    chord = np.linalg.norm(q[:, None, :] - dirs[None, :, :], axis=-1)
    ang = 2.0 * np.arcsin(np.minimum(1.0, 0.5 * chord))
    tg = np.where(g[None, :], ang, np.inf).min(axis=1)
    tv = np.where(v[None, :], ang, np.inf).min(axis=1)
    dg = np.maximum(tg - half, 0.0)
    dv = np.maximum(tv - half, 0.0)
    cell = containing_texel(q, resolution)
    visible = (hq > 0.0) & ~hit[cell]
    d = np.where(visible, np.minimum(hq, dg), np.where(hq > 0.0, -dv, -np.maximum(-hq, dv)))
    return np.clip(d, -max_distance, max_distance)


# --------------------------------------------------------------------------------------------
# quantization
# --------------------------------------------------------------------------------------------

def quantize(distance, bits: int, max_distance: float):
    """Codes ``round((d + D) / (2 D) * (2^bits - 1))`` in ``[0, 2^bits - 1]``, float32.

    Linear over ``[-D, D]``: the largest rounding error is ``D / (2^bits - 1)`` radians (8 bits,
    D = pi/2: 0.35 degrees; 16 bits: 0.0014 degrees).
    """
    levels = float((1 << bits) - 1)
    d = np.clip(np.asarray(distance, np.float64), -max_distance, max_distance)
    return np.round((d + max_distance) / (2.0 * max_distance) * levels).astype(np.float32)


def dequantize_constants(bits: int, max_distance: float):
    """``(scale, bias)`` with ``d = code / (2^bits - 1) * scale + bias`` (the GLSL uniforms)."""
    return 2.0 * float(max_distance), -float(max_distance)


def dequantize(codes, bits: int, max_distance: float):
    """Inverse of :func:`quantize`: radians, float64."""
    scale, bias = dequantize_constants(bits, max_distance)
    return np.asarray(codes, np.float64) / float((1 << bits) - 1) * scale + bias


@numba.njit(cache=True, nogil=True)
def _quantized_tiles(distance, src, levels, max_distance, table, out):
    """``out[s, k] = table[code]`` of the clamped, rounded distance of sample ``s`` at gutter
    source ``src[k]``: ``table`` holds every code as float32, or as float16 bit patterns (uint16)."""
    n_samples = distance.shape[0]
    n_out = src.shape[0]
    scale = 2.0 * max_distance
    for s in range(n_samples):
        for k in range(n_out):
            d = min(max(np.float64(distance[s, src[k]]), -max_distance), max_distance)
            out[s, k] = table[np.int64(np.rint((d + max_distance) / scale * levels))]


def quantized_tiles(distance, bits: int, max_distance: float, stored_resolution: int, gutter: int = 1,
                    *, half: bool = False):
    """``add_gutter(quantize(distance, bits, max_distance), stored_resolution, gutter)`` in one
    pass (numba, the same float64 arithmetic and round-half-even, so the same codes; checked in
    tests/visibility/test_ssdf.py): ``(S, T, T)`` float32 codes, or float16 with ``half`` (codes of
    at most 11 bits are exact in half; the EXR stores them so, and converting float32 to float16
    afterwards cost numpy 0.07 s on the bunny's 3420 x 3420 atlas). The numpy chain made three
    full-size temporaries (float64 distances, codes, gathered tiles); this writes the tiles once.
    """
    rs = stored_resolution
    size = rs + 2 * gutter
    src = _gutter_source(rs, gutter)
    distance = np.asarray(distance)
    distance = np.ascontiguousarray(distance, distance.dtype if distance.dtype in (np.float32, np.float64)
                                    else np.float64)
    levels = (1 << bits) - 1
    if half and bits > 11:
        raise ValueError(f"{bits}-bit codes are not exact in float16")
    if half:
        table = np.arange(levels + 1, dtype=np.float16).view(np.uint16)
    else:
        table = np.arange(levels + 1, dtype=np.float32)
    out = np.empty((distance.shape[0], size * size), table.dtype)

    def work(lo, hi):
        _quantized_tiles(distance[lo:hi], src, float(levels), float(max_distance), table, out[lo:hi])

    # rows are independent and the kernel releases the GIL: one piece per thread
    from sgbake.visibility.rays import run_tasks

    n = distance.shape[0]
    step = max(1, -(-n // _default_threads()))
    bounds = [(lo, min(lo + step, n)) for lo in range(0, n, step)]
    run_tasks(len(bounds), lambda i: work(*bounds[i]))
    shaped = out.reshape(n, size, size)
    return shaped.view(np.float16) if half else shaped


@functools.lru_cache(maxsize=16)
def _gutter_source(stored_resolution: int, gutter: int) -> np.ndarray:
    """Source texel of every texel of a tile with gutters (the octahedral fold), flat int64."""
    size = stored_resolution + 2 * gutter
    jj, ii = np.meshgrid(np.arange(size) - gutter, np.arange(size) - gutter, indexing="ij")
    return _folded_index(ii.reshape(-1), jj.reshape(-1), stored_resolution)


# --------------------------------------------------------------------------------------------
# tiles with gutters, and the bilinear lookup (Python twin of visibilityTileLookup)
# --------------------------------------------------------------------------------------------

def add_gutter(maps, stored_resolution: int, gutter: int = 1):
    """Surround each ``Rs x Rs`` map with ``gutter`` texels copied across the octahedral fold.

    ``maps`` ``(S, Rs*Rs)`` -> tiles ``(S, Rs + 2g, Rs + 2g)``: bilinear filtering inside a tile
    then never needs a texel from another tile, in Python and on the GPU alike.
    """
    rs = stored_resolution
    size = rs + 2 * gutter
    jj, ii = np.meshgrid(np.arange(size) - gutter, np.arange(size) - gutter, indexing="ij")
    src = _folded_index(ii.reshape(-1), jj.reshape(-1), rs)
    maps = np.asarray(maps)
    return maps[:, src].reshape(maps.shape[0], size, size)


def tile_bilinear(tiles, index, directions, stored_resolution: int, gutter: int = 1):
    """Bilinear interpolation of tiles at directions.

    Parameters
    ----------
    tiles : ndarray of shape (S, T, T)
        Tiles with gutters (``T = Rs + 2 g``).
    index : ndarray of shape (...)
        Tile of each lookup.
    directions : ndarray of shape (..., 3)

    Returns
    -------
    ndarray of shape (...), float64

    Notes
    -----
    Texel centres sit at ``(k + 0.5) / Rs``; the coordinate ``x = u Rs - 0.5`` lies in
    ``[-0.5, Rs - 0.5]``, so ``floor(x)`` and ``floor(x) + 1`` stay inside the gutter of one texel.
    """
    u, v = direction_to_octahedral(directions)
    x = u * stored_resolution - 0.5 + gutter
    y = v * stored_resolution - 0.5 + gutter
    x0 = np.floor(x).astype(np.int64)
    y0 = np.floor(y).astype(np.int64)
    fx, fy = x - x0, y - y0
    last = tiles.shape[-1] - 1
    x0, y0 = np.clip(x0, 0, last), np.clip(y0, 0, last)
    x1, y1 = np.clip(x0 + 1, 0, last), np.clip(y0 + 1, 0, last)
    index = np.asarray(index, np.int64)
    t = tiles.astype(np.float64, copy=False)
    a = t[index, y0, x0] * (1 - fx) + t[index, y0, x1] * fx
    b = t[index, y1, x0] * (1 - fx) + t[index, y1, x1] * fx
    return a * (1 - fy) + b * fy


__all__ = [
    "DEFAULT_MAX_DISTANCE", "texel_pitch", "fold_octahedral", "neighbour_table", "map_directions",
    "containing_texel", "ssdf_from_hits", "ssdf_brute_force", "quantize", "dequantize",
    "dequantize_constants", "add_gutter", "tile_bilinear", "quantized_tiles",
]
