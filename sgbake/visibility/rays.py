"""Occlusion rays through Intel Embree (``embreex``), spread over threads.

One ``EmbreeScene.run`` call is single-threaded and releases the GIL, so a
``ThreadPoolExecutor`` over contiguous chunks uses every core. Chunks are contiguous slices of
rays that were generated sample by sample, so each chunk's rays share origins and sweep the
directions of one octahedral map in order: coherent rays, about 2.5-3x faster in Embree than the
same number of random rays (measured on the bunny, one thread: 1.1-1.2 M random rays/s against
2.8-3.6 M rays/s in per-vertex order).

The bake itself traces in 16-ray packets through the same Embree library
(:mod:`sgbake.visibility.packets`, :attr:`RayScene.packets`), 1.7-2x faster than ``run`` on the
same rays; ``run`` stays behind :meth:`RayScene.occluded` and :meth:`RayScene.first_hit`, which
the reference visibility of tests and spot checks uses, and is the bake's fallback.

``query="OCCLUDED"`` (any hit) is what visibility needs; embreex returns 0 for a hit, -1 for a
miss. ``INTERSECT`` (closest hit, primitive id) is used only to find probes inside geometry.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from sgbake.errors import UsageError

#: Origins move off the surface by this fraction of the scene's bounding-box diagonal, along the
#: sample normal. 1e-4 of the diagonal is far above float32 rounding of coordinates (about 6e-8
#: of the largest coordinate) and below the size of any feature worth shadowing; on the bunny it
#: is 0.03 mm. Measured on 3000 random bunny (vertex, lobe) pairs: halving it changes the visible
#: fractions by 0.0016 on average, doubling it by 0.0031; a few vertices in tight creases change
#: completely (max 1.0), where the offset decides whether the crease's other side is hit.
EPSILON_SCALE = 1e-4

#: Rays per chunk handed to one thread: large enough to amortize the call, small enough to keep
#: both cores busy to the end and the float32 copies small.
CHUNK = 1 << 17


def default_threads() -> int:
    """Threads for ray casting: the CPUs this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


class RayScene:
    """All given meshes as one Embree scene (the whole scene occludes every sample).

    Parameters
    ----------
    meshes : list of Mesh
    """

    def __init__(self, meshes):
        import embreex.mesh_construction as mc
        import embreex.rtcore_scene as rtc

        if not meshes:
            raise UsageError("no meshes to trace against")
        self.scene = rtc.EmbreeScene()
        self._meshes = list(meshes)
        self._packets = None
        self._keep = []
        lo = np.full(3, np.inf)
        hi = np.full(3, -np.inf)
        self.face_offsets = [0]
        normals = []
        for m in meshes:
            v = np.ascontiguousarray(m.positions, np.float32)
            f = np.ascontiguousarray(m.faces, np.int32)
            mc.TriangleMesh(self.scene, v, f)
            self._keep.append((v, f))
            lo = np.minimum(lo, m.positions.min(axis=0))
            hi = np.maximum(hi, m.positions.max(axis=0))
            self.face_offsets.append(self.face_offsets[-1] + m.face_count)
            p = m.positions
            normals.append(np.cross(p[m.faces[:, 1]] - p[m.faces[:, 0]], p[m.faces[:, 2]] - p[m.faces[:, 0]]))
        self.face_normals = normals  # per mesh, un-normalized: front/back of a hit
        self.lower, self.upper = lo, hi
        self.diagonal = float(np.linalg.norm(hi - lo)) or 1.0
        self.epsilon = EPSILON_SCALE * self.diagonal

    @property
    def packets(self):
        """The same meshes as a :class:`sgbake.visibility.packets.PacketScene` (built on first
        use), or None where packets are unavailable: the bake's tracer. ``self.scene``
        (``embreex``) stays the one behind :meth:`occluded` and :meth:`first_hit`, so that the
        reference visibility of tests and spot checks does not share the bake's code path."""
        if self._packets is None:
            from sgbake.visibility.packets import packet_scene

            self._packets = packet_scene(self._meshes) or False
        return self._packets or None

    @property
    def tracer(self) -> str:
        """Which tracer :func:`sgbake.visibility.trace.trace_hits` uses, for reports."""
        return "embree4 rtcOccluded16" if self.packets is not None else "embreex run (rtcOccluded1)"

    def occluded(self, origins, directions, *, threads: int | None = None, progress=None):
        """Whether each ray hits anything: ``(N,)`` bool.

        ``origins``, ``directions`` ``(N, 3)``; converted to float32 chunk by chunk. ``progress``
        (optional) gets ``update(n_rays)`` per finished chunk.
        """
        return self._run(origins, directions, "OCCLUDED", threads, progress) == 0

    def first_hit(self, origins, directions, *, threads: int | None = None):
        """Closest hit: ``(geom_id, prim_id, distance)`` each ``(N,)``; geom_id -1 for a miss."""
        origins = np.asarray(origins)
        n = origins.shape[0]
        geom = np.empty(n, np.int64)
        prim = np.empty(n, np.int64)
        dist = np.empty(n, np.float64)

        def work(lo, hi):
            res = self.scene.run(np.ascontiguousarray(origins[lo:hi], np.float32),
                                 np.ascontiguousarray(directions[lo:hi], np.float32),
                                 query="INTERSECT", output=1)
            geom[lo:hi] = res["geomID"]
            prim[lo:hi] = res["primID"]
            dist[lo:hi] = res["tfar"]

        self._parallel(n, work, threads)
        return geom, prim, dist

    def _run(self, origins, directions, query, threads, progress):
        origins = np.asarray(origins)
        directions = np.asarray(directions)
        n = origins.shape[0]
        out = np.empty(n, np.int32)

        def work(lo, hi):
            out[lo:hi] = self.scene.run(np.ascontiguousarray(origins[lo:hi], np.float32),
                                        np.ascontiguousarray(directions[lo:hi], np.float32),
                                        query=query)
            if progress is not None:
                progress.update(hi - lo)

        self._parallel(n, work, threads)
        return out

    @staticmethod
    def _parallel(n, work, threads):
        """``work(lo, hi)`` over contiguous chunks of :data:`CHUNK` of ``n`` rays, over threads."""
        bounds = [(lo, min(lo + CHUNK, n)) for lo in range(0, n, CHUNK)]
        run_tasks(len(bounds), lambda i: work(*bounds[i]), threads)


def run_tasks(count: int, work, threads=None):
    """``work(i)`` for ``i`` in ``range(count)`` on ``threads`` threads (default: every CPU), in
    order on the calling thread when there is one thread or one task; re-raises the first error."""
    threads = threads or default_threads()
    if threads <= 1 or count <= 1:
        for i in range(count):
            work(i)
        return
    with ThreadPoolExecutor(max_workers=threads) as pool:
        for f in [pool.submit(work, i) for i in range(count)]:
            f.result()
