"""Sphere sets standing in for meshes as occluders (Iwasaki 2013 approximates dynamic occluders
by spheres; their visibility against SG lobes is :mod:`sgbake.occluders.visibility`).

:func:`fit_spheres` works in three steps, all in the mesh's bounding-sphere frame (centre at the
origin, radius 1) and deterministic for a given seed:

1. **Samples.** A jittered grid of ``samples`` points over the mesh's box, labelled inside or
   outside by ray parity through Embree (no normals, no connectivity: open and non-manifold
   meshes work; :mod:`sgbake.occluders._fit_geometry`), and dense area-uniform surface samples.
   Every inside point is the centre of a candidate sphere whose radius is its distance to the
   nearest surface sample: an inscribed ball, a sampled stand-in for the medial axis.
2. **Coverage** (method ``coverage``, and the start of ``optimized``): the candidates whose
   balls, dilated by :data:`DILATION`, cover most of the inside points, picked greedily as a set
   cover, after Coverage Axis (Dou et al. 2022, "Coverage Axis: inner point selection for 3D
   shape skeletonization"), which dilates inner balls the same way and selects a covering
   subset; they solve the cover as an integer program, the greedy pick is within ``1 - 1/e`` of
   the best cover of the same count (Nemhauser et al. 1978).
3. **Optimisation** (method ``optimized``): centres and radii minimise the squared error of a
   soft union of the spheres (:mod:`sgbake.occluders._fit_kernels`) against two kinds of
   labelled samples: the volume points (inside / outside, so that spheres neither leave the
   mesh nor leave it uncovered, the objective of Wang et al. 2006, "Variational sphere set
   approximation for solid objects", measured on samples) and ``rays`` rays drawn like the
   visibility error's lobes (:func:`sgbake.occluders.metrics.probe_lobes`, another seed),
   labelled by whether Embree finds the mesh along them: the silhouette the spheres must
   reproduce. L-BFGS-B (scipy) in :data:`TAU_SCHEDULE` stages of a decreasing softness ``tau``.

Measured (``python -m benchmarks --full --stage occluders``; docs/occluder-fitting.md has the
table): at 64 spheres the visibility error (:mod:`sgbake.occluders.metrics`) has mean / 95th
percentile 0.0068 / 0.026 on the bunny, 0.018 / 0.068 on the dragon, 0.0068 / 0.029 on the
teapot; 64 spheres on the bunny resampled to 100 k triangles take 5.5-6.2 CPU seconds (median
18.7 s wall on the team's 2-core machine at a load average of about 10).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from sgbake.errors import InputError
from sgbake.occluders._fit_geometry import (InsideTest, bounding_sphere, box_samples, check_solid,
                                            surface_samples)
from sgbake.occluders.params import SphereFitParams

#: Coverage dilation, in bounding radii: a candidate covers the inside points within its radius
#: plus this (Coverage Axis's dilation); larger picks fewer, bigger spheres that leave thin parts.
DILATION = 0.02
#: Candidates and cover targets drawn from the inside points (the cover costs their product).
CANDIDATES = 4000
TARGETS = 12000
#: Softness of the soft union, in bounding radii, per optimisation stage (iterations split evenly).
TAU_SCHEDULE = (0.02, 0.008, 0.003)
#: Weight of the ray samples against the volume samples (each kind's weights sum to this).
RAY_WEIGHT = 1.0
#: The box the volume samples fill: the mesh's box grown by this, in bounding radii.
BOX_MARGIN = 0.05


@dataclasses.dataclass(frozen=True)
class SphereSet:
    """Spheres fitted to one mesh.

    Attributes
    ----------
    spheres : ndarray of shape (M, 4), float64
        Centre xyz and radius, in the coordinates of the mesh given to :func:`fit_spheres`.
    method : str
        The fitting method (:data:`sgbake.occluders.params.METHODS`).
    report : dict
        What the fit measured: ``fit_seconds``, ``inside_fraction`` (of the volume samples),
        ``volume_samples``, ``rays``, ``loss`` per stage; and, when evaluated, the keys of
        :func:`sgbake.occluders.metrics.evaluate_spheres`.
    """

    spheres: np.ndarray
    method: str
    report: dict


def _normalized(mesh, centre, radius):
    from sgbake.io.meshes import Mesh

    return Mesh((np.asarray(mesh.positions, np.float64) - centre) / radius,
                np.asarray(mesh.faces, np.int64), mesh.normals, None, mesh.name, mesh.source)


def _farthest_fill(picked, centres, count):
    """Extend ``picked`` to ``count`` indices by farthest-point sampling over ``centres``."""
    picked = list(picked)
    if not picked:
        picked = [0]
    d = np.min(np.linalg.norm(centres[:, None, :] - centres[picked][None, :, :], axis=2), axis=1)
    while len(picked) < min(count, centres.shape[0]):
        i = int(np.argmax(d))
        picked.append(i)
        d = np.minimum(d, np.linalg.norm(centres - centres[i], axis=1))
    return np.asarray(picked, np.int64)


def _training_rays(scene, count: int, rng):
    """``count`` rays drawn from the visibility error's lobes (one direction per lobe sample)."""
    from sgbake.occluders.metrics import probe_lobes
    from sgbake.sphere import orthonormal_basis

    n_probes = max(1, count // 4)
    origins, axes, sharp = probe_lobes(np.zeros(3), 1.0, n_probes, rng)
    xi = rng.random(origins.shape[0])
    one_minus_cos = np.clip(-np.log1p(xi * np.expm1(-2.0 * sharp)) / sharp, 0.0, 2.0)
    cos_t = 1.0 - one_minus_cos
    sin_t = np.sqrt(np.maximum(one_minus_cos * (2.0 - one_minus_cos), 0.0))
    phi = 2.0 * np.pi * rng.random(origins.shape[0])
    t, b = orthonormal_basis(axes)
    d = (sin_t[:, None] * (np.cos(phi)[:, None] * t + np.sin(phi)[:, None] * b)
         + cos_t[:, None] * axes)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    blocked = scene.occluded(origins, d)
    return origins, d, blocked


def _optimize(spheres, origins, directions, labels, weights, iterations, report):
    from scipy.optimize import minimize

    from sgbake.occluders._fit_kernels import soft_union_loss

    m = spheres.shape[0]
    bounds = [(None, None)] * 3 + [(1e-3, 2.0)]
    bounds = bounds * m
    x = spheres.reshape(-1).copy()
    per_stage = max(1, iterations // len(TAU_SCHEDULE))
    losses = []
    for tau in TAU_SCHEDULE:
        def fun(flat):
            loss, grad = soft_union_loss(flat.reshape(m, 4), origins, directions, labels, weights, tau)
            return loss, grad.reshape(-1)

        res = minimize(fun, x, jac=True, method="L-BFGS-B", bounds=bounds,
                       options={"maxiter": per_stage, "maxcor": 20})
        x = res.x
        losses.append(float(res.fun))
    report["loss"] = losses
    return x.reshape(m, 4)


def _coverage_spheres(unit, inner, params, rng):
    """The greedy medial coverage (Coverage Axis, Dou et al. 2022): inscribed balls at inside
    samples (radius: the distance to the surface samples), dilated by ``DILATION``, chosen to
    cover the inside targets; ``(count, 4)`` in the unit frame."""
    from scipy.spatial import cKDTree

    from sgbake.occluders._fit_kernels import greedy_cover

    n_in = inner.shape[0]
    surf = surface_samples(unit, max(4 * params.samples, 100000), rng)
    inner_r, _ = cKDTree(surf).query(inner)
    cand = rng.choice(n_in, size=min(n_in, CANDIDATES), replace=False)
    cand.sort()
    targ = rng.choice(n_in, size=min(n_in, TARGETS), replace=False)
    targ.sort()
    picked = greedy_cover(inner[cand], inner_r[cand] + DILATION, inner[targ],
                          np.ones(targ.size), params.count)
    if picked.size < params.count:
        picked = _farthest_fill(picked, inner[cand], params.count)
    spheres = np.concatenate([inner[cand][picked], inner_r[cand][picked, None]], axis=1)
    if spheres.shape[0] < params.count:  # fewer inside candidates than spheres asked for
        spheres = np.concatenate([spheres] * (params.count // spheres.shape[0] + 1))[: params.count]
    return spheres


def _optimized(spheres, scene, pts, inside, params, rng, report):
    """The ``optimized`` method's last step: the spheres refined against the volume samples'
    inside/outside labels and ``params.rays`` silhouette rays labelled by Embree (soft union,
    L-BFGS, :func:`_optimize`), on ``params.threads`` numba threads."""
    import numba

    if params.rays > 0:
        ro, rd, blocked = _training_rays(scene, params.rays, rng)
    else:
        ro, rd, blocked = np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, bool)
    origins = np.concatenate([pts, ro])
    directions = np.concatenate([np.zeros_like(pts), rd])
    labels = np.concatenate([inside, blocked]).astype(np.float64)
    weights = np.concatenate([np.full(pts.shape[0], 1.0 / pts.shape[0]),
                              np.full(ro.shape[0], RAY_WEIGHT / max(ro.shape[0], 1))])
    report["rays"] = int(ro.shape[0])
    t_opt = time.perf_counter()
    previous = numba.get_num_threads()
    numba.set_num_threads(max(1, min(params.threads, numba.config.NUMBA_NUM_THREADS)))
    try:
        spheres = _optimize(spheres, np.ascontiguousarray(origins), np.ascontiguousarray(directions),
                            labels, weights, params.iterations, report)
    finally:
        numba.set_num_threads(previous)
    report["seconds_optimize"] = time.perf_counter() - t_opt
    return spheres


def fit_spheres(mesh, params: SphereFitParams | None = None, *, evaluate: bool = True,
                progress=None) -> SphereSet:
    """Fit ``params.count`` spheres to ``mesh`` (see the module docstring for the method).

    Parameters
    ----------
    mesh : sgbake.io.meshes.Mesh
        Any triangle mesh enclosing a volume: open, non-manifold and inconsistently wound meshes
        are fine (the inside test is ray parity). Run :func:`sgbake.io.meshes.clean_mesh` first
        for files with duplicate vertices; nothing here depends on it.
    params : SphereFitParams
    evaluate : bool
        Also measure the report of :func:`sgbake.occluders.metrics.evaluate_spheres` (a few
        seconds) into ``SphereSet.report``.
    progress : callable, optional
        ``progress(step_name)`` after each step (``samples``, ``coverage``, ``optimize`` and,
        when evaluating, ``report``), for a progress bar.

    Raises
    ------
    InputError
        The mesh encloses no volume (flat, a point cloud, no inside sample found).
    """
    from sgbake.visibility.rays import RayScene

    params = (params or SphereFitParams()).check()
    t0 = time.perf_counter()
    check_solid(mesh)
    centre, radius = bounding_sphere(mesh.positions)
    unit = _normalized(mesh, centre, radius)
    scene = RayScene([unit])
    rng = np.random.default_rng(params.seed)
    report = {"method": params.method, "count": params.count}

    lo, hi = unit.bounds()
    pts, _ = box_samples(lo - BOX_MARGIN, hi + BOX_MARGIN, params.samples, rng)
    inside = InsideTest(unit, scene).solid(pts)
    n_in = int(inside.sum())
    report["volume_samples"] = int(pts.shape[0])
    report["inside_fraction"] = n_in / pts.shape[0]
    if n_in < 8:
        raise InputError(f"mesh encloses no volume: {n_in} of {pts.shape[0]} samples in its box "
                         f"are inside it", mesh.source)
    report["seconds_samples"] = time.perf_counter() - t0
    if progress:
        progress("samples")

    spheres = _coverage_spheres(unit, pts[inside], params, rng)
    report["seconds_coverage"] = time.perf_counter() - t0 - report["seconds_samples"]
    if progress:
        progress("coverage")

    if params.method == "optimized" and params.iterations > 0:
        spheres = _optimized(spheres, scene, pts, inside, params, rng, report)
    if progress:
        progress("optimize")

    out = np.empty_like(spheres)
    out[:, :3] = centre + radius * spheres[:, :3]
    out[:, 3] = radius * spheres[:, 3]
    report["fit_seconds"] = time.perf_counter() - t0
    if evaluate:
        from sgbake.occluders.metrics import evaluate_spheres

        t1 = time.perf_counter()
        report.update(evaluate_spheres(mesh, out))
        report["evaluate_seconds"] = time.perf_counter() - t1
        if progress:
            progress("report")
    if not np.isfinite(out).all():  # pragma: no cover - the optimiser's bounds keep it finite
        raise InputError("sphere fit produced non-finite values", mesh.source)
    return SphereSet(out, params.method, report)
