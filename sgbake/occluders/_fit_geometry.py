"""Geometry the sphere fit and its report share: the mesh's bounding sphere, an inside test that
needs neither closed surfaces nor consistent normals, surface and volume samples, and exact
ray-sphere and point-sphere tests (numba).

The inside test is ray-parity voting (after Nooruddin and Turk 2003, "Simplification and repair
of polygonal models using volumetric techniques"): from each point, rays along
:data:`PARITY_DIRECTIONS` count every crossing of the surface through Embree (the ray restarts
just past each hit); an odd count says inside, and the point is inside when most rays say so. It
uses no normals and no connectivity, so open, non-manifold and inconsistently wound meshes work;
a hole lets the rays through it vote wrong, and the vote out-numbers them unless the hole faces
most of the directions. Measured on a closed icosphere (5120 faces) against the analytic ball:
no point more than 0.5 % of the radius from the sphere is misclassified
(tests/occluders/test_metrics.py).

What an occluder must stand in for is the *solid* (:meth:`InsideTest.solid`): the parity inside
plus every point *enclosed* by the surface, from which at least :data:`ENCLOSED_FRACTION` of
:data:`ENCLOSURE_DIRECTIONS` rays hit it. That fills hollow shells (the shared teapot is a
closed wall about 1 % of its size thick around an empty inside: parity alone gives 2 % of its
box, the walls), the overlap of interpenetrating closed parts (which parity counts twice, as
outside) and the inside behind small holes; from outside, rays see the same silhouette.
"""

from __future__ import annotations

import numba
import numpy as np

from sgbake.errors import InputError

#: Directions of the parity rays: five unit vectors spread over the sphere and tilted off the
#: axes, so that no ray runs along the faces of axis-aligned boxes or grids.
PARITY_DIRECTIONS = np.array([
    [0.5773, 0.6170, 0.5349], [-0.6981, 0.2113, 0.6842], [0.1201, -0.9190, 0.3753],
    [-0.3517, -0.3080, -0.8840], [0.8660, -0.1414, -0.4796]])
PARITY_DIRECTIONS = PARITY_DIRECTIONS / np.linalg.norm(PARITY_DIRECTIONS, axis=1, keepdims=True)

#: A parity ray restarts this fraction of the bounding-box diagonal past each hit: above float32
#: rounding of coordinates (Embree traces in float32, about 6e-8 of the largest coordinate) and
#: below any wall thickness worth keeping. Two hits closer than this count once.
RESTART_SCALE = 1e-5

#: Rays of the enclosure test (spherical Fibonacci directions) and the share of them that must
#: hit the surface for a point outside by parity to count as enclosed: 30 of 32. A point in a
#: concavity open on one side sees at least a third of the sphere escape and stays outside.
ENCLOSURE_DIRECTIONS = 32
ENCLOSED_FRACTION = 30.0 / 32.0

#: Crossings counted per ray at most (a ray through the dragon crosses at most about 20 times).
MAX_CROSSINGS = 128


def bounding_sphere(positions):
    """``(centre (3,), radius)`` of the sphere about the bounding box's centre through the
    farthest vertex: the size every distance and tolerance of the fit is relative to."""
    p = np.asarray(positions, np.float64)
    centre = 0.5 * (p.min(axis=0) + p.max(axis=0))
    radius = float(np.sqrt(((p - centre) ** 2).sum(axis=1).max()))
    return centre, radius


def check_solid(mesh):
    """Raise :class:`InputError` for meshes that cannot enclose a volume: fewer than 4 vertices,
    or all vertices within 1e-6 of the bounding radius of one plane (a flat sheet)."""
    p = np.asarray(mesh.positions, np.float64)
    if p.shape[0] < 4 or mesh.face_count < 2:
        raise InputError(f"mesh has {mesh.face_count} faces and encloses no volume", mesh.source)
    centre, radius = bounding_sphere(p)
    if radius <= 0.0:
        raise InputError("mesh has no extent (every vertex at one point)", mesh.source)
    # the smallest singular value of the centred vertices is the thickness across the flattest axis
    q = (p - p.mean(axis=0)) / radius
    thickness = np.linalg.svd(q[:: max(1, q.shape[0] // 20000)], compute_uv=False)[-1]
    thickness /= np.sqrt(max(1, q[:: max(1, q.shape[0] // 20000)].shape[0]))
    if thickness < 1e-6:
        raise InputError("mesh is flat (all vertices on one plane) and encloses no volume", mesh.source)


class InsideTest:
    """Ray-parity inside test against one mesh (see the module docstring).

    Parameters
    ----------
    mesh : Mesh
    scene : RayScene, optional
        An Embree scene of the same mesh, to share one BVH with other ray queries.
    """

    def __init__(self, mesh, scene=None):
        from sgbake.visibility.rays import RayScene

        self.scene = scene if scene is not None else RayScene([mesh])
        self.restart = RESTART_SCALE * self.scene.diagonal

    def crossings(self, points, direction):
        """Surface crossings along ``direction`` from each of ``points (N, 3)``: ``(N,)`` int64."""
        origins = np.array(points, np.float64)
        d = np.broadcast_to(np.asarray(direction, np.float64), origins.shape)
        count = np.zeros(origins.shape[0], np.int64)
        active = np.arange(origins.shape[0])
        for _ in range(MAX_CROSSINGS):
            if active.size == 0:
                break
            geom, _, dist = self.scene.first_hit(origins[active], d[active])
            hit = geom >= 0
            active = active[hit]
            count[active] += 1
            origins[active] += (dist[hit] + self.restart)[:, None] * d[active]
        return count

    def inside(self, points):
        """Whether each of ``points (N, 3)`` is inside the mesh: ``(N,)`` bool (majority of the
        parity rays of :data:`PARITY_DIRECTIONS`)."""
        points = np.asarray(points, np.float64)
        votes = np.zeros(points.shape[0], np.int64)
        for d in PARITY_DIRECTIONS:
            votes += self.crossings(points, d) & 1
        return 2 * votes > len(PARITY_DIRECTIONS)

    def enclosed(self, points):
        """Whether at least :data:`ENCLOSED_FRACTION` of the enclosure rays from each point hit
        the surface: ``(N,)`` bool."""
        from sgbake.sphere import fibonacci_directions

        points = np.asarray(points, np.float64)
        dirs = fibonacci_directions(ENCLOSURE_DIRECTIONS)
        allowed = ENCLOSURE_DIRECTIONS - int(np.ceil(ENCLOSED_FRACTION * ENCLOSURE_DIRECTIONS - 1e-9))
        misses = np.zeros(points.shape[0], np.int64)
        active = np.arange(points.shape[0])
        # a point drops out once more rays escaped than enclosure allows (most points outside
        # escape on the first few rays, so this costs a few rays per point, not 32)
        for d in dirs[np.argsort(np.mod(np.arange(ENCLOSURE_DIRECTIONS) * 13, ENCLOSURE_DIRECTIONS))]:
            if active.size == 0:
                break
            hit = self.scene.occluded(points[active], np.broadcast_to(d, (active.size, 3)))
            misses[active] += ~hit
            active = active[misses[active] <= allowed]
        return misses <= allowed

    def solid(self, points):
        """Whether each point belongs to the solid the mesh bounds: inside by parity, or
        enclosed (module docstring). ``(N,)`` bool."""
        points = np.asarray(points, np.float64)
        out = self.inside(points)
        rest = np.flatnonzero(~out)
        if rest.size:
            out[rest] = self.enclosed(points[rest])
        return out


def surface_samples(mesh, n: int, rng, *, return_faces: bool = False):
    """``n`` points uniformly distributed by area on the mesh's triangles: ``(n, 3)`` float64
    (and, with ``return_faces``, the triangle of each, ``(n,)`` int64)."""
    p = np.asarray(mesh.positions, np.float64)
    f = np.asarray(mesh.faces, np.int64)
    a, b, c = p[f[:, 0]], p[f[:, 1]], p[f[:, 2]]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    cdf = np.cumsum(area)
    if cdf[-1] <= 0.0:
        raise InputError("mesh has zero surface area", mesh.source)
    tri = np.minimum(np.searchsorted(cdf, rng.random(n) * cdf[-1], side="right"), f.shape[0] - 1)
    u, v = rng.random(n), rng.random(n)
    flip = u + v > 1.0
    u[flip], v[flip] = 1.0 - u[flip], 1.0 - v[flip]
    pts = a[tri] + u[:, None] * (b[tri] - a[tri]) + v[:, None] * (c[tri] - a[tri])
    return (pts, tri) if return_faces else pts


def box_samples(lower, upper, n: int, rng):
    """About ``n`` stratified points in the box: one jittered point per cell of a grid whose
    cells are as close to cubes as the box allows. Returns ``(points (N, 3), cell volume)``."""
    lower = np.asarray(lower, np.float64)
    upper = np.asarray(upper, np.float64)
    extent = np.maximum(upper - lower, 1e-12)
    h = (np.prod(extent) / n) ** (1.0 / 3.0)
    dims = np.maximum(1, np.round(extent / h)).astype(np.int64)
    cell = extent / dims
    idx = np.stack(np.meshgrid(*[np.arange(k) for k in dims], indexing="ij"), axis=-1).reshape(-1, 3)
    pts = lower + (idx + rng.random(idx.shape)) * cell
    return pts, float(np.prod(cell))


@numba.njit(cache=True, parallel=True)
def rays_hit_spheres(origins, directions, spheres):
    """Whether each ray ``origins[i] + t directions[i]`` (t > 0, unit direction) meets any sphere
    of ``spheres (M, 4)`` (centre, radius): ``(N,)`` bool, exact in float64. A ray starting
    inside a sphere counts as hitting it."""
    n = origins.shape[0]
    out = np.zeros(n, np.bool_)
    for i in numba.prange(n):
        ox, oy, oz = origins[i, 0], origins[i, 1], origins[i, 2]
        dx, dy, dz = directions[i, 0], directions[i, 1], directions[i, 2]
        for k in range(spheres.shape[0]):
            cx, cy, cz = spheres[k, 0] - ox, spheres[k, 1] - oy, spheres[k, 2] - oz
            r2 = spheres[k, 3] * spheres[k, 3]
            c2 = cx * cx + cy * cy + cz * cz
            if c2 <= r2:
                out[i] = True
                break
            t = cx * dx + cy * dy + cz * dz
            if t > 0.0 and c2 - t * t <= r2:
                out[i] = True
                break
    return out


@numba.njit(cache=True, parallel=True)
def points_in_spheres(points, spheres):
    """Whether each of ``points (N, 3)`` lies in any sphere of ``spheres (M, 4)``: ``(N,)`` bool."""
    n = points.shape[0]
    out = np.zeros(n, np.bool_)
    for i in numba.prange(n):
        for k in range(spheres.shape[0]):
            dx = points[i, 0] - spheres[k, 0]
            dy = points[i, 1] - spheres[k, 1]
            dz = points[i, 2] - spheres[k, 2]
            if dx * dx + dy * dy + dz * dz <= spheres[k, 3] * spheres[k, 3]:
                out[i] = True
                break
    return out


@numba.njit(cache=True, parallel=True)
def union_signed_distance(points, spheres):
    """``min_k (|p - c_k| - r_k)`` for each point: the exact distance to the union of the
    spheres for points outside it, negative inside (there a bound, not the distance)."""
    n = points.shape[0]
    out = np.empty(n)
    for i in numba.prange(n):
        best = np.inf
        for k in range(spheres.shape[0]):
            dx = points[i, 0] - spheres[k, 0]
            dy = points[i, 1] - spheres[k, 1]
            dz = points[i, 2] - spheres[k, 2]
            v = np.sqrt(dx * dx + dy * dy + dz * dz) - spheres[k, 3]
            if v < best:
                best = v
        out[i] = best
    return out


@numba.njit(cache=True, inline="always")
def _point_triangle_distance2(px, py, pz, a, b, c):
    """Squared distance from p to triangle abc (Ericson 2004, "Real-Time Collision Detection",
    sec. 5.1.5, closest point by Voronoi regions)."""
    abx, aby, abz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    acx, acy, acz = c[0] - a[0], c[1] - a[1], c[2] - a[2]
    apx, apy, apz = px - a[0], py - a[1], pz - a[2]
    d1 = abx * apx + aby * apy + abz * apz
    d2 = acx * apx + acy * apy + acz * apz
    if d1 <= 0.0 and d2 <= 0.0:
        qx, qy, qz = a[0], a[1], a[2]
    else:
        bpx, bpy, bpz = px - b[0], py - b[1], pz - b[2]
        d3 = abx * bpx + aby * bpy + abz * bpz
        d4 = acx * bpx + acy * bpy + acz * bpz
        cpx, cpy, cpz = px - c[0], py - c[1], pz - c[2]
        d5 = abx * cpx + aby * cpy + abz * cpz
        d6 = acx * cpx + acy * cpy + acz * cpz
        vc = d1 * d4 - d3 * d2
        vb = d5 * d2 - d1 * d6
        va = d3 * d6 - d5 * d4
        if d3 >= 0.0 and d4 <= d3:
            qx, qy, qz = b[0], b[1], b[2]
        elif d6 >= 0.0 and d5 <= d6:
            qx, qy, qz = c[0], c[1], c[2]
        elif vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
            v = d1 / (d1 - d3)
            qx, qy, qz = a[0] + v * abx, a[1] + v * aby, a[2] + v * abz
        elif vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
            w = d2 / (d2 - d6)
            qx, qy, qz = a[0] + w * acx, a[1] + w * acy, a[2] + w * acz
        elif va <= 0.0 and (d4 - d3) >= 0.0 and (d5 - d6) >= 0.0:
            w = (d4 - d3) / ((d4 - d3) + (d5 - d6))
            qx, qy, qz = b[0] + w * (c[0] - b[0]), b[1] + w * (c[1] - b[1]), b[2] + w * (c[2] - b[2])
        else:
            denom = va + vb + vc
            if denom <= 0.0:  # degenerate triangle: its first vertex
                qx, qy, qz = a[0], a[1], a[2]
            else:
                v = vb / denom
                w = vc / denom
                qx = a[0] + abx * v + acx * w
                qy = a[1] + aby * v + acy * w
                qz = a[2] + abz * v + acz * w
    ex, ey, ez = px - qx, py - qy, pz - qz
    return ex * ex + ey * ey + ez * ez


@numba.njit(cache=True, parallel=True)
def distance_to_triangles(points, candidates, positions, faces):
    """Distance from each point to the nearest of its ``candidates (N, k)`` triangles (exact
    point-triangle distances): ``(N,)``."""
    n = points.shape[0]
    out = np.empty(n)
    for i in numba.prange(n):
        best = np.inf
        for j in range(candidates.shape[1]):
            f = candidates[i, j]
            d2 = _point_triangle_distance2(points[i, 0], points[i, 1], points[i, 2],
                                           positions[faces[f, 0]], positions[faces[f, 1]],
                                           positions[faces[f, 2]])
            if d2 < best:
                best = d2
        out[i] = np.sqrt(best)
    return out
