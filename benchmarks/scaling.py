"""How each stage's cost grows with its input: time and peak memory against size.

Sizes (issue #8): maps 256 to 2048 wide, meshes 5k to 500k triangles, probe grids 8^3 to 64^3,
LUT resolutions 8 to 64. Every entry drives a library function on procedural inputs generated
here (a sky with a sun, a bumpy sphere over a ground plane), so it needs no shared data. An entry
whose library is not there yet is skipped with a note; an entry stops growing once one size takes
longer than its budget, so quick mode stays quick. Each size is timed once (best of three when
it takes under 0.2 s). The harness fits the exponent of
``time ~ size^k`` (and of the peak memory) by log-log least squares.

Every entry calls its function once on a tiny input before timing, so numba's compilation (or
cache load) is not counted in the first size. Peak memory is measured in-process by :class:`benchmarks.harness.PeakMemory`: the rise of the
resident set above its level before the call (Linux ``VmHWM`` after a reset).

Entries that need nothing from the stage libraries, so that the table is never empty:
``sg kernel`` (``sgbake.kernels.evaluate_mixture``, N directions x 32 lobes) and ``embree build``
/ ``embree trace`` (raw Embree through embreex: BVH build, and 2^17 incoherent occlusion rays on
meshes of growing size).
"""

from __future__ import annotations

import sys
import tempfile
import time
import traceback

import numpy as np

from benchmarks.harness import Budget, PeakMemory, partial

SIZES = {
    "smoke": {"kernel": [1 << 14, 1 << 16], "mesh": [2000, 8000], "map": [64, 128], "lut": [4, 8],
              "grid": [4, 8]},
    "quick": {"kernel": [1 << 14, 1 << 16, 1 << 18], "mesh": [5000, 50000], "map": [256, 512],
              "lut": [8, 16], "grid": [8, 16]},
    "full": {"kernel": [1 << 14, 1 << 16, 1 << 18, 1 << 20],
             "mesh": [5000, 20000, 50000, 200000, 500000], "map": [256, 512, 1024, 2048],
             "lut": [8, 16, 32, 64], "grid": [8, 16, 32, 64]},
}
#: Stop growing an entry after a size that took longer than this (seconds).
BUDGET = {"smoke": 2.0, "quick": 4.0, "full": 120.0}


class Skip(Exception):
    """The entry cannot run here (library missing); the message says why."""


# --------------------------------------------------------------------------------------------
# procedural inputs
# --------------------------------------------------------------------------------------------

def sky_map(width: int) -> np.ndarray:
    """A lat-long sky ``(width/2, width, 3)`` float32: gradient, ground, and a sun of 5e4."""
    from sgbake.sphere import latlong_directions

    d = latlong_directions(width, width // 2)
    up = d[..., 1]
    sky = np.where(up[..., None] > 0, [0.3, 0.5, 1.0] * (0.4 + 0.6 * up[..., None]), [0.15, 0.12, 0.1])
    sun_dir = np.array([0.4, 0.6, 0.69])
    sun_dir /= np.linalg.norm(sun_dir)
    cos = d @ sun_dir
    sky = sky + 5e4 * np.exp(4000.0 * (cos - 1.0))[..., None] * np.array([1.0, 0.9, 0.8])
    return sky.astype(np.float32)


def bumpy_sphere(triangles: int):
    """A UV sphere with radial bumps over a ground plane: ``(positions (V,3), faces (F,3))``.

    About ``triangles`` faces; the plane (2 triangles) makes every sphere point occluded towards
    the ground, the bumps make the sphere occlude itself.
    """
    n_theta = max(4, int(np.sqrt(triangles / 4)))
    n_phi = 2 * n_theta
    t = np.linspace(0, np.pi, n_theta + 1)
    p = np.linspace(0, 2 * np.pi, n_phi, endpoint=False)
    tt, pp = np.meshgrid(t, p, indexing="ij")
    r = 1.0 + 0.08 * np.sin(7 * tt) * np.cos(5 * pp)
    pos = np.stack([r * np.sin(tt) * np.cos(pp), 1.2 + r * np.cos(tt), r * np.sin(tt) * np.sin(pp)],
                   axis=-1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n_theta), np.arange(n_phi), indexing="ij")
    a = i * n_phi + j
    b = i * n_phi + (j + 1) % n_phi
    c = (i + 1) * n_phi + j
    d = (i + 1) * n_phi + (j + 1) % n_phi
    faces = np.concatenate([np.stack([a, c, b], -1).reshape(-1, 3), np.stack([b, c, d], -1).reshape(-1, 3)])
    base = pos.shape[0]
    plane = np.array([[-5, 0, -5], [5, 0, -5], [5, 0, 5], [-5, 0, 5]], float)
    pos = np.concatenate([pos, plane])
    faces = np.concatenate([faces, base + np.array([[0, 2, 1], [0, 3, 2]])])
    return pos, faces.astype(np.int64)


def _vertex_normals(pos, faces):
    n = np.zeros_like(pos)
    fn = np.cross(pos[faces[:, 1]] - pos[faces[:, 0]], pos[faces[:, 2]] - pos[faces[:, 0]])
    for k in range(3):
        np.add.at(n, faces[:, k], fn)
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    return n / np.where(norm > 0, norm, 1.0)


# --------------------------------------------------------------------------------------------
# entries: each returns (parameter, sizes, times, peaks, note) for the sizes it managed
# --------------------------------------------------------------------------------------------

def _grow(sizes, budget, fn, prepare=None, report=None):
    """Time ``fn(input)`` at each size (input from ``prepare(size)``, untimed) until one exceeds
    ``budget`` seconds; return sizes (as ``report(size)``: the input's element count), times,
    peaks."""
    done, times, peaks = [], [], []
    for size in sizes:
        arg = prepare(size) if prepare else size
        with PeakMemory() as mem:
            t0 = time.perf_counter()
            fn(arg)
            dt = time.perf_counter() - t0
        # short calls are noisy on a shared machine: best of three when one takes < 0.2 s
        for _ in range(2 if dt < 0.2 else 0):
            t0 = time.perf_counter()
            fn(arg)
            dt = min(dt, time.perf_counter() - t0)
        done.append(report(size) if report else size)
        times.append(dt)
        peaks.append(mem.mb)
        if dt > budget:
            break
    return done, times, peaks


def entry_kernel(sizes, budget):
    from sgbake import kernels
    from sgbake.sphere import fibonacci_directions, normalize

    rng = np.random.default_rng(0)
    axis = normalize(rng.normal(size=(32, 3)))
    eta = 10.0 ** rng.uniform(-1, 4, 32)
    amp = rng.uniform(size=(32, 3))
    kernels.evaluate_mixture(fibonacci_directions(64), axis, eta, amp)  # compile / load cache
    return ("N directions (K = 32)",) + _grow(
        sizes, budget, lambda d: kernels.evaluate_mixture(d, axis, eta, amp), fibonacci_directions)


def _embree_scene(pos, faces):
    try:
        from embreex import rtcore_scene, mesh_construction
    except ImportError as exc:  # pragma: no cover
        raise Skip(f"embreex not importable: {exc}")
    scene = rtcore_scene.EmbreeScene()
    mesh_construction.TriangleMesh(scene, pos.astype(np.float32), faces.astype(np.int32))
    return scene


def _rays(n, seed=0):
    rng = np.random.default_rng(seed)
    origins = rng.uniform(-1.5, 1.5, (n, 3)) + [0.0, 1.2, 0.0]
    dirs = rng.normal(size=(n, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    return origins.astype(np.float32), dirs.astype(np.float32)


def entry_embree_build(sizes, budget):
    return ("triangles",) + _grow(sizes, budget, lambda m: _embree_scene(*m).run(*_rays(1)),
                                  bumpy_sphere)


def entry_embree_trace(sizes, budget):
    origins, dirs = _rays(1 << 17)

    def prepare(n):
        scene = _embree_scene(*bumpy_sphere(n))
        scene.run(origins[:16], dirs[:16], query="OCCLUDED")  # commit the BVH outside the timing
        return scene

    return ("triangles (2^17 occlusion rays, 1 thread)",) + _grow(
        sizes, budget, lambda s: s.run(origins, dirs, query="OCCLUDED"), prepare)


def _import(module, *names, fallback=None):
    """``module.name`` for each name; the contract's names live in the package ``__init__``, a
    ``fallback`` submodule is tried while the package does not export them yet."""
    import importlib

    try:
        mod = importlib.import_module(module)
    except ImportError as exc:
        raise Skip(f"{module} is not importable yet ({exc})")
    out = []
    for name in names:
        if not hasattr(mod, name) and fallback:
            try:
                mod = importlib.import_module(fallback)
            except ImportError:
                pass
        if not hasattr(mod, name):
            raise Skip(f"{module}.{name} does not exist yet")
        out.append(getattr(mod, name))
    return out


def entry_fit(sizes, budget):
    (fit_mixture,) = _import("sgbake.lighting", "fit_mixture", fallback="sgbake.lighting.fit")
    fit_mixture(sky_map(64), lobes=4)  # numba compile / cache load outside the timings
    return ("map width (K = 32)",) + _grow(sizes, budget, lambda m: fit_mixture(m, lobes=32), sky_map)


def entry_prefilter(sizes, budget):
    (prefilter,) = _import("sgbake.lighting", "prefilter", fallback="sgbake.lighting.prefilter")
    prefilter(sky_map(64), base_size=16, levels=3)  # compile outside the timings
    # fixed chain (base 128, 6 levels) so that only the input map grows
    return ("map width (base 128, 6 levels)",) + _grow(
        sizes, budget, lambda m: prefilter(m, base_size=128, levels=6), sky_map)


def entry_lut(sizes, budget):
    (build_lut,) = _import("sgbake.brdf", "build_lut")
    build_lut("ggx", lobes=3, resolution=(sizes[0], sizes[0]))  # compile outside the timings
    return ("LUT texels (n x n, J = 3)",) + _grow(
        sizes, budget, lambda n: build_lut("ggx", lobes=3, resolution=(n, n)), report=lambda n: n * n)


def _meshes(n):
    (Mesh,) = _import("sgbake.io.meshes", "Mesh")
    pos, faces = bumpy_sphere(n)
    return [Mesh(positions=pos, faces=faces, normals=_vertex_normals(pos, faces), name="bumpy")]


def entry_ssdf_vertex(sizes, budget):
    (bake,) = _import("sgbake.visibility", "bake_visibility")

    def run(meshes):
        with tempfile.TemporaryDirectory() as tmp:
            bake(meshes, [0], domain="vertex", resolution=16, out_dir=tmp)

    run(_meshes(500))  # compile outside the timings

    return ("triangles (vertex domain, R = 16)",) + _grow(sizes, budget, run, _meshes)


def entry_ssdf_volume(sizes, budget):
    (bake,) = _import("sgbake.visibility", "bake_visibility")
    meshes = _meshes(5000)

    def run(n):
        with tempfile.TemporaryDirectory() as tmp:
            bake(meshes, [0], domain="volume", resolution=8, out_dir=tmp,
                 volume_box=((-2.0, 0.0, -2.0), (2.0, 3.0, 2.0)), volume_dims=(n, n, n))

    run(2)  # compile outside the timings

    return ("probes (n^3 grid, R = 8)",) + _grow(sizes, budget, run, report=lambda n: n ** 3)


#: name -> (function, size key)
ENTRIES = {
    "sg kernel": (entry_kernel, "kernel"),
    "embree build": (entry_embree_build, "mesh"),
    "embree trace": (entry_embree_trace, "mesh"),
    "lighting.fit_mixture": (entry_fit, "map"),
    "lighting.prefilter": (entry_prefilter, "map"),
    "brdf.build_lut": (entry_lut, "lut"),
    "visibility (vertex)": (entry_ssdf_vertex, "mesh"),
    "visibility (volume)": (entry_ssdf_volume, "grid"),
}


def run(mode: str = "quick", entries=None) -> dict:
    """Every scaling entry as a stage result (``scaling`` list; the harness fits the exponents)."""
    sizes = SIZES.get(mode, SIZES["quick"])
    budget = BUDGET.get(mode, 4.0)
    scaling, notes = [], []
    clock = Budget()
    for name in entries or ENTRIES:
        if clock.spent(0.6):
            notes.append(f"{name}: not run: the stage's {clock.total:.0f} s budget was nearly spent")
            continue
        fn, key = ENTRIES[name]
        try:
            parameter, done, times, peaks = fn(sizes[key], budget)
        except Skip as exc:
            notes.append(f"{name}: skipped: {exc}")
            continue
        except Exception as exc:  # a stage library's bug must not hide the other entries
            last = traceback.format_exception_only(type(exc), exc)[-1].strip()
            notes.append(f"{name}: failed: {last}")
            continue
        if len(done) < len(sizes[key]):
            notes.append(f"{name}: stopped after size {done[-1]} (took {times[-1]:.1f} s > {budget:g} s).")
        scaling.append({"name": name, "parameter": parameter, "sizes": done, "time_s": times,
                        "peak_mb": peaks})
        partial(_result(scaling, notes))
    notes.append("peak_mb: rise of the resident set during the call (VmHWM), so allocations reused "
                 "from an earlier size can make it small; times are single runs on a shared machine.")
    return _result(scaling, notes)


def _result(scaling, notes):
    return {"stage": "scaling", "title": "Scaling with input size", "rows": [], "scaling": scaling,
            "notes": notes, "tables": {}, "pareto": False}


if __name__ == "__main__":
    from benchmarks.harness import fit_exponent

    result = run(sys.argv[1] if len(sys.argv) > 1 else "quick")
    for e in result["scaling"]:
        k, r2 = fit_exponent(e["sizes"], e["time_s"])
        print(f"{e['name']:24s} {e['parameter']:40s} sizes={e['sizes']} "
              f"t={[round(t, 4) for t in e['time_s']]} k={k if k is None else round(k, 2)}")
    print("\n".join(result["notes"]))
