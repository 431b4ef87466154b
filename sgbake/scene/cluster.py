"""What a bake on a Dask cluster checks, and the helpers its workers run.

A bake with ``--scheduler ADDRESS`` (:class:`sgbake.scene.tasks.DaskExecutor`) relies on three
things of every worker, and checks each before the first stage is submitted (``preflight``):

* **the same sgbake** — ``sgbake.__version__``, ``sgbake.FORMAT_VERSION`` and the cache's
  ``STAGE_VERSIONS``, read inside the worker (``client.run``), so a worker with another release
  (or a checkout whose stages changed) is refused with one line naming it; stage keys include these
  versions, so a mismatched worker would write entries under keys it did not compute;
* **shared storage at the same paths** — stages read the environment map and write their cache
  entries under the driver's absolute paths (docs/decisions/040-cluster-storage.md): the driver
  writes a token file into the cache folder and every worker must read it back and be able to
  write beside it, and must see the scene's environment map;
* **at least one worker** within :data:`CONNECT_TIMEOUT_S`.

Workers that join later (an adaptive SLURM or Kubernetes cluster) get the same checks inside every
task (:func:`guarded`), at the cost of one small file read per worker process.

:class:`LoopbackCluster` starts a real scheduler and real workers (``dask scheduler``,
``dask worker``) as their own process groups on 127.0.0.1: the local cluster of docs/cluster.md,
the cluster tests and ``benchmarks/cluster.py``.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import secrets
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from sgbake import FORMAT_VERSION, __version__
from sgbake.errors import EnvironmentError_

#: Seconds to connect to the scheduler, and to wait for its first worker.
CONNECT_TIMEOUT_S = 10.0
#: How often the completion loop looks at its futures and at the scheduler connection (s).
POLL_S = 0.1
#: Seconds a connection error waits for the client to notice that its scheduler is gone before it
#: counts as the stage's own failure (:meth:`sgbake.scene.tasks.DaskExecutor.explain`).
LOST_GRACE_S = 3.0
#: Prefix of the token file each cluster bake writes into the cache folder for the storage check
#: (one file per bake, ``<prefix><token>``: bakes sharing a cache do not overwrite each other's).
TOKEN_PREFIX = ".cluster-token-"


class SchedulerLost(EnvironmentError_):
    """The client's connection to the scheduler closed while a bake waited on it."""


def explain(exc, address, stage, pending, finished: int, connected: bool = True):
    """A one-line :class:`EnvironmentError_` for a cluster failure while ``stage`` was awaited,
    or None when ``exc`` is a stage's own error (the caller re-raises it as it is).

    ``pending``: the stages not finished; ``finished``: how many finished (their cache entries
    are complete, so a rerun reuses them: :mod:`sgbake.scene.cache`).
    """
    from concurrent.futures import CancelledError

    from distributed import KilledWorker

    from sgbake.errors import SgbakeError

    rerun = (f"; {finished} finished stage(s) are cached and a rerun reuses them" if finished
             else "; a rerun starts again")
    # Without the scheduler, futures are cancelled and fetching a finished result from its worker
    # fails (CommClosedError is an OSError): both mean the connection, not the stage, failed.
    if isinstance(exc, SchedulerLost) or (isinstance(exc, (CancelledError, OSError)) and not connected):
        waiting = ", ".join(pending[:4]) + (f" and {len(pending) - 4} more" if len(pending) > 4 else "")
        return EnvironmentError_(f"lost the Dask scheduler at {address} while waiting for {waiting or stage}; "
                                 f"nothing was published{rerun}")
    if isinstance(exc, SgbakeError):
        return None
    if isinstance(exc, KilledWorker):
        return EnvironmentError_(f"stage {stage} failed: every Dask worker that ran it died "
                                 f"({exc.allowed_failures + 1} attempt(s), the last on {getattr(exc.last_worker, 'address', exc.last_worker)}); "
                                 f"nothing was published{rerun}")
    if isinstance(exc, CancelledError):
        return EnvironmentError_(f"stage {stage} was cancelled on the Dask cluster at {address}: "
                                 f"{' '.join(str(exc).split())}; nothing was published{rerun}")
    if isinstance(exc, ImportError) and "sgbake" in str(exc):
        return EnvironmentError_(f"stage {stage}: a Dask worker cannot import sgbake ({exc}): install the same "
                                 f"sgbake {__version__} on every worker (docs/cluster.md)")
    return None


def _source_hash() -> str:
    """sha256 over sgbake's Python files (relative path and bytes), read when this module is
    imported: with ``SGBAKE_CACHE_CODE_HASH=1`` (developers editing stages between bakes, see
    :func:`sgbake.scene.cache.stage_key`) a worker whose checkout differs is refused as well."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for f in sorted(root.rglob("*.py")):
        h.update(str(f.relative_to(root)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()


_SOURCE_HASH = _source_hash() if os.environ.get("SGBAKE_CACHE_CODE_HASH", "") not in ("", "0") else None


def identity() -> dict:
    """What must match between the driver and a worker: sgbake's version, the asset format
    version and the stage versions of the cache keys (and the source, see :func:`_source_hash`)."""
    from sgbake.scene.cache import STAGE_VERSIONS

    out = {"sgbake": __version__, "format": int(FORMAT_VERSION), "stages": dict(STAGE_VERSIONS)}
    if _SOURCE_HASH is not None:
        out["code"] = _SOURCE_HASH[:16]
    return out


def _describe(ident, other) -> str:
    """``sgbake 0.1.0 (format 1)``, with the stage versions or the source hash where only they differ."""
    text = f"sgbake {ident.get('sgbake')} (format {ident.get('format')}"
    for field in ("stages", "code"):
        if ident.get(field) != other.get(field):
            text += f", {field} {ident.get(field)}"
    return text + ")"


def _mismatch(worker: str, theirs: dict, ours: dict) -> str:
    return (f"Dask worker {worker} runs {_describe(theirs, ours)}, this bake {_describe(ours, theirs)}: "
            f"install the same sgbake on every worker (docs/cluster.md)")


def _worker_address() -> str:
    try:
        from distributed import get_worker

        return get_worker().address
    except (ImportError, ValueError):
        return f"pid {os.getpid()} on {socket.gethostname()}"


def worker_report(cache_root: str | None, token: str | None, inputs) -> dict:
    """Run on a worker (``client.run``): its identity and what it sees of the shared storage."""
    out = {"identity": identity(), "host": socket.gethostname(), "problems": []}
    if cache_root is not None and token is not None:
        out["problems"] += _storage_problems(cache_root, token)
    for path in inputs or ():
        if not os.path.isfile(path):
            out["problems"].append(f"cannot see the input {path}")
    return out


def _storage_problems(cache_root: str, token: str) -> list:
    path = Path(cache_root) / f"{TOKEN_PREFIX}{token}"
    try:
        seen = path.read_text()
    except OSError:
        return [f"cannot read {path} (the cache folder is not shared at the same path)"]
    if seen != token:
        return [f"{path} holds other bytes than the driver wrote (the cache path names another folder here)"]
    probe = Path(cache_root) / f".probe-{socket.gethostname()}-{os.getpid()}-{secrets.token_hex(4)}"
    try:
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        return [f"cannot write in the cache folder {cache_root}: {exc.strerror}"]
    return []


def storage_message(worker: str, problems) -> str:
    return (f"Dask worker {worker} {'; '.join(problems)}: a cluster bake needs the scene's files and "
            f"the cache folder on storage every worker mounts at the same path (docs/cluster.md)")


def write_token(cache_root) -> str:
    """Write a fresh token file into the cache folder (atomically); returns the token."""
    from sgbake.io.atomic import write_text

    root = Path(cache_root)
    root.mkdir(parents=True, exist_ok=True)
    token = secrets.token_hex(16)
    write_text(root / f"{TOKEN_PREFIX}{token}", token)
    return token


def remove_token(expect: dict | None):
    """Remove the token file of :func:`preflight`'s ``expect`` (at the end of the bake)."""
    if expect and expect.get("token") and expect.get("cache_root"):
        with contextlib.suppress(OSError):
            (Path(expect["cache_root"]) / f"{TOKEN_PREFIX}{expect['token']}").unlink()


def preflight(client, cache_root, inputs, timeout_s: float = CONNECT_TIMEOUT_S) -> dict:
    """Check every worker of ``client``'s cluster before a bake submits anything.

    Returns the expectation that :func:`guarded` checks again inside each task. Raises
    :class:`EnvironmentError_` (one line, naming the worker) when the cluster has no worker within
    ``timeout_s``, a worker cannot import sgbake, runs another sgbake, or does not see the
    shared storage.
    """
    address = client.scheduler.address
    try:
        client.wait_for_workers(1, timeout=timeout_s)
    except (TimeoutError, OSError):
        raise EnvironmentError_(f"the Dask scheduler at {address} has no workers (waited {timeout_s:g} s)") from None
    ours = identity()
    token = write_token(cache_root) if cache_root is not None else None
    inputs = [str(p) for p in inputs or ()]
    replies = client.run(worker_report, None if cache_root is None else str(cache_root), token, inputs,
                         on_error="return")
    for worker, reply in sorted(replies.items()):
        if isinstance(reply, BaseException):
            if isinstance(reply, ImportError):
                installed = _installed_version(client, worker)
                raise EnvironmentError_(f"Dask worker {worker} cannot run sgbake {__version__} "
                                        f"({type(reply).__name__}: {reply}; installed there: {installed}): "
                                        f"install the same sgbake on every worker (docs/cluster.md)")
            raise EnvironmentError_(f"Dask worker {worker} failed the cluster check: {type(reply).__name__}: {reply}")
        if reply["identity"] != ours:
            raise EnvironmentError_(_mismatch(worker, reply["identity"], ours))
        if reply["problems"]:
            raise EnvironmentError_(storage_message(f"{worker} ({reply['host']})", reply["problems"]))
    return {"identity": ours, "cache_root": None if cache_root is None else str(cache_root), "token": token}


def _installed_version(client, worker) -> str:
    with contextlib.suppress(Exception):
        versions = client.get_versions(packages=["sgbake"])
        return str(versions["workers"][worker]["packages"].get("sgbake"))
    return "unknown"


#: Tokens this process has already checked (one file read per worker process and bake).
_CHECKED = set()
_CHECKED_LOCK = threading.Lock()


def guarded(expect: dict | None, fn, *args):
    """Run ``fn(*args)`` on a worker after checking it against the driver's ``expect``
    (:func:`preflight`'s return): the same identity, and (for stages that use the cache) the
    cache folder's token. The result travels back unchanged, and so does any error that pickles
    (one that does not is renamed, :func:`sgbake.scene.tasks.portable`)."""
    if expect is not None:
        ours = identity()
        if expect["identity"] != ours:
            # The driver's view first: the message reads as it does from the preflight check.
            raise EnvironmentError_(_mismatch(_worker_address(), ours, expect["identity"]))
        token, root = expect.get("token"), expect.get("cache_root")
        if token is not None and root is not None and token not in _CHECKED:
            problems = _storage_problems(root, token)
            if problems:
                raise EnvironmentError_(storage_message(_worker_address(), problems))
            with _CHECKED_LOCK:
                _CHECKED.add(token)
    from sgbake.scene.tasks import portable

    return portable(fn, *args)


# --------------------------------------------------------------------------------------------
# chunk tasks that keep their ray scene
# --------------------------------------------------------------------------------------------

_SCENES: dict = {}
_SCENES_LOCK = threading.Lock()


def scene_key(meshes) -> str:
    """Content key of a list of meshes (the ray scene a chunk task needs)."""
    from sgbake.scene.cache import hash_arrays

    return hash_arrays(*[a for m in meshes for a in (m.positions, m.faces)])


def ray_scene(key: str, meshes):
    """This process's ray scene of ``meshes`` (built once per key; only the newest is kept, so a
    worker holds at most one scene's BVHs). Building the Embree BVH and the packet BVH of a
    1.3 M-triangle mesh takes about 5 s on one core, longer than tracing one chunk of 16384
    samples at R = 16: one build per worker instead of one per chunk."""
    with _SCENES_LOCK:
        scene = _SCENES.get(key)
        if scene is None:
            from sgbake.visibility.rays import RayScene

            _SCENES.clear()
            scene = RayScene(meshes)
            scene.packets  # noqa: B018  (build the packet BVH under the lock, once)
            _SCENES[key] = scene
    return scene


#: This process's newest occluder scene (:func:`occluder_scene`), by content key.
_OCCLUDERS: dict = {}


def occluder_scene(meshes):
    """This process's :class:`sgbake.visibility.OccluderScene` of ``meshes``, built once per
    content (each mesh's name, source, positions, faces, normals and UVs: everything the scene
    and a texel bake read from it; only the newest is kept). The tasks of a scene of many small
    meshes trace one occluder scene: cleaning the 257 meshes of the 256-box field and building
    their BVH took 1.5 s a task (profiled at load 12), once for the planner's occlusion pretest
    and once for each task of 64 meshes, so the builds grew as the square of the mesh count."""
    from sgbake.scene.cache import hash_bytes, hash_mesh

    key = hash_bytes("|".join(f"{m.name}:{m.source}:{hash_mesh(m)}" for m in meshes).encode())
    with _SCENES_LOCK:
        scene = _OCCLUDERS.get(key)
        if scene is None:
            from sgbake.visibility import OccluderScene

            _OCCLUDERS.clear()
            scene = OccluderScene.build(meshes)
            _OCCLUDERS[key] = scene
    return scene


def forget_scenes():
    """Drop this process's kept ray and occluder scenes (an executor calls this on its workers
    at the end)."""
    with _SCENES_LOCK:
        _SCENES.clear()
        _OCCLUDERS.clear()


def ssdf_chunk_shared_scene(key: str, meshes, positions, normals, resolution: int, stored_resolution: int,
                            max_distance: float):
    """:func:`sgbake.visibility.ssdf_chunk` with the ray scene kept between the chunks of one
    stage (:func:`ray_scene`); the same call of ``trace.bake_ssdf``, so the same bytes."""
    from sgbake.visibility.trace import bake_ssdf

    return bake_ssdf(ray_scene(key, meshes), positions, normals, resolution, stored_resolution,
                     max_distance=max_distance)


# --------------------------------------------------------------------------------------------
# a real cluster on this machine
# --------------------------------------------------------------------------------------------

def _dask_command() -> list:
    """The ``dask`` command of this interpreter's environment."""
    script = Path(sys.executable).with_name("dask")
    return [str(script)] if script.is_file() else [sys.executable, "-m", "dask"]


def _stop(proc, grace_s: float = 5.0):
    """Stop a process and its process group: SIGTERM, then SIGKILL after ``grace_s``."""
    if proc is None or proc.poll() is not None:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            if proc is not None:
                os.killpg(proc.pid, signal.SIGKILL)  # children a finished leader left behind
        return
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, signal.SIGTERM)
    try:
        proc.wait(grace_s)
    except subprocess.TimeoutExpired:
        pass
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, signal.SIGKILL)
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(grace_s)


class LoopbackCluster:
    """``dask scheduler`` and ``dask worker`` processes on 127.0.0.1, each in its own process group.

    Parameters
    ----------
    folder : path
        Gets the scheduler file and one log per process.
    workers : int
        ``dask worker`` processes to start (each with ``--nworkers 1``) ...
    nthreads : int
        ... and ``--nthreads`` threads each.
    cpus : list of int, optional
        Pin worker ``i`` to CPU ``cpus[i % len(cpus)]`` (``taskset``): a single-threaded worker then
        also casts its rays on one thread (``sgbake.visibility.rays.default_threads``).
    env : dict, optional
        Extra environment of the workers.

    Use as a context manager; :meth:`stop` ends every process group, also after a failure. Ports
    are chosen by the scheduler (``--port 0``) and read from its scheduler file.
    """

    def __init__(self, folder, workers: int = 2, nthreads: int = 1, cpus=None, env=None,
                 scheduler_env=None, start_timeout_s: float = 60.0):
        self.folder = Path(folder)
        self.nworkers, self.nthreads, self.cpus = int(workers), int(nthreads), cpus
        self.env, self.scheduler_env = dict(env or {}), dict(scheduler_env or {})
        self.start_timeout_s = float(start_timeout_s)
        self.scheduler = None
        self.workers = []
        self.address = None

    # -- processes -----------------------------------------------------------------------------
    def _popen(self, args, log_name, env=None, prefix=()):
        log = open(self.folder / log_name, "ab")
        try:
            return subprocess.Popen([*prefix, *_dask_command(), *args], stdout=log, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, start_new_session=True,
                                    env={**os.environ, **(env or {})})
        finally:
            log.close()

    def start(self):
        self.folder.mkdir(parents=True, exist_ok=True)
        file = self.folder / "scheduler.json"
        file.unlink(missing_ok=True)
        self.scheduler = self._popen(["scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                                      "--scheduler-file", str(file)], "scheduler.log", self.scheduler_env)
        deadline = time.monotonic() + self.start_timeout_s
        while self.address is None:
            if self.scheduler.poll() is not None:
                raise EnvironmentError_(f"dask scheduler exited: {self.log('scheduler.log')[-300:]}")
            with contextlib.suppress(OSError, ValueError, KeyError):
                self.address = json.loads(file.read_text())["address"]
            if self.address is None:
                if time.monotonic() > deadline:
                    raise EnvironmentError_(f"dask scheduler did not start in {self.start_timeout_s:g} s")
                time.sleep(0.1)
        for _ in range(self.nworkers):
            self.add_worker(wait=False)
        self.wait_for_workers(self.nworkers)
        return self

    def add_worker(self, env=None, prefix=(), wait: bool = True, nanny: bool = True):
        """Start one more ``dask worker`` process (``env`` and a command ``prefix`` such as
        ``["unshare", "-rm", ...]`` for this one only); returns its Popen."""
        index = len(self.workers)
        pin = ()
        if self.cpus:
            pin = ("taskset", "-c", str(self.cpus[index % len(self.cpus)]))
        args = ["worker", self.address, "--nworkers", "1", "--nthreads", str(self.nthreads), "--host", "127.0.0.1",
                "--no-dashboard", "--name", f"w{index}", "--death-timeout", "30",
                "--local-directory", str(self.folder / f"w{index}")]
        if not nanny:
            args.append("--no-nanny")
        proc = self._popen(args, f"worker-{index}.log", {**self.env, **(env or {})}, prefix=(*prefix, *pin))
        self.workers.append(proc)
        if wait:
            self.wait_for_workers(self.worker_count() + 1)
        return proc

    def remove_worker(self, proc):
        """Stop one worker started by :meth:`add_worker` and wait until the scheduler forgets it."""
        import distributed

        _stop(proc)
        alive = sum(p.poll() is None for p in self.workers)
        deadline = time.monotonic() + self.start_timeout_s
        with distributed.Client(self.address, timeout="10s", set_as_default=False) as client:
            while len(client.scheduler_info(n_workers=-1)["workers"]) > alive and time.monotonic() < deadline:
                time.sleep(0.1)

    def worker_count(self) -> int:
        import distributed

        with distributed.Client(self.address, timeout="10s", set_as_default=False) as client:
            return len(client.scheduler_info(n_workers=-1)["workers"])

    def wait_for_workers(self, n: int):
        import distributed

        with distributed.Client(self.address, timeout="10s", set_as_default=False) as client:
            try:
                client.wait_for_workers(n, timeout=self.start_timeout_s)
            except TimeoutError:
                logs = " | ".join(self.log(f"worker-{i}.log")[-200:] for i in range(len(self.workers)))
                raise EnvironmentError_(f"{n} dask workers did not join in {self.start_timeout_s:g} s: {logs}") from None

    def worker_pids(self) -> dict:
        """``{worker address: pid of the process that runs its tasks}``."""
        import distributed

        with distributed.Client(self.address, timeout="10s", set_as_default=False) as client:
            return client.run(os.getpid)

    def log(self, name: str) -> str:
        with contextlib.suppress(OSError):
            return (self.folder / name).read_text(errors="replace")
        return ""

    def stop_scheduler(self):
        _stop(self.scheduler, grace_s=0.0)

    def stop(self):
        for proc in self.workers:
            _stop(proc)
        _stop(self.scheduler)

    def __enter__(self):
        try:
            return self.start()
        except BaseException:
            self.stop()
            raise

    def __exit__(self, *exc):
        self.stop()
