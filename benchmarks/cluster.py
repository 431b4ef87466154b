"""Scale-out on a real Dask cluster: a large vertex SSDF's chunks on 1 and 2 single-threaded workers.

    python -m benchmarks.cluster [--full]

``run(mode)`` returns a stage result (benchmarks/harness.py). It starts ``dask scheduler`` and
``dask worker --nthreads 1`` processes on 127.0.0.1 (:class:`sgbake.scene.cluster.LoopbackCluster`),
each worker pinned to its own CPU (``taskset``, so its ray casting is single-threaded too), and
bakes the vertex SSDF of a displaced sphere through ``bake_visibility`` with the bake's chunk
mapper on a :class:`sgbake.scene.tasks.DaskExecutor`, as ``sgbake bake --scheduler`` does for a
mesh of more than ``CHUNK_SAMPLES`` vertices:

* full: ``displaced_sphere(8)``, 1 310 720 triangles, 655 362 vertices, R = 16 (41 chunks of
  16 384 samples; ``SGBAKE_BENCH_CLUSTER_R`` sets R); quick: ``displaced_sphere(5)``,
  20 480 triangles, R = 8, chunks of 1024 samples;
* rows: the chunk phase (every chunk traced on the workers, BVH builds included: one per worker)
  and the whole stage (the driver's cleaning, occlusion test, sampling, quantizing, writing and
  spot check on top) for 1 and 2 workers, runs alternating, the median of
  ``SGBAKE_BENCH_CLUSTER_REPEATS`` (full 3, quick 1);
* checks: every run's asset and sidecar are byte-identical, and (full) the chunk phase on two
  workers is at least 1.6 times as fast as on one.

Workers are warmed first on a small mesh (imports, numba's cache), as a long-lived cluster's are.
The team's machine has 2 cores shared with other work: the load average is recorded beside the
numbers.
"""

from __future__ import annotations

import os
import statistics
import tempfile
import time
from pathlib import Path

#: Chunk-phase speed-up of 2 single-threaded workers over 1 that full mode checks.
TARGET_SPEEDUP = 1.6


def _load() -> str:
    with open("/proc/loadavg") as fh:
        return " ".join(fh.read().split()[:3])


def _digest(path) -> str:
    import hashlib

    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _bake_once(address, meshes, resolution, chunk_samples, out_dir):
    """One vertex SSDF of ``meshes[0]`` through the cluster; returns seconds and digests."""
    from sgbake.scene.tasks import DaskExecutor, chunk_mapper
    from sgbake.visibility import bake_visibility

    executor = DaskExecutor(address)
    chunk_seconds = []
    try:
        executor.prepare(None, [])
        inner = chunk_mapper(executor)

        def timed(fn, args):
            t0 = time.perf_counter()
            out = inner(fn, args)
            chunk_seconds.append(time.perf_counter() - t0)
            return out

        t0 = time.perf_counter()
        (result,) = bake_visibility(meshes, [0], domain="vertex", resolution=resolution, out_dir=out_dir,
                                    map_chunks=timed, chunk_samples=chunk_samples)
        stage = time.perf_counter() - t0
    finally:
        executor.close()
    return {"stage_s": stage, "chunks_s": sum(chunk_seconds), "chunks": int(result.report.get("chunks", 1)),
            "asset": _digest(result.path), "sidecar": _digest(result.samples_path), "load": _load()}


def stage_times(example: str, folder, detail: float = 1.0) -> dict:
    """Seconds of each stage of an example's bake at the default options, run one after another in
    this process (``-j 1``; ``{stage name: s}``, plus ``"read+plan"`` and ``"publish"`` of the
    driver): the inputs of the critical-path table in docs/cluster.md."""
    from sgbake.scene import bake as bake_module
    from sgbake.scene.cache import Cache
    from sgbake.scene.examples import build_example
    from sgbake.scene.plan import BakeOptions, make_plan
    from sgbake.scene.read import read_scene
    from sgbake.scene.tasks import LocalExecutor

    class Timed(LocalExecutor):
        """Inline executor that times each call (inline: a submit returns when the stage is done)."""

        def __init__(self):
            super().__init__(1)
            self.seconds = {}

        def submit(self, fn, *args):
            t0 = time.perf_counter()
            future = super().submit(fn, *args)
            key = args[0] if isinstance(args[0], str) else fn.__name__
            self.seconds[key] = self.seconds.get(key, 0.0) + time.perf_counter() - t0
            return future

    folder = Path(folder)
    scene_path = build_example(example, folder / "scene", detail=detail)
    t0 = time.perf_counter()
    plan = make_plan(read_scene(scene_path), BakeOptions().check(), cache=Cache(folder / "cache"))
    out = {"read+plan": time.perf_counter() - t0}
    executor = Timed()
    t1 = time.perf_counter()
    bake_module._run_stages(plan, Cache(folder / "cache"), executor, None)
    total = time.perf_counter() - t1
    by_key = {s.key: s.name for s in plan.stages if s.action == "bake"}
    for key, seconds in executor.seconds.items():
        out[by_key.get(key, key)] = seconds
    chunked = total - sum(executor.seconds.values())
    if chunked > 0.05:
        out["chunked stages' driver part"] = chunked
    return out


def run(mode: str = "quick") -> dict:
    from sgbake.scene.cluster import LoopbackCluster
    from sgbake.scene.procedural import displaced_sphere

    full = mode == "full"
    subdivisions, resolution, chunk = (8, 16, None) if full else (5, 8, 1024)
    resolution = int(os.environ.get("SGBAKE_BENCH_CLUSTER_R", resolution))
    repeats = int(os.environ.get("SGBAKE_BENCH_CLUSTER_REPEATS", 3 if full else 1))
    t0 = time.perf_counter()
    mesh = displaced_sphere(subdivisions)
    make_s = time.perf_counter() - t0
    warm = [displaced_sphere(3)]
    runs = {1: [], 2: []}
    with tempfile.TemporaryDirectory(prefix="sgbake-bench-cluster-") as tmp:
        tmp = Path(tmp)
        clusters = {}
        try:
            for n in (1, 2):
                clusters[n] = LoopbackCluster(tmp / f"cluster-{n}", workers=n, nthreads=1, cpus=[0, 1]).start()
                for _ in range(n):  # warm every worker: imports and numba's cache, not the big BVH
                    _bake_once(clusters[n].address, warm, resolution, 64, tmp / "warm")
            for i in range(repeats):
                for n in ((1, 2) if i % 2 == 0 else (2, 1)):
                    runs[n].append(_bake_once(clusters[n].address, [mesh], resolution, chunk, tmp / f"out-{n}-{i}"))
        finally:
            for c in clusters.values():
                c.stop()

    def med(n, key):
        return statistics.median(r[key] for r in runs[n])

    digests = {(r["asset"], r["sidecar"]) for n in runs for r in runs[n]}
    speedup_chunks = med(1, "chunks_s") / med(2, "chunks_s")
    speedup_stage = med(1, "stage_s") / med(2, "stage_s")
    rows = []
    for n in (1, 2):
        for phase, key in (("chunks", "chunks_s"), ("whole stage", "stage_s")):
            rows.append({"setting": {"workers": n, "phase": phase}, "time_s": med(n, key), "error": None,
                         "group": f"vertex SSDF {len(mesh.faces)} triangles, R = {resolution}",
                         "metrics": {"runs": len(runs[n]), "chunks": runs[n][0]["chunks"],
                                     "all_s": [round(r[key], 2) for r in runs[n]]},
                         "note": "load " + "; ".join(r["load"] for r in runs[n])})
    checks = [{"name": "assets byte-identical for 1 and 2 workers (every run)", "value": len(digests),
               "limit": 1, "passed": len(digests) == 1}]
    if full:
        checks.append({"name": f"chunk phase on 2 workers >= {TARGET_SPEEDUP}x faster than on 1",
                       "value": round(speedup_chunks, 3), "limit": TARGET_SPEEDUP,
                       "passed": speedup_chunks >= TARGET_SPEEDUP})
    table = ["| workers | chunk phase, median s | whole stage, median s | runs (chunk s) | load average at each run |",
             "| --- | --- | --- | --- | --- |"]
    for n in (1, 2):
        each = ", ".join(f"{r['chunks_s']:.1f}" for r in runs[n])
        loads = "; ".join(r["load"] for r in runs[n])
        table.append(f"| {n} | {med(n, 'chunks_s'):.2f} | {med(n, 'stage_s'):.2f} | {each} | {loads} |")
    return {
        "stage": "cluster",
        "title": "Scale-out: vertex SSDF chunks on a real Dask cluster",
        "rows": rows,
        "tables": {"1 vs 2 single-threaded workers": "\n".join(table)},
        "checks": checks,
        "notes": [f"mesh: displaced_sphere({subdivisions}), {len(mesh.faces)} triangles, {len(mesh.positions)} "
                  f"vertices (made in {make_s:.1f} s); R = {resolution}; chunks of "
                  f"{chunk or 'CHUNK_SAMPLES'} samples; speed-up 2 vs 1 workers: chunk phase "
                  f"{speedup_chunks:.2f}x, whole stage {speedup_stage:.2f}x",
                  "the whole stage adds the driver's serial part (mesh cleaning, occlusion test, sampling, "
                  "quantizing, writing, spot check), which more workers do not shorten",
                  "2-core machine shared with other work: compare the ratio, not the seconds"],
        "pareto": False,
        "speedup": {"chunks": speedup_chunks, "stage": speedup_stage},
    }


def main(argv=None):
    from benchmarks.harness import stage_main

    return stage_main(run, __doc__.splitlines()[0], argv,
                      "655k-vertex mesh at R 16, 3 runs (default: a small mesh, 1 run)")


if __name__ == "__main__":
    raise SystemExit(main())
