"""The task interface of a bake: stage functions and the executors that run them.

Every stage is a plain top-level function (picklable, so it runs in another process or on another
machine) that computes into the content-addressed cache (:mod:`sgbake.scene.cache`) and returns
the entry's ``result.json`` as a dict. Executors share one interface, ``submit / map / gather /
as_completed / close``:

* :class:`LocalExecutor` — ``concurrent.futures.ProcessPoolExecutor`` with ``jobs`` workers
  (``-j N``), or inline in this process for ``jobs = 1`` (no start-up cost, and a bake killed with
  SIGKILL leaves no orphaned workers);
* :class:`DaskExecutor` — an existing Dask distributed scheduler (``--scheduler ADDRESS``), or a
  ``distributed.Client`` given directly (tests use a ``LocalCluster``). Workers must see the cache
  folder at the same path (a shared file system), since stages write their files there.

Stage functions are deterministic (fixed seeds, fixed chunking), so the same stage gives the same
bytes wherever it runs; ``tests/scene/test_tasks.py`` checks a Dask bake against a local one.
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import shutil
from pathlib import Path

import numpy as np

from sgbake.errors import EnvironmentError_, UsageError
from sgbake.scene.cache import Cache


# --------------------------------------------------------------------------------------------
# stage functions
# --------------------------------------------------------------------------------------------

def _place(src, folder: Path) -> str:
    """Move a stage's output file into its cache folder, keeping its name (headers may name their
    sidecar files, e.g. an SSDF's ``sgbake:samplesFile``); returns the name."""
    src = Path(src)
    dst = folder / src.name
    if src.resolve() != dst.resolve():
        shutil.move(str(src), str(dst))
    return src.name


def run_lighting(key: str, params: dict, cache_root: str) -> dict:
    """Fit the SG lobes of the environment (no chain: that is :func:`run_prefiltered`)."""
    from sgbake.lighting import bake_environment

    cache = Cache(cache_root)
    hit = cache.lookup(key)
    if hit is not None:
        return hit
    with cache.writing(key) as tmp:
        result = bake_environment(params["env_path"], tmp / "work", lobes=params["lobes"],
                                  max_error=params["max_error"], sharpness=None, levels=0,
                                  rotate=params["rotate"], sanitize=params["sanitize"], write_usd=False)
        shutil.rmtree(tmp / "work", ignore_errors=True)
        errors = getattr(result, "errors", {}) or {}
        # "radiance": the relative L2 radiance error of the fit (sgbake.lighting.metrics.fit_errors).
        fit_error = errors.get("radiance", -1.0) if isinstance(errors, dict) else -1.0
        Cache.commit(tmp, {"kind": "lighting", "key": key, "files": [],
                           "axis": np.asarray(result.axis, np.float64).tolist(),
                           "sharpness": np.asarray(result.sharpness, np.float64).tolist(),
                           "amplitude": np.asarray(result.amplitude, np.float64).tolist(),
                           "fit_error": float(fit_error) if fit_error is not None else -1.0})
    return cache.lookup(key)


def run_prefiltered(key: str, params: dict, cache_root: str) -> dict:
    """Compute and write the prefiltered chain at the planned level sharpness.

    Uses the lighting package's public steps (``load_environment``, ``prefilter``,
    ``write_prefiltered``) with the parameters ``bake_environment`` records, so the file is the one
    ``bake_environment`` would write, without repeating the lobe fit.
    """
    from sgbake.lighting import load_environment, prefilter, write_prefiltered

    cache = Cache(cache_root)
    hit = cache.lookup(key)
    if hit is not None:
        return hit
    with cache.writing(key) as tmp:
        latlong, report = load_environment(params["env_path"], rotate=params["rotate"], sanitize=params["sanitize"])
        chain = prefilter(latlong, list(params["sharpness"]), int(params["base_size"]))
        name = "prefiltered.exr"
        write_prefiltered(tmp / name, chain, source=str(params["env_path"]),
                          parameters={"rotate": float(params["rotate"]), "sanitize": bool(params["sanitize"]),
                                      "base_size": int(params["base_size"]), "methods": chain.methods,
                                      "source_size": list(report.size)})
        Cache.commit(tmp, {"kind": "prefiltered", "key": key, "files": [name], "file": name,
                           "level_sharpness": [float(e) for e in chain.sharpness], "layout": "cube",
                           "base_size": int(params["base_size"])})
    return cache.lookup(key)


def run_brdf(key: str, params: dict, cache_root: str) -> dict:
    """Fit and write the BRDF lobe table of one model."""
    from sgbake.brdf import build_lut, write_lut

    cache = Cache(cache_root)
    hit = cache.lookup(key)
    if hit is not None:
        return hit
    with cache.writing(key) as tmp:
        # workers=1: the stage is already one task of a pool, and a Dask worker is a daemonic
        # process, which may not start a pool of its own.
        lut = build_lut(model=params["model"], lobes=params["lobes"], resolution=tuple(params["resolution"]),
                        workers=1)
        name = f"brdf-{params['model']}.exr"
        write_lut(lut, tmp / name)
        Cache.commit(tmp, {"kind": "brdf", "key": key, "files": [name], "file": name, "model": params["model"],
                           "lobes": int(params["lobes"])})
    return cache.lookup(key)


def run_visibility(key: str, params: dict, meshes: list, cache_root: str, map_chunks=None) -> dict:
    """Bake the SSDF of mesh ``params['index']`` with every mesh occluding (or record ``none``).

    With ``map_chunks`` (see :func:`chunk_mapper`) the samples are split into chunks that run as
    separate tasks: the bake calls this on the driver for large meshes and probe grids.
    """
    cache = Cache(cache_root)
    hit = cache.lookup(key)
    if hit is not None:
        return hit
    with cache.writing(key) as tmp:
        if params["domain"] == "none":
            out = {"kind": "visibility", "key": key, "files": [], "domain": "none",
                   "reason": params.get("reason", "unoccluded")}
        else:
            from sgbake.io.images import read_attributes
            from sgbake.visibility import bake_visibility

            work = tmp / "work"
            work.mkdir()
            (result,) = bake_visibility(meshes, [params["index"]], domain=params["domain"],
                                        resolution=params["resolution"], out_dir=work,
                                        lightmap_size=params.get("lightmap_size"), map_chunks=map_chunks)
            if result.domain == "none" or result.path is None:
                out = {"kind": "visibility", "key": key, "files": [], "domain": "none",
                       "reason": "unoccluded: no ray from the mesh hits any geometry"}
            else:
                main = _place(result.path, tmp)
                files = [main]
                sidecar = None
                if result.samples_path is not None:
                    sidecar = _place(result.samples_path, tmp)
                    files.append(sidecar)
                header = read_attributes(tmp / main)
                out = {"kind": "visibility", "key": key, "files": files, "file": main, "samples_file": sidecar,
                       "domain": result.domain,
                       "samples": int(header.get("sgbake:sampleCount", 0)),
                       "resolution": int(header.get("sgbake:storedResolution", 0)),
                       "reason": f"{result.domain} SSDF", "counts": result.counts}
            shutil.rmtree(work, ignore_errors=True)
        Cache.commit(tmp, out)
    return cache.lookup(key)


def chunk_mapper(executor):
    """``map_chunks(fn, argument_tuples)`` for ``bake_visibility`` on any executor of this module."""
    def map_chunks(fn, args):
        return executor.gather(executor.map(fn, *zip(*args)))
    return map_chunks


# --------------------------------------------------------------------------------------------
# executors
# --------------------------------------------------------------------------------------------

class LocalExecutor:
    """Stages on a local process pool (``jobs > 1``) or inline (``jobs == 1``)."""

    def __init__(self, jobs: int = 1):
        if int(jobs) < 1:
            raise UsageError(f"-j must be at least 1, got {jobs}")
        self.jobs = int(jobs)
        # spawn: a forked child would inherit Embree's and numba's threads in an unknown state.
        self._pool = (concurrent.futures.ProcessPoolExecutor(self.jobs, mp_context=multiprocessing.get_context("spawn"))
                      if self.jobs > 1 else None)

    def submit(self, fn, *args):
        if self._pool is not None:
            return self._pool.submit(fn, *args)
        future = concurrent.futures.Future()
        try:
            future.set_result(fn(*args))
        except BaseException as exc:  # noqa: BLE001  (delivered through the future, as a pool would)
            if isinstance(exc, (KeyboardInterrupt, SystemExit)):
                raise
            future.set_exception(exc)
        return future

    def map(self, fn, *iterables):
        return [self.submit(fn, *args) for args in zip(*iterables)]

    def gather(self, futures):
        return [f.result() for f in futures]

    def as_completed(self, futures):
        return concurrent.futures.as_completed(futures)

    def close(self):
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)

    def describe(self) -> str:
        return f"local, {self.jobs} process(es)" if self._pool else "local, inline"


class DaskExecutor:
    """Stages on a Dask distributed cluster through the same interface."""

    def __init__(self, scheduler=None, client=None):
        try:
            import distributed
        except ImportError:
            raise EnvironmentError_("--scheduler needs Dask distributed: pip install 'sgbake[dist]'") from None
        self._distributed = distributed
        self._own = client is None
        if client is None:
            try:
                client = distributed.Client(scheduler, timeout="10s", set_as_default=False)
            except (OSError, TimeoutError) as exc:
                raise UsageError(f"cannot reach the Dask scheduler at {scheduler!r}: {exc}") from None
        self.client = client
        self.address = scheduler

    def submit(self, fn, *args):
        # pure=False: a stage has side effects (files in the cache) and must run when asked.
        return self.client.submit(fn, *args, pure=False)

    def map(self, fn, *iterables):
        return [self.submit(fn, *args) for args in zip(*iterables)]

    def gather(self, futures):
        return self.client.gather(list(futures))

    def as_completed(self, futures):
        return self._distributed.as_completed(list(futures))

    def close(self):
        if self._own:
            self.client.close()

    def describe(self) -> str:
        address = self.address
        if not address:
            try:
                address = self.client.scheduler_info().get("address")
            except Exception:  # noqa: BLE001  (a description must not fail a finished bake)
                address = "?"
        return f"dask, {address}"


def make_executor(jobs: int = 1, scheduler: str | None = None, client=None):
    """The executor for ``-j N`` / ``--scheduler ADDRESS`` (or an existing Dask ``client``)."""
    if client is not None or scheduler:
        return DaskExecutor(scheduler, client=client)
    return LocalExecutor(jobs)
