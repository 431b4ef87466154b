"""The task interface of a bake: stage functions and the executors that run them.

Every stage is a plain top-level function (picklable, so it runs in another process or on another
machine) that computes into the content-addressed cache (:mod:`sgbake.scene.cache`) and returns
the entry's ``result.json`` as a dict. Executors share one interface, ``submit / map / gather /
as_completed / close``:

* :class:`LocalExecutor` — ``concurrent.futures.ProcessPoolExecutor`` with ``jobs`` workers
  (``-j N``), or inline in this process for ``jobs = 1`` (no start-up cost, and a bake killed with
  SIGKILL leaves no orphaned workers);
* :class:`DaskExecutor` — an existing Dask distributed scheduler (``--scheduler ADDRESS``), or a
  ``distributed.Client`` given directly (tests use a ``LocalCluster``). Workers must run the same
  sgbake and see the environment map and the cache folder at the same paths (a shared file
  system), since stages read and write files there; :mod:`sgbake.scene.cluster` checks both
  before the first stage (docs/cluster.md, docs/decisions/040-cluster-storage.md).

Stage functions are deterministic (fixed seeds, fixed chunking), so the same stage gives the same
bytes wherever it runs; ``tests/scene/test_tasks.py`` checks a Dask bake against a local one.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import logging
import multiprocessing
import shutil
import sys
import time
import uuid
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


def run_lighting(key: str, params, env_path: str, cache_root: str) -> dict:
    """Fit the SG lobes of the environment (no chain: that is :func:`run_prefiltered`).

    ``params`` is a :class:`sgbake.lighting.params.LightingParams`. K: a fixed ``lobes``, the
    ``max_error`` radiance search, or (``pixel``, the bake's default) the errors the runtime
    turns into pixels (:func:`sgbake.lighting.select.select_lobes`). The fit and its errors read
    the map box-reduced to at most :data:`sgbake.lighting.bake.FIT_WIDTH` columns, as ``sgbake
    light`` does (docs/decisions/142-large-maps.md). The entry records ``errors`` and
    ``warnings`` (a missed target), which the bake passes to stderr, ``--json`` and the layer.
    """
    from sgbake.lighting import fit_mixture
    from sgbake.lighting.bake import fit_map, search_warning
    from sgbake.lighting.environment import load_framed
    from sgbake.lighting.metrics import radiance_error

    cache = Cache(cache_root)
    hit = cache.lookup(key)
    if hit is not None:
        return hit
    with cache.writing(key) as tmp:
        framed, _ = load_framed(env_path, params.rotate, params.sanitize, params.frame)
        source, to_world = framed.source()
        work = fit_map(source)
        # the world-frame map of the radiance figure (the same map unless the dome is tilted);
        # the full-size map is then let go before fitting
        world = work if to_world is None else fit_map(framed.world)
        del source, framed
        record, warnings = None, []
        if getattr(params, "pixel", False):
            from sgbake.lighting.select import miss_message, select_lobes

            fit, record = select_lobes(work, gamma_sharpness=params.gamma_sharpness, to_world=to_world)
            warnings = [w for w in (miss_message(record),) if w]
        else:
            lobes, max_error = params.resolved()
            fit = fit_mixture(work, lobes=lobes, max_error=max_error, to_world=to_world)
            warnings = [w for w in (search_warning(fit),) if w]
        # "radiance": the relative L2 radiance error of the world-frame fit on the fitted map's size
        fit_error = radiance_error(world, fit)
        errors = {"radiance": float(fit_error)}
        if record is not None:
            errors.update({k: v for k, v in record["errors"].items()})
        Cache.commit(tmp, {"kind": "lighting", "key": key, "files": [],
                           "axis": np.asarray(fit.axis, np.float64).tolist(),
                           "sharpness": np.asarray(fit.sharpness, np.float64).tolist(),
                           "amplitude": np.asarray(fit.amplitude, np.float64).tolist(),
                           "fit_error": float(fit_error), "errors": errors, "warnings": warnings,
                           "selection": None if record is None else
                           {k: record[k] for k in ("targets", "lobes", "tried", "missed", "gamma_sharpness",
                                                   "fit_seconds", "reference_seconds")}})
    return cache.lookup(key)


def run_prefiltered(key: str, params, env_path: str, cache_root: str) -> dict:
    """Compute and write the prefiltered chain at the planned level sharpness.

    ``params`` is a :class:`sgbake.lighting.params.ChainParams`; the file is the one
    ``sgbake light`` writes for the same levels.
    """
    from sgbake.lighting import prefilter, write_prefiltered
    from sgbake.lighting.environment import load_framed

    cache = Cache(cache_root)
    hit = cache.lookup(key)
    if hit is not None:
        return hit
    with cache.writing(key) as tmp:
        framed, report = load_framed(env_path, params.rotate, params.sanitize, params.frame)
        source, to_world = framed.source()
        chain = prefilter(source, list(params.sharpness), int(params.base_size), to_world=to_world)
        name = "prefiltered.exr"
        header = {"rotate": float(params.rotate), "sanitize": bool(params.sanitize),
                  "base_size": int(params.base_size), "methods": chain.methods, "source_size": list(report.size)}
        if params.frame is not None:  # the dome's rotation and the suns folded in
            header["frame"] = params.frame.key()
        write_prefiltered(tmp / name, chain, source=str(env_path), parameters=header)
        Cache.commit(tmp, {"kind": "prefiltered", "key": key, "files": [name], "file": name,
                           "level_sharpness": [float(e) for e in chain.sharpness], "layout": "cube",
                           "base_size": int(params.base_size)})
    return cache.lookup(key)


def run_brdf(key: str, params, cache_root: str) -> dict:
    """Fit and write the BRDF lobe table of one model (``params``: a
    :class:`sgbake.brdf.params.BrdfTableParams`)."""
    from sgbake.brdf import build_lut, write_lut

    cache = Cache(cache_root)
    hit = cache.lookup(key)
    if hit is not None:
        return hit
    with cache.writing(key) as tmp:
        # workers=1: the stage is already one task of a pool, and a Dask worker is a daemonic
        # process, which may not start a pool of its own.
        lut = build_lut(model=params.model, lobes=params.lobes, resolution=tuple(params.resolution),
                        variant=params.variant, workers=1)
        name = f"brdf-{params.model}.exr"
        write_lut(lut, tmp / name)
        Cache.commit(tmp, {"kind": "brdf", "key": key, "files": [name], "file": name, "model": params.model,
                           "lobes": int(params.lobes)})
    return cache.lookup(key)


def run_visibility(key: str, params, index: int, meshes: list, cache_root: str, map_chunks=None,
                   reason: str = "unoccluded", box=None) -> dict:
    """Bake the SSDF of mesh ``index`` with every mesh occluding (or record domain ``none``,
    with ``reason``); a probe volume spans ``box`` (2, 3) when given, else the meshes' bounds.

    ``params`` is a :class:`sgbake.visibility.params.SsdfParams`. With ``map_chunks`` (see
    :func:`chunk_mapper`) the samples are split into chunks that run as separate tasks: the bake
    calls this on the driver for large meshes and probe grids.
    """
    cache = Cache(cache_root)
    hit = cache.lookup(key)
    if hit is not None:
        return hit
    with cache.writing(key) as tmp:
        if params.domain == "none":
            out = {"kind": "visibility", "key": key, "files": [], "domain": "none", "reason": reason}
        else:
            out = _bake_ssdf_into(tmp, key, params, index, meshes, map_chunks, box)
        Cache.commit(tmp, out)
    return cache.lookup(key)


def run_visibility_batch(stages: list, meshes: list, cache_root: str) -> list:
    """Bake several visibility stages of one scene in one task: ``stages`` is a list of
    ``(key, params, index)`` (vertex or texel domain, world space, all tracing ``meshes``). The
    occluder scene (every mesh cleaned, one Embree BVH) is built once for all of them instead of
    once per stage, which for many small meshes is most of a stage's time (measured: 0.24 s per
    extra eight-vertex box, the build growing with the scene; decision 006). Each stage still gets its own
    cache entry, with the bytes :func:`run_visibility` writes for it. Returns the entries'
    ``result.json`` in the order of ``stages``."""
    cache = Cache(cache_root)
    todo = [(key, params, index) for key, params, index in stages if cache.lookup(key) is None]
    if todo:
        from sgbake.scene.cluster import occluder_scene
        from sgbake.visibility import SPOT_CHECK_LOBES

        scene = occluder_scene(meshes)  # one build for every task of the scene in this process
        # The spot check's lobes spread over the task (at least one a stage), not 64 a stage:
        # on a 10^2 lightmap its 64 x 1024 reference rays were half as many as the stage's own
        # and 35 ms of a box's ~150 ms (profiled, 128 boxes, load 7). The assets are the same.
        spot = max(1, SPOT_CHECK_LOBES // len(todo))
        for key, params, index in todo:
            if cache.lookup(key) is not None:  # two stages of the batch with one key
                continue
            with cache.writing(key) as tmp:
                Cache.commit(tmp, _bake_ssdf_into(tmp, key, params, index, meshes, None, scene=scene,
                                                  spot_lobes=spot))
    return [cache.lookup(key) for key, _, _ in stages]


def run_visibility_atlas(stages: list, meshes: list, cache_root: str) -> list:
    """Bake the texel stages of several small meshes (``stages``: ``(key, params, index)``, one
    :class:`~sgbake.visibility.params.SsdfParams` for all, world space, all tracing ``meshes``)
    into one shared lightmap atlas (:func:`sgbake.visibility.atlas.bake_texel_atlas`): one EXR, one
    samples file and one spot check for the task instead of one of each per mesh (decision 191's
    profile: most of a small mesh's time was per file). The atlas is a cache entry of its own,
    keyed by its members' keys in order (:func:`atlas_key`); each stage's entry holds no file and
    names the atlas and its ``region`` (:meth:`sgbake.scene.cache.Cache.lookup` finds no stage
    whose atlas is gone). Returns the stages' ``result.json`` in the order of ``stages``."""
    from sgbake.scene.cache import atlas_key

    cache = Cache(cache_root)
    todo, seen = [], set()
    for key, params, index in stages:
        if cache.lookup(key) is None and key not in seen:
            seen.add(key)
            todo.append((key, params, index))
    if todo:
        from sgbake.scene.cluster import occluder_scene
        from sgbake.visibility import SPOT_CHECK_LOBES, BakeSettings
        from sgbake.visibility.atlas import bake_texel_atlas

        params = todo[0][1]
        scene = occluder_scene(meshes)  # one build for every task of the scene in this process
        settings = BakeSettings.checked(params.resolution, params.stored_resolution, params.quantization,
                                        spot_lobes=SPOT_CHECK_LOBES)
        shared = atlas_key([key for key, _, _ in todo])
        with cache.writing(shared) as tmp:
            work = tmp / "work"
            work.mkdir()
            result, regions = bake_texel_atlas(scene, [index for _, _, index in todo], settings, work,
                                               params.lightmap_size)
            entry = _atlas_entry(tmp, shared, result, [key for key, _, _ in todo])
            shutil.rmtree(work, ignore_errors=True)
            Cache.commit(tmp, entry)
        for (key, _, _), region in zip(todo, regions):
            with cache.writing(key) as tmp:
                Cache.commit(tmp, _member_entry(key, cache.lookup(shared), region, len(todo)))
    return [cache.lookup(key) for key, _, _ in stages]


def _atlas_entry(tmp: Path, key: str, result, members: list) -> dict:
    """The ``result.json`` of a shared atlas's cache entry (its files placed in ``tmp``)."""
    from sgbake.io.images import read_attributes

    if result.domain == "none" or result.path is None:
        return {"kind": "visibility-atlas", "key": key, "files": [], "domain": "none", "members": members}
    main, sidecar = _place(result.path, tmp), _place(result.samples_path, tmp)
    header = read_attributes(tmp / main)
    return {"kind": "visibility-atlas", "key": key, "files": [main, sidecar], "file": main, "samples_file": sidecar,
            "domain": "texel", "samples": int(header.get("sgbake:sampleCount", 0)),
            "resolution": int(header.get("sgbake:storedResolution", 0)), "members": members,
            "counts": result.counts, "spot_check": dict(result.errors or {})}


def _member_entry(key: str, atlas: dict, region: int, count: int) -> dict:
    """One stage's ``result.json`` in a shared atlas: no file of its own, the atlas and its region."""
    if region < 0:
        return {"kind": "visibility", "key": key, "files": [], "domain": "none",
                "reason": "unoccluded: no ray from the mesh hits any geometry"}
    return {"kind": "visibility", "key": key, "files": [], "atlas": atlas["key"], "region": int(region),
            "file": atlas["file"], "samples_file": atlas["samples_file"], "domain": "texel",
            "samples": atlas["samples"], "resolution": atlas["resolution"],
            "reason": f"texel SSDF, region {region} of a lightmap atlas shared by {count} small meshes",
            "spot_check": atlas.get("spot_check", {})}


def _bake_one(scene, params, index: int, work: Path, spot_lobes=None):
    """One texel or vertex target on a prebuilt :class:`sgbake.visibility.OccluderScene`, with the
    settings :func:`sgbake.visibility.bake_visibility` checks for the same record (``spot_lobes``:
    the spot check's lobes, default :data:`sgbake.visibility.SPOT_CHECK_LOBES`)."""
    from sgbake.visibility import SPOT_CHECK_LOBES, BakeSettings, bake_texel, bake_vertex

    settings = BakeSettings.checked(params.resolution, params.stored_resolution, params.quantization,
                                    spot_lobes=SPOT_CHECK_LOBES if spot_lobes is None else int(spot_lobes))
    if params.domain == "texel":
        return bake_texel(scene, index, settings, work, params.lightmap_size)
    return bake_vertex(scene, index, settings, work)


def _bake_ssdf_into(tmp: Path, key: str, params, index: int, meshes: list, map_chunks, box=None,
                    scene=None, spot_lobes=None) -> dict:
    """Bake one SSDF stage's files into the cache's temporary folder; its ``result.json``. With
    ``scene`` (an :class:`sgbake.visibility.OccluderScene` of ``meshes``) the stage traces it
    instead of building its own."""
    from sgbake.io.images import read_attributes
    from sgbake.visibility import bake_visibility

    work = tmp / "work"
    work.mkdir()
    try:
        if scene is not None:
            result = _bake_one(scene, params, index, work, spot_lobes)
        else:
            (result,) = bake_visibility(meshes, [index], domain=params.domain, resolution=params.resolution,
                                        stored_resolution=params.stored_resolution,
                                        quantization=params.quantization, out_dir=work,
                                        lightmap_size=params.lightmap_size, map_chunks=map_chunks,
                                        volume_box=box)
        if result.domain == "none" or result.path is None:
            return {"kind": "visibility", "key": key, "files": [], "domain": "none",
                    "reason": "unoccluded: no ray from the mesh hits any geometry"}
        main = _place(result.path, tmp)
        files = [main]
        sidecar = None
        if result.samples_path is not None:
            sidecar = _place(result.samples_path, tmp)
            files.append(sidecar)
        header = read_attributes(tmp / main)
        return {"kind": "visibility", "key": key, "files": files, "file": main, "samples_file": sidecar,
                "domain": result.domain, "samples": int(header.get("sgbake:sampleCount", 0)),
                "resolution": int(header.get("sgbake:storedResolution", 0)),
                "reason": f"{result.domain} SSDF", "counts": result.counts,
                "spot_check": dict(result.errors or {})}
    finally:
        shutil.rmtree(work, ignore_errors=True)


def run_occluders(key: str, params, mesh, cache_root: str, skinning=None) -> dict:
    """Fit the occluder spheres of one dynamic mesh, given in its local frame (``params``: a
    :class:`sgbake.occluders.params.SphereFitParams`); the spheres and the fit's visibility
    error go into ``result.json`` (they are USD attributes, no file). A skinned mesh
    (``skinning``: :class:`sgbake.scene.skin.Skinning`) comes in its bind pose, and each sphere
    is given the joint it follows (:func:`sgbake.scene.skin.sphere_joints`)."""
    from sgbake.occluders.fit import fit_spheres

    cache = Cache(cache_root)
    hit = cache.lookup(key)
    if hit is not None:
        return hit
    with cache.writing(key) as tmp:
        fitted = fit_spheres(mesh, params, evaluate=True)
        report = fitted.report
        spheres = np.asarray(fitted.spheres, np.float64)
        result = {"kind": "occluders", "key": key, "files": [], "method": fitted.method,
                  "spheres": spheres.tolist(),
                  "fit_error": float(report.get("visibility_error_mean", -1.0)),
                  "fit_error_p95": float(report.get("visibility_error_p95", -1.0))}
        if skinning is not None:
            from sgbake.scene.skin import sphere_joints

            result["joints"] = [int(j) for j in sphere_joints(spheres, skinning)]
        Cache.commit(tmp, result)
    return cache.lookup(key)


def chunk_mapper(executor):
    """``map_chunks(fn, argument_tuples)`` for ``bake_visibility`` on any executor of this module.

    SSDF chunks (:func:`sgbake.visibility.ssdf_chunk`) run as
    :func:`sgbake.scene.cluster.ssdf_chunk_shared_scene`: the same ``trace.bake_ssdf`` call, with
    the ray scene built once per worker process instead of once per chunk (on a 1.3 M-triangle
    mesh the two BVH builds take about 5 s on one core, more than tracing a chunk). Results come
    back in chunk order whichever worker ran which chunk, so the merged asset is the same bytes
    for any number of workers (tests/scene/test_cluster.py, benchmarks/cluster.py).
    """
    from sgbake.scene import cluster
    from sgbake.visibility import ssdf_chunk

    def map_chunks(fn, args):
        args = [tuple(a) for a in args]
        if fn is ssdf_chunk and args and all(a[0] is args[0][0] for a in args):
            key = cluster.scene_key(args[0][0])
            fn, args = cluster.ssdf_chunk_shared_scene, [(key, *a) for a in args]
        return executor.map_chunks(fn, args)
    return map_chunks


# --------------------------------------------------------------------------------------------
# executors
# --------------------------------------------------------------------------------------------

def portable(fn, *args):
    """``fn(*args)`` in a worker process, with an error that can travel back to the driver: an
    exception that does not pickle (nlopt's errors carry a SWIG object) would otherwise reach the
    user as "cannot pickle 'SwigPyObject'" instead of what went wrong; it is re-raised as a
    ``RuntimeError`` naming its type and message, outside the handler, so that it carries no
    ``__context__`` (tblib, which Dask installs, pickles the chain too)."""
    try:
        return fn(*args)
    except Exception as exc:  # noqa: BLE001  (re-raised as itself when it pickles)
        if _pickles(exc):
            raise
        message = f"{type(exc).__module__}.{type(exc).__name__} in {getattr(fn, '__name__', 'a stage')}: {exc}"
    raise RuntimeError(message)


def _pickles(exc) -> bool:
    import pickle

    try:
        pickle.dumps(exc)
    except Exception:  # noqa: BLE001
        return False
    return True


def _ignore_interrupts():
    """Pool worker initializer: SIGINT is the parent's to handle (see :class:`LocalExecutor`).
    The worker was spawned with SIGINT blocked (:func:`_interrupts_held`), so a Ctrl-C during
    its start-up (importing pxr) stays pending; ignored now, and unblocked, it is dropped."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


@contextlib.contextmanager
def _interrupts_held():
    """SIGINT blocked in this thread while the pool may spawn a worker: the child inherits the
    mask across exec, and this process gets a pending Ctrl-C as soon as the block ends."""
    import signal

    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


class LocalExecutor:
    """Stages on a local process pool (``jobs > 1``) or inline (``jobs == 1``)."""

    def __init__(self, jobs: int = 1):
        if int(jobs) < 1:
            raise UsageError(f"-j must be at least 1, got {jobs}")
        self.jobs = int(jobs)
        # spawn: a forked child would inherit Embree's and numba's threads in an unknown state.
        # Workers ignore SIGINT: Ctrl-C reaches the whole process group, and the parent alone
        # decides (it stops the pool in close(), so no worker prints a KeyboardInterrupt trace).
        self._pool = (concurrent.futures.ProcessPoolExecutor(self.jobs, mp_context=multiprocessing.get_context("spawn"),
                                                             initializer=_ignore_interrupts)
                      if self.jobs > 1 else None)

    def prepare(self, cache_root, inputs):
        """Nothing to check: every stage runs on this machine, under this sgbake."""

    def submit(self, fn, *args):
        if self._pool is not None:
            with _interrupts_held():  # a worker spawned here starts with SIGINT held back
                return self._pool.submit(portable, fn, *args)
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

    def map_chunks(self, fn, args):
        """``[fn(*a) for a in args]`` over the pool (or inline), in order."""
        return self.gather(self.map(fn, *zip(*args)))

    def gather(self, futures):
        return [f.result() for f in futures]

    def as_completed(self, futures):
        return concurrent.futures.as_completed(futures)

    def cancel(self, futures):
        for f in futures:
            f.cancel()

    def explain(self, exc, stage, pending, finished):
        """Local failures need no translation: the stage's own error is the message."""
        return None

    def close(self):
        if self._pool is not None:
            if isinstance(sys.exc_info()[1], KeyboardInterrupt):
                # interrupted: stop now rather than wait for the running stages (their outputs
                # are under temporary names and are discarded on the next bake)
                for process in list(getattr(self._pool, "_processes", {}).values()):
                    process.terminate()
            self._pool.shutdown(wait=True, cancel_futures=True)
        from sgbake.scene.cluster import forget_scenes

        forget_scenes()

    def describe(self) -> str:
        return f"local, {self.jobs} process(es)" if self._pool else "local, inline"


class DaskExecutor:
    """Stages on a Dask distributed cluster through the same interface.

    Every task runs under :func:`sgbake.scene.cluster.guarded` (the same sgbake as this process,
    the shared cache folder), and :meth:`prepare` checks every worker before the first stage is
    submitted. Completion is watched on this executor's own client, never a default client
    (``--scheduler`` makes none; ``distributed.as_completed`` would look for one): every
    :data:`~sgbake.scene.cluster.POLL_S` it looks at the futures and at the connection. A
    scheduler that goes away cancels every future at once (``distributed.Client`` does so when
    the connection drops; a host that vanishes without closing it is noticed within
    ``distributed.comm.timeouts.tcp``, 30 s by default), and the bake stops with one line naming
    the stages that were running.
    """

    def __init__(self, scheduler=None, client=None):
        try:
            import distributed
        except ImportError:
            raise EnvironmentError_("--scheduler needs Dask distributed: pip install 'sgbake[dist]'") from None
        from sgbake.scene import cluster

        self._distributed = distributed
        self._cluster = cluster
        self._own = client is None
        self._expect = None
        if client is None:
            timeout = cluster.CONNECT_TIMEOUT_S
            try:
                client = distributed.Client(scheduler, timeout=f"{timeout:g}s", set_as_default=False)
            except (OSError, TimeoutError) as exc:
                raise EnvironmentError_(f"cannot reach the Dask scheduler at {scheduler} within {timeout:g} s: "
                                        f"{' '.join(str(exc).split())}") from None
            except (ValueError, TypeError) as exc:
                raise UsageError(f"--scheduler {scheduler!r} is not a Dask scheduler address "
                                 f"(tcp://HOST:PORT): {exc}") from None
        self.client = client
        self.address = scheduler or client.scheduler.address
        # A command's errors are one line: the client's own log (reconnect attempts, connection
        # tracebacks when the scheduler goes away) is kept quiet while this executor owns it.
        self._quieted = {}
        if self._own:
            # distributed's logging config gives "distributed" and several of its children
            # (distributed.client, ...) their own stderr handlers: raise each handler to CRITICAL.
            names = ["distributed", *(n for n in logging.root.manager.loggerDict if n.startswith("distributed."))]
            for name in names:
                for handler in logging.getLogger(name).handlers:
                    self._quieted.setdefault(handler, handler.level)
                    handler.setLevel(logging.CRITICAL)

    def prepare(self, cache_root, inputs):
        """Check every worker (:func:`sgbake.scene.cluster.preflight`); tasks check again."""
        self._expect = self._cluster.preflight(self.client, cache_root, inputs)

    def submit(self, fn, *args):
        # pure=False: a stage has side effects (files in the cache) and must run when asked; the
        # key keeps the stage function's name for the dashboard.
        return self.client.submit(self._cluster.guarded, self._expect, fn, *args, pure=False,
                                  key=f"{getattr(fn, '__name__', 'task')}-{uuid.uuid4().hex}")

    def map(self, fn, *iterables):
        return [self.submit(fn, *args) for args in zip(*iterables)]

    def map_chunks(self, fn, args):
        """``[fn(*a) for a in args]`` on the cluster, in order. An argument shared by every chunk
        (the same object: the scene's meshes) is scattered to every worker once instead of being
        sent with each chunk (63 MB per chunk for a 1.3 M-triangle mesh)."""
        shared = {}
        if len(args) > 1:
            for j, value in enumerate(args[0]):
                if not isinstance(value, (bool, int, float, str, bytes, type(None))) and all(a[j] is value for a in args):
                    (shared[j],) = self.client.scatter([value], broadcast=True, hash=False)
        futures = [self.submit(fn, *(shared.get(j, v) for j, v in enumerate(a))) for a in args]
        try:
            return self.gather(futures)
        except BaseException:
            self.cancel(futures)
            raise
        finally:
            for f in shared.values():
                f.release()

    def gather(self, futures):
        """The results in the order of ``futures``, each fetched as soon as it is done, so that the
        transfers overlap the remaining work (a vertex SSDF chunk at R = 16 returns 16.8 MB)."""
        futures = list(futures)
        position = {id(f): i for i, f in enumerate(futures)}
        results = [None] * len(futures)
        for f in self.as_completed(futures):
            results[position[id(f)]] = f.result()
        return results

    def as_completed(self, futures):
        """Yield each future as it finishes (in submission order among those finished together)."""
        pending = list(futures)
        while pending:
            states = [(f, f.done()) for f in pending]
            pending = [f for f, done in states if not done]
            finished = [f for f, done in states if done]
            yield from finished
            if not finished:
                if self.client.status in ("closing", "closed"):
                    raise self._cluster.SchedulerLost(f"lost the Dask scheduler at {self.address}")
                time.sleep(self._cluster.POLL_S)

    def cancel(self, futures):
        if self.client.status == "running":
            with contextlib.suppress(Exception):  # best effort: the bake is failing already
                self.client.cancel(list(futures), force=True)

    def explain(self, exc, stage, pending, finished):
        """A one-line :class:`EnvironmentError_` for a failure of the cluster (not of a stage's
        own work) while ``stage`` was awaited, or None (the caller re-raises ``exc``).

        A connection error while the client still says it is connected waits up to
        :data:`sgbake.scene.cluster.LOST_GRACE_S` for the client to notice a lost scheduler: with the
        scheduler's process group killed, fetching a finished result from a worker can fail first
        (a ``ConnectionResetError`` from the worker's pool), before the client's own connection to
        the scheduler closes; that is the scheduler lost, not the stage failing."""
        connected = self.client.status == "running"
        if connected and isinstance(exc, OSError):
            deadline = time.monotonic() + self._cluster.LOST_GRACE_S
            while self.client.status == "running" and time.monotonic() < deadline:
                time.sleep(self._cluster.POLL_S)
            connected = self.client.status == "running"
        return self._cluster.explain(exc, self.address, stage, pending, finished, connected=connected)

    def close(self):
        self._cluster.remove_token(self._expect)
        if self.client.status == "running":
            with contextlib.suppress(Exception):
                self.client.run(self._cluster.forget_scenes, on_error="return")
        if self._own:
            with contextlib.suppress(Exception):  # a client whose scheduler is gone closes with noise
                self.client.close(timeout=self._cluster.CONNECT_TIMEOUT_S)
            for handler, level in self._quieted.items():
                handler.setLevel(level)

    def describe(self) -> str:
        return f"dask, {self.address}"


def make_executor(jobs: int = 1, scheduler: str | None = None, client=None):
    """The executor for ``-j N`` / ``--scheduler ADDRESS`` (or an existing Dask ``client``)."""
    if client is not None or scheduler:
        return DaskExecutor(scheduler, client=client)
    return LocalExecutor(jobs)
