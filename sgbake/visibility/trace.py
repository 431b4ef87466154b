"""The one visibility pipeline every domain runs: samples -> rays -> binary maps -> SSDF.

Samples come in batches so that memory stays bounded (a batch of 4096 samples at R = 32 is
about 2 M rays, 50 MB of float32 rays); each batch is traced over all threads and its SSDF
computed before the next one starts.

Rays are cast only for texel directions above the sample's horizon (``dot(n, w) > 0``): the others
are occluded by the convention, and the SSDF handles the horizon analytically (``sgbake.visibility
.ssdf``). That halves the ray count for surface samples.
"""

from __future__ import annotations

import time

import numba
import numpy as np

from sgbake.visibility.packets import trace_maps
from sgbake.visibility.ssdf import DEFAULT_MAX_DISTANCE, map_directions, ssdf_from_hits

BATCH = 4096


@numba.njit(cache=True, nogil=True)
def _make_rays(positions, normals, has_normal, dirs, epsilon):
    """Origins ``p + eps n`` and texel directions above the horizon; float32 rays plus the flat
    (sample * R^2 + texel) index of each ray. A sample without a normal (a probe) starts each ray
    ``eps`` along its own direction instead (Embree's rays start at t = 0: a probe that lies on a
    surface, a floor under a grid's bottom layer, would otherwise hit it in every direction)."""
    n_samples = positions.shape[0]
    n_dirs = dirs.shape[0]
    count = 0
    for s in range(n_samples):
        for t in range(n_dirs):
            if (not has_normal) or (normals[s, 0] * dirs[t, 0] + normals[s, 1] * dirs[t, 1]
                                    + normals[s, 2] * dirs[t, 2] > 0.0):
                count += 1
    origins = np.empty((count, 3), np.float32)
    out_dirs = np.empty((count, 3), np.float32)
    flat = np.empty(count, np.int64)
    k = 0
    for s in range(n_samples):
        ox = positions[s, 0]
        oy = positions[s, 1]
        oz = positions[s, 2]
        if has_normal:
            ox += epsilon * normals[s, 0]
            oy += epsilon * normals[s, 1]
            oz += epsilon * normals[s, 2]
        for t in range(n_dirs):
            if (not has_normal) or (normals[s, 0] * dirs[t, 0] + normals[s, 1] * dirs[t, 1]
                                    + normals[s, 2] * dirs[t, 2] > 0.0):
                if has_normal:
                    origins[k, 0] = ox
                    origins[k, 1] = oy
                    origins[k, 2] = oz
                else:
                    origins[k, 0] = ox + epsilon * dirs[t, 0]
                    origins[k, 1] = oy + epsilon * dirs[t, 1]
                    origins[k, 2] = oz + epsilon * dirs[t, 2]
                out_dirs[k, 0] = dirs[t, 0]
                out_dirs[k, 1] = dirs[t, 1]
                out_dirs[k, 2] = dirs[t, 2]
                flat[k] = s * n_dirs + t
                k += 1
    return origins, out_dirs, flat


def make_rays(positions, normals, resolution: int, epsilon: float):
    """Rays of a batch of samples: ``(origins (N, 3) f32, directions (N, 3) f32, flat (N,))``."""
    has_normal = normals is not None
    positions = np.ascontiguousarray(positions, np.float64)
    normals = np.ascontiguousarray(np.zeros_like(positions) if normals is None else normals, np.float64)
    return _make_rays(positions, normals, has_normal, map_directions(resolution), float(epsilon))


@numba.njit(cache=True, nogil=True)
def _scatter_hits(hit, flat, codes, base):
    """``hit[base + flat[k]] = True`` where ray ``k`` hit (embreex's occlusion code 0)."""
    for k in range(flat.shape[0]):
        if codes[k] == 0:
            hit[base + flat[k]] = True


#: Length of the touch probes of :func:`touching`, as a fraction of the origin offset.
TOUCH_PROBE = 1.0 / 16.0


@numba.njit(cache=True, nogil=True)
def _touch_probes(positions, normals, epsilon):
    """Two rays per sample from its origin ``p + eps n``, 45 degrees off the normal toward two
    perpendicular tangents: no plane through the origin contains both (a plane that does contains
    ``n`` and both tangents), so a triangle the origin lies on is crossed by at least one."""
    n = positions.shape[0]
    o = np.empty((2 * n, 3), np.float32)
    d = np.empty((2 * n, 3), np.float32)
    for s in range(n):
        nx, ny, nz = normals[s, 0], normals[s, 1], normals[s, 2]
        # a tangent: n x (x axis), or n x (y axis) where n is near the x axis
        if abs(nx) < 0.9:
            ax, ay, az = 0.0, nz, -ny
        else:
            ax, ay, az = -nz, 0.0, nx
        la = np.sqrt(ax * ax + ay * ay + az * az)
        ax, ay, az = ax / la, ay / la, az / la
        bx, by, bz = ny * az - nz * ay, nz * ax - nx * az, nx * ay - ny * ax
        for k in range(2):
            tx, ty, tz = (ax, ay, az) if k == 0 else (bx, by, bz)
            wx, wy, wz = nx + tx, ny + ty, nz + tz
            lw = np.sqrt(wx * wx + wy * wy + wz * wz)
            o[2 * s + k, 0] = positions[s, 0] + epsilon * nx
            o[2 * s + k, 1] = positions[s, 1] + epsilon * ny
            o[2 * s + k, 2] = positions[s, 2] + epsilon * nz
            d[2 * s + k, 0] = wx / lw
            d[2 * s + k, 1] = wy / lw
            d[2 * s + k, 2] = wz / lw
    return o, d


def touching(scene, positions, normals, epsilon):
    """Samples whose ray origin touches a surface: ``(S,)`` bool.

    A hit within ``TOUCH_PROBE * epsilon`` along either of two one-ray probes (``embreex``,
    counting a touch at t = 0). Such samples are traced through ``embreex`` rather than in
    packets (:mod:`sgbake.visibility.packets`: the two kernels disagree only about a touch at
    t = 0). A sample flagged without a touch (a surface just ahead of the origin) costs time,
    not accuracy: its rays are the same either way.
    """
    o, d = _touch_probes(positions, normals, float(epsilon))
    codes = np.asarray(scene.scene.run(o, d, dists=float(TOUCH_PROBE * epsilon), query="OCCLUDED"))
    return (codes == 0).reshape(-1, 2).any(axis=1)


def trace_hits(scene, positions, normals, resolution: int, *, epsilon=None, threads=None, progress=None):
    """Binary ray maps of samples: ``(hit (S, R*R) bool, rays traced)``; untraced texels False.

    The samples are cut into chunks of about :data:`sgbake.visibility.rays.CHUNK` rays, and each
    worker thread makes its chunk's rays (numba, GIL released), traces them (Embree, GIL
    released) and writes its hits (disjoint rows of ``hit``): nothing per ray runs on one thread
    while the others wait. The rays, and so the maps, are the same as :func:`make_rays` gives
    (docs/decisions/070-packet-tracer.md).

    With ``scene.packets`` (:mod:`sgbake.visibility.packets`) a chunk is one compiled call that
    makes, traces (``rtcOccluded16``) and scatters its rays, except the samples that
    :func:`touching` flags, which go through ``embreex`` as before: the maps are the same as the
    one-ray path's (tests/visibility/test_packets.py), and the ray stage runs at about 1.6x raw
    ``embreex`` (``python -m benchmarks --full --stage visibility``).
    """
    from sgbake.visibility.rays import CHUNK, run_tasks

    eps = scene.epsilon if epsilon is None else epsilon
    has_normal = normals is not None
    pos = np.ascontiguousarray(positions, np.float64)
    nrm = np.ascontiguousarray(np.zeros_like(pos) if normals is None else normals, np.float64)
    dirs = map_directions(resolution)
    n, r2 = pos.shape[0], resolution * resolution
    hit = np.zeros(n * r2, np.bool_)
    per = max(1, CHUNK // max(1, r2 // 2 if has_normal else r2))  # about half the map is above a horizon
    bounds = [(lo, min(lo + per, n)) for lo in range(0, n, per)]
    counts = np.zeros(len(bounds), np.int64)
    packets = scene.packets

    def one_ray(lo, rows):
        """The rays of samples ``lo + rows`` through ``embreex`` (one ray per call)."""
        o, d, flat = _make_rays(pos[lo + rows], nrm[lo + rows], has_normal, dirs, float(eps))
        if len(flat):
            codes = np.asarray(scene.scene.run(o, d, query="OCCLUDED"))
            flat = (lo + rows[flat // r2]) * r2 + flat % r2
            _scatter_hits(hit, flat, codes, 0)
        return len(flat)

    def work(i):
        lo, hi = bounds[i]
        if packets is None:
            counts[i] = one_ray(lo, np.arange(hi - lo))
        else:
            touch = touching(scene, pos[lo:hi], nrm[lo:hi], eps) if has_normal else np.zeros(hi - lo, np.bool_)
            counts[i] = trace_maps(packets.fn, packets.scene, pos[lo:hi], nrm[lo:hi], has_normal, dirs,
                                   float(eps), touch, hit, lo * r2)
            if touch.any():
                counts[i] += one_ray(lo, np.flatnonzero(touch))
        if progress is not None:
            progress.update(int(counts[i]))

    run_tasks(len(bounds), work, threads)
    return hit.reshape(n, r2), int(counts.sum())


def bake_ssdf(scene, positions, normals, resolution: int, stored_resolution: int, *,
              max_distance: float = DEFAULT_MAX_DISTANCE, threads=None, progress=None,
              batch: int = BATCH):
    """SSDF maps of samples, batch by batch.

    Returns
    -------
    ssdf : ndarray of shape (S, Rs*Rs), float32, radians
    stats : dict
        ``rays`` traced, ``occluded_rays`` (hits by geometry), ``trace_s``, ``ssdf_s``.
    """
    positions = np.asarray(positions, np.float64)
    n = positions.shape[0]
    out = np.empty((n, stored_resolution * stored_resolution), np.float32)
    rays = hits = 0
    t_trace = t_ssdf = 0.0
    occluded_samples = np.zeros(n, bool)
    for lo in range(0, n, batch):
        hi = min(lo + batch, n)
        nb = None if normals is None else normals[lo:hi]
        t0 = time.perf_counter()
        hit, count = trace_hits(scene, positions[lo:hi], nb, resolution, threads=threads, progress=progress)
        t1 = time.perf_counter()
        out[lo:hi] = ssdf_from_hits(hit, nb, resolution, stored_resolution, max_distance, threads)
        t_ssdf += time.perf_counter() - t1
        t_trace += t1 - t0
        rays += count
        hits += int(hit.sum())
        occluded_samples[lo:hi] = hit.any(axis=1)
    return out, {"rays": rays, "occluded_rays": hits, "trace_s": t_trace, "ssdf_s": t_ssdf,
                 "occluded_samples": int(occluded_samples.sum()), "occluded_mask": occluded_samples}
