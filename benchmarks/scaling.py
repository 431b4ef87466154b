"""How each stage's cost grows with its input: time and peak memory against size.

Sizes (issue #8), full mode: maps 256, 512, 1024, 2048 wide (``lighting.fit_mixture`` with K = 32,
``lighting.prefilter`` into a fixed 128 x 6-level chain); vertex-domain SSDF on meshes of 5k, 50k
and 500k triangles at a fixed R = 16; texel-domain SSDF (xatlas unwrap, 128^2 lightmap, R = 16) on
5k, 50k and 200k triangles; probe grids 8^3, 16^3, 32^3, 64^3 (R = 8); raw Embree BVH
build and 2^17 occlusion rays on 5k to 500k triangles; BRDF LUTs of 8^2 to 64^2 texels. Quick mode
takes the two smallest sizes of each (LUTs 4^2 and 8^2) and stops an entry before a size that,
extrapolated from the last, would not fit in what is left of the stage's budget. Every entry drives a library function on procedural inputs
generated here (a sky with a sun; a UV sphere with radial bumps over a ground plane, its
triangle count chosen by the tessellation), so it needs no shared data. An entry whose library is
not there yet is skipped with a note; an entry stops growing once one size takes longer than its
budget. Each size is timed once (best of three when it takes under 0.2 s). The harness fits the
exponent of ``time ~ size^k`` (and of the peak memory) by log-log least squares, with its R².

Every entry calls its function once on a tiny input before timing, so numba's compilation (or
cache load) is not counted. Peak memory (``peak_mb``) is the rise of the resident set during the
call above its level before the call, with the input already built (Linux ``VmHWM`` after a reset
through ``/proc/self/clear_refs``, :class:`benchmarks.harness.PeakMemory`). In full mode every size
runs in a fresh Python process (``python -m benchmarks.scaling --one NAME SIZE``), so no size sees
memory freed by another; quick mode measures in the stage's process (a fresh process per size
costs ~2 s of imports and warm-up each, too much for quick mode) with glibc's ``malloc`` told to
return every block of 128 KiB or more to the system when it is freed (``mallopt``), so that memory
freed by a smaller size does not hide the next size's peak. ``tests/benchmarks`` checks both against
a known allocation.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
import traceback

import numpy as np

from benchmarks.harness import Budget, PeakMemory, partial

SIZES = {
    "smoke": {"kernel": [1 << 14, 1 << 16], "mesh": [2000, 8000], "vmesh": [2000, 8000],
              "tmesh": [2000, 8000], "map": [64, 128], "lut": [4, 8], "grid": [4, 8]},
    "quick": {"kernel": [1 << 14, 1 << 16, 1 << 18], "mesh": [5000, 50000], "vmesh": [5000, 50000],
              "tmesh": [2000, 5000], "map": [256, 512], "lut": [4, 8], "grid": [8, 16]},
    "full": {"kernel": [1 << 14, 1 << 16, 1 << 18, 1 << 20],
             "mesh": [5000, 20000, 50000, 200000, 500000], "vmesh": [5000, 50000, 500000],
             "tmesh": [5000, 50000, 200000], "map": [256, 512, 1024, 2048], "lut": [8, 16, 32, 64], "grid": [8, 16, 32, 64]},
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
    n_theta = max(4, int(round(np.sqrt(triangles / 4))))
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
# entries: each returns a Spec (what to call at a size); measured by _measure_size
# --------------------------------------------------------------------------------------------

class Spec:
    """One scaling entry: ``call(prepare(size))`` is timed; ``report(size)`` is the size as the
    table shows it (an element count); ``baseline`` names a baseline of issue #8 it measures."""

    def __init__(self, parameter, call, prepare=None, report=None, baseline=None, work=None):
        self.parameter, self.call, self.baseline = parameter, call, baseline
        self.prepare = prepare or (lambda n: n)
        self.report = report or (lambda n: n)
        self.work = work  # optional: units of work per call (e.g. rays), for a throughput column


def spec_kernel():
    from benchmarks import sg_kernels as kernels
    from sgbake.sphere import fibonacci_directions, normalize

    rng = np.random.default_rng(0)
    axis = normalize(rng.normal(size=(32, 3)))
    eta = 10.0 ** rng.uniform(-1, 4, 32)
    amp = rng.uniform(size=(32, 3))
    kernels.evaluate_mixture(fibonacci_directions(64), axis, eta, amp)  # compile / load cache
    return Spec("N directions (K = 32)", lambda d: kernels.evaluate_mixture(d, axis, eta, amp),
                fibonacci_directions)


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


def _face_count(n):
    return int(bumpy_sphere(n)[1].shape[0])


def spec_embree_build():
    _embree_scene(*bumpy_sphere(500)).run(*_rays(1))  # load Embree outside the timings
    # the BVH is built lazily at the first query: one ray makes the build happen in the call
    return Spec("triangles (raw Embree: scene, BVH build, 1 ray)",
                lambda m: _embree_scene(*m).run(*_rays(1)), bumpy_sphere, _face_count,
                baseline="raw Embree build")


RAYS = 1 << 17


def spec_embree_trace():
    origins, dirs = _rays(RAYS)

    def prepare(n):
        scene = _embree_scene(*bumpy_sphere(n))
        scene.run(origins[:16], dirs[:16], query="OCCLUDED")  # commit the BVH outside the timing
        return scene

    return Spec("triangles (raw Embree: 2^17 occlusion rays, 1 thread)",
                lambda s: s.run(origins, dirs, query="OCCLUDED"), prepare, _face_count,
                baseline="raw Embree throughput", work=RAYS)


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


def spec_fit():
    (fit_mixture,) = _import("sgbake.lighting", "fit_mixture", fallback="sgbake.lighting.fit")
    fit_mixture(sky_map(64), lobes=4)  # numba compile / cache load outside the timings
    return Spec("map width (K = 32)", lambda m: fit_mixture(m, lobes=32), sky_map)


def spec_prefilter():
    (prefilter,) = _import("sgbake.lighting", "prefilter", fallback="sgbake.lighting.prefilter")
    prefilter(sky_map(64), base_size=16, levels=3)  # compile outside the timings
    # fixed chain (base 128, 6 levels) so that only the input map grows
    return Spec("map width (base 128, 6 levels)", lambda m: prefilter(m, base_size=128, levels=6),
                sky_map)


def spec_lut():
    (build_lut,) = _import("sgbake.brdf", "build_lut")
    build_lut("ggx", lobes=3, resolution=(4, 4), workers=1)  # compile outside the timings
    # one worker: from 16 roughness rows build_lut would start a pool of 2 spawned processes per
    # call (seconds of imports, a constant), whose memory the peak of this process would not see
    return Spec("LUT texels (n x n, J = 3, 1 worker)",
                lambda n: build_lut("ggx", lobes=3, resolution=(n, n), workers=1),
                report=lambda n: n * n)


def _meshes(n):
    (Mesh,) = _import("sgbake.io.meshes", "Mesh")
    pos, faces = bumpy_sphere(n)
    return [Mesh(positions=pos, faces=faces, normals=_vertex_normals(pos, faces), name="bumpy")]


def spec_ssdf_vertex():
    (bake,) = _import("sgbake.visibility", "bake_visibility")

    def run(meshes):
        with tempfile.TemporaryDirectory() as tmp:
            bake(meshes, [0], domain="vertex", resolution=16, out_dir=tmp)

    run(_meshes(500))  # compile outside the timings
    return Spec("triangles (vertex domain, R = 16, procedural bumpy sphere)", run, _meshes,
                _face_count)


def spec_ssdf_texel():
    (bake,) = _import("sgbake.visibility", "bake_visibility")

    def run(meshes):
        with tempfile.TemporaryDirectory() as tmp:
            bake(meshes, [0], domain="texel", resolution=16, out_dir=tmp, lightmap_size=128)

    run(_meshes(500))  # compile outside the timings
    return Spec("triangles (texel domain: xatlas unwrap + 128^2 lightmap, R = 16, bumpy sphere)", run,
                _meshes, _face_count)


def spec_ssdf_volume():
    (bake,) = _import("sgbake.visibility", "bake_visibility")
    meshes = _meshes(5000)

    def run(n):
        with tempfile.TemporaryDirectory() as tmp:
            bake(meshes, [0], domain="volume", resolution=8, out_dir=tmp,
                 volume_box=((-2.0, 0.0, -2.0), (2.0, 3.0, 2.0)), volume_dims=(n, n, n))

    run(2)  # compile outside the timings
    return Spec("probes (n^3 grid, R = 8, 5k-triangle scene)", run, report=lambda n: n ** 3)


#: name -> (spec function, size key)
ENTRIES = {
    "sg kernel": (spec_kernel, "kernel"),
    "embree build": (spec_embree_build, "mesh"),
    "embree trace": (spec_embree_trace, "mesh"),
    "lighting.fit_mixture": (spec_fit, "map"),
    "lighting.prefilter": (spec_prefilter, "map"),
    "visibility (vertex)": (spec_ssdf_vertex, "vmesh"),
    "visibility (texel)": (spec_ssdf_texel, "tmesh"),
    "visibility (volume)": (spec_ssdf_volume, "grid"),
    "brdf.build_lut": (spec_lut, "lut"),  # the slowest per size: last
}


def return_freed_memory():
    """Make glibc's ``malloc`` serve every block of 128 KiB or more by ``mmap`` and unmap it on
    ``free`` (a fixed threshold also stops glibc from raising it after large frees), so that the
    resident set falls when an array is freed and a later call's peak is not hidden by reused
    heap. Returns False where this is not glibc."""
    import ctypes

    try:
        libc = ctypes.CDLL("libc.so.6")
        m_trim_threshold, m_mmap_threshold = -1, -3
        return bool(libc.mallopt(m_mmap_threshold, 1 << 17) and libc.mallopt(m_trim_threshold, 1 << 17))
    except (OSError, AttributeError):
        return False


def _cpu_s():
    """CPU seconds of this process (every thread) and of its finished child processes (worker
    pools): on a loaded machine the exponent of CPU time is steadier than that of wall time."""
    import resource

    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def _measure_size(spec, size):
    """``(reported size, seconds, peak MB, CPU seconds)`` of one call at ``size`` (input built
    untimed)."""
    arg = spec.prepare(size)
    with PeakMemory() as mem:
        c0 = _cpu_s()
        t0 = time.perf_counter()
        spec.call(arg)
        dt = time.perf_counter() - t0
        cpu = _cpu_s() - c0
    # short calls are noisy on a shared machine: best of three when one takes < 0.2 s
    for _ in range(2 if dt < 0.2 else 0):
        t0 = time.perf_counter()
        spec.call(arg)
        dt = min(dt, time.perf_counter() - t0)
    return spec.report(size), dt, mem.mb, cpu


def _measure_isolated(name, size, timeout):
    """``_measure_size`` in a fresh Python process; returns its dict or raises TimeoutError /
    RuntimeError."""
    cmd = [sys.executable, "-m", "benchmarks.scaling", "--one", name, str(size)]
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([root] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=root, env=env)
    except subprocess.TimeoutExpired:
        raise TimeoutError(f"size {size} did not finish in {timeout:.0f} s")
    lines = [l for l in proc.stdout.splitlines() if l.startswith("{")]
    if proc.returncode != 0 or not lines:
        raise RuntimeError((proc.stderr.strip().splitlines() or ["(no output)"])[-1])
    out = json.loads(lines[-1])
    if "skip" in out:
        raise Skip(out["skip"])
    return out


def _one(name, size):
    """The ``--one`` child: one entry at one size, printed as JSON."""
    return_freed_memory()
    fn, _ = ENTRIES[name]
    try:
        spec = fn()
    except Skip as exc:
        print(json.dumps({"skip": str(exc)}))
        return 0
    reported, dt, peak, cpu = _measure_size(spec, size)
    hwm = _status_mb("VmHWM")
    import resource

    workers = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0  # KiB on Linux
    print(json.dumps({"size": reported, "time_s": dt, "peak_mb": peak, "process_peak_mb": hwm,
                      "cpu_s": cpu, "worker_peak_mb": workers or None,
                      "parameter": spec.parameter, "baseline": spec.baseline, "work": spec.work}))
    return 0


def _status_mb(key):
    from benchmarks.harness import _proc_status_mb

    return _proc_status_mb(key)


def _element_count(name, size):
    """The element count a size reports as, without building the entry (isolated mode): probes
    of an n^3 grid, texels of an n x n LUT, else the size itself (triangle counts of the bumpy
    sphere are within 1 % of the size asked for)."""
    return {"visibility (volume)": size ** 3, "brdf.build_lut": size * size}.get(name, size)


def _too_long(done, times, next_report, clock):
    """A note when the next size, extrapolated linearly in its element count from the last one,
    would not end within 70 % of what is left of the stage's budget; else None."""
    if clock is None or not done or not times or done[-1] <= 0:
        return None
    guess = times[-1] * next_report / done[-1]
    if guess > 0.7 * clock.left():
        return (f"stopped before size {next_report}: about {guess:.0f} s expected, "
                f"{max(clock.left(), 0):.0f} s of the stage's budget left")
    return None


def run_entry(name, sizes, budget, isolate=False, clock=None):
    """One entry over ``sizes`` (stops after a size slower than ``budget`` s). Returns the
    scaling dict (``name, parameter, sizes, time_s, peak_mb`` and, isolated, ``process_peak_mb``)
    and a list of notes.

    Without ``isolate`` the peaks are the call's own only in a process that has run no thread
    pools: after a ThreadPoolExecutor had summed numpy arrays on 2 threads, a 1.5 MiB output read
    0.03 MiB here (tests/benchmarks/test_bench_harness.py); full mode isolates every size."""
    fn, _ = ENTRIES[name]
    notes, done, times, peaks, process, cpus, workers = [], [], [], [], [], [], []
    if isolate:
        parameter = baseline = work = None
        for size in sizes:
            why = _too_long(done, times, _element_count(name, size), clock)
            if why:
                notes.append(f"{name}: {why}.")
                break
            left = clock.left() if clock is not None else float("inf")
            timeout = max(10.0, min(600.0, 0.9 * left - 5.0))
            try:
                out = _measure_isolated(name, size, timeout)
            except TimeoutError as exc:
                notes.append(f"{name}: stopped: {exc}.")
                break
            parameter, baseline, work = out["parameter"], out["baseline"], out["work"]
            done.append(out["size"])
            times.append(out["time_s"])
            peaks.append(out["peak_mb"])
            process.append(out["process_peak_mb"])
            cpus.append(out["cpu_s"])
            workers.append(out["worker_peak_mb"])
            if out["time_s"] > budget:
                break
        if not done:
            raise RuntimeError("; ".join(notes) or "no size finished")
    else:
        spec = fn()
        parameter, baseline, work = spec.parameter, spec.baseline, spec.work
        for size in sizes:
            why = _too_long(done, times, spec.report(size), clock)
            if why:
                notes.append(f"{name}: {why}.")
                break
            reported, dt, peak, cpu = _measure_size(spec, size)
            cpus.append(cpu)
            done.append(reported)
            times.append(dt)
            peaks.append(peak)
            if dt > budget:
                break
    if len(done) < len(sizes) and not notes:
        notes.append(f"{name}: stopped after size {done[-1]} (took {times[-1]:.1f} s > {budget:g} s).")
    entry = {"name": name, "parameter": parameter, "sizes": done, "time_s": times, "peak_mb": peaks,
             "cpu_s": cpus}
    if baseline:
        entry["baseline"] = baseline
    if work:
        entry["per_s"] = [work / t if t > 0 else None for t in times]
    if isolate:
        entry["process_peak_mb"] = process
        entry["worker_peak_mb"] = workers
    return entry, notes


def run(mode: str = "quick", entries=None, isolate=None) -> dict:
    """Every scaling entry as a stage result (``scaling`` list; the harness fits the exponents).

    ``isolate`` (default: full mode) runs every size in a fresh process; otherwise in this one.
    """
    sizes = SIZES.get(mode, SIZES["quick"])
    budget = BUDGET.get(mode, 4.0)
    isolate = (mode == "full") if isolate is None else isolate
    if not isolate:
        return_freed_memory()
    scaling, notes = [], []
    clock = Budget()
    for name in entries or ENTRIES:
        if clock.spent(0.6 if not isolate else 0.85):
            notes.append(f"{name}: not run: the stage's {clock.total:.0f} s budget was nearly spent")
            continue
        _, key = ENTRIES[name]
        t0 = time.perf_counter()
        try:
            entry, more = run_entry(name, sizes[key], budget, isolate, clock)
        except Skip as exc:
            notes.append(f"{name}: skipped: {exc}")
            continue
        except Exception as exc:  # a stage library's bug must not hide the other entries
            last = traceback.format_exception_only(type(exc), exc)[-1].strip()
            notes.append(f"{name}: failed: {last}")
            continue
        entry["wall_s"] = time.perf_counter() - t0
        notes += more
        scaling.append(entry)
        partial(_result(scaling, notes, isolate))
    return _result(scaling, notes, isolate)


def _result(scaling, notes, isolate):
    how = ("each size in a fresh process (input built before the reset)" if isolate else
           "in the stage's process, glibc returning freed blocks >= 128 KiB to the system")
    notes = list(notes) + [
        f"peak MB: rise of the resident set during the call above its level before it (VmHWM reset), "
        f"{how}; times are single runs (best of three under 0.2 s) on a shared machine."]
    tables = {}
    if any(any(w for w in e.get("worker_peak_mb") or []) for e in scaling):
        notes.append("an entry with a worker process peak runs part of its call in worker processes "
                     "(brdf.build_lut's pool): its peak MB is the main process only, the workers' "
                     "peak is in the process table")
    tp = [e for e in scaling if e.get("per_s")]
    if tp:
        lines = ["| entry | triangles | time (s) | rays/s |", "| --- | --- | --- | --- |"]
        for e in tp:
            for s, t, r in zip(e["sizes"], e["time_s"], e["per_s"]):
                lines.append(f"| {e['name']} | {s} | {t:.4g} | {r:.3g} |")
        tables["raw Embree throughput (occlusion rays, 1 thread)"] = "\n".join(lines)
    if scaling:
        from benchmarks.harness import fit_exponent

        lines = ["| entry | sizes | CPU (s) | CPU exponent (R²) | wall exponent (R²) |",
                 "| --- | --- | --- | --- | --- |"]
        for e in scaling:
            kc, rc = fit_exponent(e["sizes"], e.get("cpu_s", []))
            kw, rw = fit_exponent(e["sizes"], e["time_s"])
            fmt = (lambda k, r: "–" if k is None else f"{k:.2f} ({r:.3f})")
            lines.append(f"| {e['name']} | {', '.join(str(s) for s in e['sizes'])} | "
                         f"{', '.join(f'{c:.3g}' for c in e.get('cpu_s', []))} | {fmt(kc, rc)} | "
                         f"{fmt(kw, rw)} |")
        tables["CPU time against size (every thread and finished worker process of the call)"] = \
            "\n".join(lines)
    if isolate and any(e.get("process_peak_mb") for e in scaling):
        lines = ["| entry | sizes | process peak RSS (MB) | worker process peak RSS (MB) | "
                 "wall incl. process starts (s) |", "| --- | --- | --- | --- | --- |"]
        mb = (lambda v: ", ".join(f"{p:.0f}" if p is not None else "–" for p in v))
        for e in scaling:
            lines.append(f"| {e['name']} | {', '.join(str(s) for s in e['sizes'])} | "
                         f"{mb(e.get('process_peak_mb', []))} | {mb(e.get('worker_peak_mb', []))} | "
                         f"{e.get('wall_s', 0):.1f} |")
        tables["peak resident set of each size's process (interpreter, input and call)"] = "\n".join(lines)
    return {"stage": "scaling", "title": "Scaling with input size", "rows": [], "scaling": scaling,
            "notes": notes, "tables": tables, "pareto": False}


if __name__ == "__main__":
    if len(sys.argv) >= 4 and sys.argv[1] == "--one":
        sys.exit(_one(sys.argv[2], int(sys.argv[3])))
    from benchmarks.harness import fit_exponent

    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    result = run(args[0] if args else "quick", isolate=True if "--isolate" in sys.argv else None)
    for e in result["scaling"]:
        k, r2 = fit_exponent(e["sizes"], e["time_s"])
        print(f"{e['name']:24s} {e['parameter']:40s} sizes={e['sizes']} "
              f"t={[round(t, 4) for t in e['time_s']]} "
              f"mb={[None if m is None else round(m, 1) for m in e['peak_mb']]} "
              f"k={k if k is None else round(k, 2)} R2={r2 if r2 is None else round(r2, 3)}")
    print("\n".join(result["notes"]))
