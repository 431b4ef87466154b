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
minimum over *all* texels (``tests/visibility/test_ssdf.py``). (A nearest-first walk over a
precomputed sorted texel list gives the same values but measured 1.8x slower on cap-shaped maps:
visible queries far from any occluder walk half the sphere; so did bucketing the candidates by
stored texel and visiting cells nearest-first, 1.6x slower: its per-sample bucketing costs more
than the scan it saves; and a search widening from the query's polar angle (exact by the
triangle inequality through the pole), 2.7x slower: branchy, and the bands are wide; stopping
below-horizon scans at the first candidate that settles them, or skipping visible queries
further than the horizon from a cap around the hit candidates, saved nothing measurable.)

Without a normal (probes in a volume) there is no horizon: ``H = +inf``.
"""

from __future__ import annotations

import functools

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


@numba.njit(cache=True, nogil=True, inline="always")
def _centre_distance(chord2, count, half_pitch):
    """Angle ``2 asin(|a - b| / 2)`` of the nearest of ``count`` candidate centres, less half a
    texel pitch (the class boundary lies between centres), at least 0; inf without candidates."""
    if count == 0:
        return np.inf
    return max(2.0 * np.arcsin(min(1.0, 0.5 * np.sqrt(np.float64(chord2)))) - half_pitch, 0.0)


@numba.njit(cache=True, nogil=True)
def _ssdf_kernel(hit, normals, has_normal, dirs, nbr, qdirs, qcell, half_pitch, max_distance, out):
    """Numba kernel of :func:`ssdf_from_hits`; ``out`` is ``(S, Q)`` float32.

    Per sample: classify texels (G: hit above the horizon; V: visible), keep those of each class
    that touch another class (the only candidates for a nearest centre), split the queries into
    visible ones (nearest G candidate) and the others (nearest V candidate), and take exact
    minimum angles ``2 asin(|a - b| / 2)`` (the half-chord form keeps precision at small angles).
    The minimum runs over float32 squared chords: their rounding (about 1e-7 relative) moves an
    angle by less than 1e-6 rad, far below the 8/16-bit quantization step. Grouping the queries
    first lets the chord scan vectorise: 65 -> 33 us per sample (bunny res2, R = 32, Rs = 16, one
    thread), with the same output bit for bit.
    """
    n_samples = hit.shape[0]
    n_texels = dirs.shape[0]
    n_query = qdirs.shape[0]
    cls = np.empty(n_texels, np.int8)  # 0 visible, 1 geometry hit above horizon, 2 below horizon
    # candidate directions of each class, one row per coordinate (contiguous for the scan)
    gc = np.empty((3, n_texels), np.float32)
    vc = np.empty((3, n_texels), np.float32)
    gx, gy, gz = gc[0], gc[1], gc[2]
    vx, vy, vz = vc[0], vc[1], vc[2]
    hq = np.empty(n_query)
    # queries split into visible (a) and not (b): coordinates, query index, nearest chord
    pa = np.empty((3, n_query), np.float32)
    pb = np.empty((3, n_query), np.float32)
    pax, pay, paz = pa[0], pa[1], pa[2]
    pbx, pby, pbz = pb[0], pb[1], pb[2]
    ia = np.empty(n_query, np.int64)
    ib = np.empty(n_query, np.int64)
    best = np.empty((2, n_query), np.float32)
    best_a, best_b = best[0], best[1]
    for s in range(n_samples):
        nx, ny, nz = normals[s, 0], normals[s, 1], normals[s, 2]
        for t in range(n_texels):
            above = True
            if has_normal:
                above = nx * dirs[t, 0] + ny * dirs[t, 1] + nz * dirs[t, 2] > 0.0
            if not above:
                cls[t] = 2
            elif hit[s, t]:
                cls[t] = 1
            else:
                cls[t] = 0
        ng = 0
        nv = 0
        for t in range(n_texels):
            c = cls[t]
            if c == 2:
                continue
            for k in range(nbr.shape[1]):
                if cls[nbr[t, k]] != c:
                    if c == 1:
                        gx[ng] = dirs[t, 0]
                        gy[ng] = dirs[t, 1]
                        gz[ng] = dirs[t, 2]
                        ng += 1
                    else:
                        vx[nv] = dirs[t, 0]
                        vy[nv] = dirs[t, 1]
                        vz[nv] = dirs[t, 2]
                        nv += 1
                    break
        na = 0
        nb = 0
        for q in range(n_query):
            qx, qy, qz = qdirs[q, 0], qdirs[q, 1], qdirs[q, 2]
            if has_normal:
                h = nx * qx + ny * qy + nz * qz
                h = np.arcsin(min(1.0, max(-1.0, h)))
            else:
                h = np.inf
            hq[q] = h
            if h > 0.0 and not hit[s, qcell[q]]:
                pax[na], pay[na], paz[na] = qx, qy, qz
                ia[na] = q
                na += 1
            else:
                pbx[nb], pby[nb], pbz[nb] = qx, qy, qz
                ib[nb] = q
                nb += 1
        _min_chord2_many(pax, pay, paz, na, gx, gy, gz, ng, best_a)
        _min_chord2_many(pbx, pby, pbz, nb, vx, vy, vz, nv, best_b)
        for i in range(na):  # visible: distance to the nearest geometry or the horizon
            q = ia[i]
            d = min(hq[q], _centre_distance(best_a[i], ng, half_pitch))
            out[s, q] = min(max(d, -max_distance), max_distance)
        for i in range(nb):  # occluded: minus the distance to the nearest visible direction
            q = ib[i]
            dv = _centre_distance(best_b[i], nv, half_pitch)
            h = hq[q]
            if h > 0.0:
                d = -dv
            else:
                d = -max(-h, dv)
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
    has_normal = normals is not None
    normals = (np.zeros((n, 3)) if normals is None else np.ascontiguousarray(normals, np.float64))
    dirs = map_directions(resolution)
    qdirs = map_directions(stored_resolution)
    qcell = containing_texel(qdirs, resolution)
    out = np.empty((n, qdirs.shape[0]), np.float32)
    half = 0.5 * texel_pitch(resolution)
    nbr = neighbour_table(resolution)

    def work(lo, hi):
        _ssdf_kernel(hit[lo:hi], normals[lo:hi], has_normal, dirs, nbr, qdirs, qcell, half,
                     float(max_distance), out[lo:hi])

    # The kernel releases the GIL (nogil): split the samples over threads like the rays.
    threads = threads or _default_threads()
    step = max(1, -(-n // threads))
    bounds = [(lo, min(lo + step, n)) for lo in range(0, n, step)]
    if len(bounds) <= 1:
        for lo, hi in bounds:
            work(lo, hi)
    else:
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(max_workers=len(bounds)) as pool:
            for f in [pool.submit(work, lo, hi) for lo, hi in bounds]:
                f.result()
    return out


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
def _quantized_tiles(distance, src, levels, max_distance, out):
    n_samples = distance.shape[0]
    n_out = src.shape[0]
    scale = 2.0 * max_distance
    for s in range(n_samples):
        for k in range(n_out):
            d = min(max(np.float64(distance[s, src[k]]), -max_distance), max_distance)
            out[s, k] = np.float32(np.rint((d + max_distance) / scale * levels))


def quantized_tiles(distance, bits: int, max_distance: float, stored_resolution: int, gutter: int = 1):
    """``add_gutter(quantize(distance, bits, max_distance), stored_resolution, gutter)`` in one
    pass (numba, the same float64 arithmetic and round-half-even, so the same codes; checked in
    tests/visibility/test_ssdf.py): ``(S, T, T)`` float32 codes. The numpy chain made three
    full-size temporaries (float64 distances, codes, gathered tiles); this writes the tiles once.
    """
    rs = stored_resolution
    size = rs + 2 * gutter
    src = _gutter_source(rs, gutter)
    distance = np.asarray(distance)
    distance = np.ascontiguousarray(distance, distance.dtype if distance.dtype in (np.float32, np.float64)
                                    else np.float64)
    out = np.empty((distance.shape[0], size * size), np.float32)
    _quantized_tiles(distance, src, float((1 << bits) - 1), float(max_distance), out)
    return out.reshape(distance.shape[0], size, size)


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
