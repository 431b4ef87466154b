"""How well a sphere set stands in for its mesh: volumes, Hausdorff distances, visibility error.

:func:`evaluate_spheres` reports, for one mesh and its spheres (every length also divided by the
mesh's bounding-sphere radius ``R``, :func:`sgbake.occluders._fit_geometry.bounding_sphere`):

``volume_outside``
    volume of the spheres outside the mesh, over the mesh's volume;
``volume_uncovered``
    volume of the mesh outside every sphere, over the mesh's volume. Both on a jittered grid of
    ``volume_samples`` cells over the box holding mesh and spheres, inside the mesh by ray parity
    (:class:`~sgbake.occluders._fit_geometry.InsideTest`); for two balls of radius 0.6 in a
    5120-face unit icosphere, with 200k cells, within 0.004 (outside) and 0.01 (uncovered) of the
    lens formula.
``hausdorff_mesh_to_spheres``, ``hausdorff_spheres_to_mesh``
    the two one-sided Hausdorff distances between the mesh surface and the surface of the union
    of the spheres (``max_a min_b |a - b|``), over ``R``, the maximum over samples of the first
    surface. Mesh side: area-uniform random samples; those outside the union use its exact
    distance ``min_k |p - c_k| - r_k``, those inside the nearest of Fibonacci samples of the
    union's exposed surface (spacing ``hausdorff_resolution``, the bound on that part's
    over-estimate). Sphere side: the exposed Fibonacci samples, each at the exact distance to the
    nearest of the triangles of its 16 nearest mesh samples. Measured on the unit ball against
    closed forms: within 0.002 + ``hausdorff_resolution`` (tests/occluders/test_metrics.py).
``visibility_error_mean``, ``visibility_error_p95``
    the error of the spheres as occluders of SG lobes: at ``points`` probes at distance
    ``R (1 + U(0.05, 0.60))`` from the bounding-sphere centre (uniform directions), lobes of
    sharpness 1, 10, 100 and 1000 aimed at the centre, their axes jittered uniformly over the cap
    of half the angle the bounding sphere subtends, and
    ``|∫ G V_spheres - ∫ G V_mesh| / ∫ G`` per (probe, lobe). ``V_mesh`` is an Embree ray of the
    true mesh and ``V_spheres`` the exact ray-sphere test, on the same ``directions`` stratified
    lobe-distributed directions per lobe (:func:`sgbake.visibility.reference.vmf_directions`), so
    the two estimates share their sampling and their difference's noise is small: measured on the
    bunny with 64 fitted spheres (256 probes, 1024 lobes), 1024 directions against 16384, the
    per-lobe error moves by 0.0013 on average, 0.0039 at the 95th percentile and 0.0076 at most;
    the reported mean by 0.0003 and the 95th percentile by 0.002. The test on the torus holds the
    same comparison to 0.002 / 0.008 (tests/occluders/test_metrics.py).
"""

from __future__ import annotations

import numpy as np

from sgbake.occluders._fit_geometry import (InsideTest, bounding_sphere, box_samples,
                                            distance_to_triangles, points_in_spheres, rays_hit_spheres, surface_samples,
                                            union_signed_distance)
from sgbake.sphere import fibonacci_directions, orthonormal_basis

#: Lobe sharpness values of the visibility error (Iwasaki 2013 uses lobes from diffuse to glossy).
SHARPNESS = (1.0, 10.0, 100.0, 1000.0)
#: Probe distances from the bounding sphere's surface, as fractions of its radius.
PROBE_GAP = (0.05, 0.60)
#: Triangles (those of the nearest surface samples) tried per point for the union -> mesh distance.
NEAREST_TRIANGLES = 16
#: Lobe axes are jittered over the cap of this fraction of the angle the bounding sphere subtends.
AXIS_JITTER = 0.5


def probe_lobes(centre, radius, points: int, rng):
    """Probe positions and lobes of the visibility error (module docstring).

    Returns ``(origins (L, 3), axes (L, 3), sharpness (L,))`` with ``L = points * 4``: each probe
    repeated once per value of :data:`SHARPNESS`, each lobe with its own jittered axis.
    """
    centre = np.asarray(centre, np.float64)
    dirs = rng.normal(size=(points, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    gap = rng.uniform(*PROBE_GAP, size=points)
    pos = centre + radius * (1.0 + gap)[:, None] * dirs
    ns = len(SHARPNESS)
    origins = np.repeat(pos, ns, axis=0)
    sharp = np.tile(np.asarray(SHARPNESS, np.float64), points)
    to_centre = -np.repeat(dirs, ns, axis=0)
    half = AXIS_JITTER * np.arcsin(1.0 / np.repeat(1.0 + gap, ns))
    # uniform over the cap of half-angle `half`: cos theta uniform in [cos half, 1]
    cos_t = 1.0 - rng.random(origins.shape[0]) * (1.0 - np.cos(half))
    sin_t = np.sqrt(np.maximum(0.0, 1.0 - cos_t * cos_t))
    phi = 2.0 * np.pi * rng.random(origins.shape[0])
    t, b = orthonormal_basis(to_centre)
    axes = (cos_t[:, None] * to_centre + sin_t[:, None] * (np.cos(phi)[:, None] * t
                                                           + np.sin(phi)[:, None] * b))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    return origins, axes, sharp


def visibility_errors(scene, spheres, origins, axes, sharpness, directions: int = 1024):
    """Per-lobe ``|∫G V_spheres - ∫G V_mesh| / ∫G`` and the two visible fractions: ``(L,)`` each.

    ``scene`` is a :class:`sgbake.visibility.rays.RayScene` of the true mesh; both visibilities
    use the same ``directions`` stratified directions per lobe (paired samples).
    """
    from sgbake.visibility.reference import vmf_directions

    origins = np.asarray(origins, np.float64)
    n_lobes = origins.shape[0]
    v_mesh = np.empty(n_lobes)
    v_spheres = np.empty(n_lobes)
    spheres = np.ascontiguousarray(spheres, np.float64)
    step = max(1, (1 << 20) // directions)  # about a million rays per pass
    for lo in range(0, n_lobes, step):
        hi = min(lo + step, n_lobes)
        d = vmf_directions(axes[lo:hi], sharpness[lo:hi], directions).reshape(-1, 3)
        o = np.repeat(origins[lo:hi], directions, axis=0)
        v_mesh[lo:hi] = 1.0 - scene.occluded(o, d).reshape(hi - lo, directions).mean(axis=1)
        hit = rays_hit_spheres(o, np.ascontiguousarray(d), spheres)
        v_spheres[lo:hi] = 1.0 - hit.reshape(hi - lo, directions).mean(axis=1)
    return np.abs(v_spheres - v_mesh), v_spheres, v_mesh


def _exposed_sphere_samples(spheres, n: int):
    """About ``n`` points on the surface of the union of ``spheres``: Fibonacci points on each
    sphere, in number proportional to its area, kept where no other sphere contains them."""
    r = spheres[:, 3]
    share = np.maximum(8, np.round(n * r * r / max(float((r * r).sum()), 1e-300))).astype(np.int64)
    pts = []
    for k in range(spheres.shape[0]):
        pts.append(spheres[k, :3] + r[k] * fibonacci_directions(int(share[k])))
    pts = np.concatenate(pts)
    tol = 1e-9 * max(float(r.max()), 1e-300)
    keep = union_signed_distance(pts, spheres) >= -tol
    return pts[keep]


def evaluate_spheres(mesh, spheres, *, seed: int = 1, points: int = 256, directions: int = 1024,
                     volume_samples: int = 200000, surface_samples_count: int = 200000,
                     scene=None) -> dict:
    """The report of :mod:`sgbake.occluders.metrics` for ``spheres (M, 4)`` standing in for
    ``mesh``; deterministic for a given ``seed``. Lengths in the report are over ``R``."""
    from scipy.spatial import cKDTree

    from sgbake.visibility.rays import RayScene

    spheres = np.ascontiguousarray(spheres, np.float64)
    rng = np.random.default_rng(seed)
    centre, radius = bounding_sphere(mesh.positions)
    scene = scene if scene is not None else RayScene([mesh])

    origins, axes, sharp = probe_lobes(centre, radius, points, rng)
    err, _, _ = visibility_errors(scene, spheres, origins, axes, sharp, directions)

    lo, hi = mesh.bounds()
    lo = np.minimum(lo, (spheres[:, :3] - spheres[:, 3:]).min(axis=0))
    hi = np.maximum(hi, (spheres[:, :3] + spheres[:, 3:]).max(axis=0))
    pts, cell = box_samples(lo, hi, volume_samples, rng)
    in_mesh = InsideTest(mesh, scene).solid(pts)
    in_spheres = points_in_spheres(pts, spheres)
    mesh_volume = cell * float(in_mesh.sum())
    denom = mesh_volume if mesh_volume > 0 else np.nan

    surf, surf_tri = surface_samples(mesh, surface_samples_count, rng, return_faces=True)
    exposed = _exposed_sphere_samples(spheres, surface_samples_count)
    sd = union_signed_distance(surf, spheres)
    d_inside, _ = cKDTree(exposed).query(surf[sd < 0.0])
    to_spheres = max(float(sd.max(initial=0.0)), float(d_inside.max(initial=0.0)))
    # union surface -> mesh: exact distances to the triangles of the nearest surface samples
    _, near = cKDTree(surf).query(exposed, k=NEAREST_TRIANGLES)
    d_back = distance_to_triangles(exposed, np.ascontiguousarray(surf_tri[near.reshape(len(exposed), -1)]),
                                   np.ascontiguousarray(mesh.positions, np.float64),
                                   np.ascontiguousarray(mesh.faces, np.int64))
    to_mesh = float(d_back.max(initial=0.0))
    r_spheres = spheres[:, 3]
    exposed_spacing = float(np.sqrt(4.0 * np.pi * (r_spheres * r_spheres).sum() / max(len(exposed), 1)))

    by_sharp = {f"{s:g}": float(err[sharp == s].mean()) for s in SHARPNESS}
    return {
        "spheres": int(spheres.shape[0]),
        "bounding_radius": float(radius),
        "visibility_error_mean": float(err.mean()),
        "visibility_error_p95": float(np.percentile(err, 95.0)),
        "visibility_error_max": float(err.max()),
        "visibility_error_by_sharpness": by_sharp,
        "visibility_lobes": int(err.size),
        "visibility_directions": int(directions),
        "mesh_volume": mesh_volume,
        "volume_outside": cell * float((in_spheres & ~in_mesh).sum()) / denom,
        "volume_uncovered": cell * float((in_mesh & ~in_spheres).sum()) / denom,
        "hausdorff_mesh_to_spheres": to_spheres / radius,
        "hausdorff_spheres_to_mesh": to_mesh / radius,
        "hausdorff_resolution": exposed_spacing / radius,
    }
