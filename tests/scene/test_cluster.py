"""Bakes on a real Dask cluster: ``dask scheduler`` and ``dask worker`` as their own processes on
127.0.0.1, ``sgbake bake --scheduler`` as a subprocess, every published file compared byte for
byte with a local bake; and the cluster's faults (a worker killed mid-stage, the scheduler
unreachable or gone, a worker without the shared storage or with another sgbake).

The in-process ``LocalCluster`` test of tests/scene/test_tasks.py is the fast one; these start
processes the way a pipeline does (:class:`sgbake.scene.cluster.LoopbackCluster`: ports chosen by
the scheduler, every process group stopped in ``finally``, also when a test fails).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from .conftest import TINY_CLI, assert_same_asset, assert_same_assets, copy_baked, tiny_options

pytest.importorskip("distributed")

pytestmark = pytest.mark.slow  # each test starts processes: 10-60 s on 2 shared cores

#: A stage long enough to be killed in the middle of: texel-domain SSDFs of 128^2 lightmaps run as
#: one task per mesh, 1-3 s each on one core (the TINY stages last well under a second).
LONG_CLI = ["--lobes", "2", "--base-size", "16", "--brdf-resolution", "4x4", "--brdf-lobes", "2",
            "--ssdf-resolution", "16", "--visibility", "texel", "--lightmap-size", "128"]


def _bake_cmd(scene, out, *extra):
    return [sys.executable, "-m", "sgbake", "bake", str(scene), "-o", str(out), *extra]


def _bake(scene, out, *extra, timeout=900):
    """``sgbake bake`` as a subprocess: ``(exit code, stderr, JSON summary or None, seconds)``."""
    t0 = time.perf_counter()
    proc = subprocess.run(_bake_cmd(scene, out, "--json", *extra), capture_output=True, text=True, timeout=timeout)
    lines = proc.stdout.strip().splitlines()
    return proc.returncode, proc.stderr, json.loads(lines[-1]) if lines else None, time.perf_counter() - t0


def _error_line(stderr: str) -> str:
    """The one error line of a failed command: exactly one ``sgbake: error`` line, and no
    traceback or Dask log line beside it (the plan and progress lines may precede it)."""
    lines = [ln for ln in stderr.splitlines() if ln.startswith(("sgbake: error", "sgbake: internal"))]
    assert len(lines) == 1, stderr
    assert "Traceback" not in stderr and "distributed." not in stderr, stderr
    return lines[0]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A scheduler and two single-threaded workers, shared by the tests that keep them alive."""
    from sgbake.scene.cluster import LoopbackCluster

    with LoopbackCluster(tmp_path_factory.mktemp("cluster"), workers=2, nthreads=1) as c:
        yield c


def _copy_scene(example_scenes, root) -> Path:
    """A private copy of the studio example's folder; returns its scene file."""
    source = example_scenes["studio"]
    shutil.copytree(source.parent, root / "studio")
    return root / "studio" / source.name


@pytest.fixture(scope="module")
def long_reference(example_scenes, tmp_path_factory, needs_lighting):
    """The studio example baked locally with LONG_CLI: ``(scene, out_dir, plan keys by name)``."""
    root = tmp_path_factory.mktemp("long")
    scene = _copy_scene(example_scenes, root)
    out = root / "local-long"
    code, err, summary, _ = _bake(scene, out, "-j", "1", *LONG_CLI)
    assert code == 0, err
    keys = {s["name"]: s["key"] for s in summary["plan"] if s["key"]}
    return scene, out, keys


def _wait_for_stage_on_worker(cache: Path, keys, pids, proc, finished: int = 0, timeout=120.0):
    """Wait until a worker process (``pids``) is computing one of ``keys`` (its temporary cache
    folder ``.tmp-<key16>-<pid>-*`` exists) and ``finished`` stages are complete; returns that pid."""
    prefixes = {k[:16] for k in keys}
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.stderr.read()
        if len(list(cache.glob("*/result.json"))) < finished:
            time.sleep(0.02)
            continue
        for path in cache.glob(".tmp-*"):
            parts = path.name.split("-")
            if len(parts) >= 4 and parts[1] in prefixes and int(parts[2]) in pids:
                return int(parts[2])
        time.sleep(0.02)
    raise AssertionError("no worker started a long stage")


# --------------------------------------------------------------------------------------------
# the deployment: CLI against real processes, byte for byte
# --------------------------------------------------------------------------------------------

def test_cli_bake_on_a_real_cluster_matches_the_local_bake(baked, cluster, tmp_path):
    """The issue's reproduction: ``sgbake bake --scheduler tcp://...`` against `dask scheduler` and
    `dask worker` processes failed with "No clients found"; now every published file is the
    local bake's, and a rerun finds every stage in the cache."""
    from sgbake.usd.layer import read_layer_data

    layer, local_dir, _ = baked["studio"]
    # The session's example scene itself (read only): prefiltered.exr records its map's path.
    scene = (local_dir / read_layer_data(layer)["scene"]).resolve()
    out = tmp_path / "dask"
    code, err, summary, _ = _bake(scene, out, "--scheduler", cluster.address, *TINY_CLI)
    assert code == 0, err
    assert summary["executor"] == f"dask, {cluster.address}"
    kinds = {s["kind"] for s in summary["plan"] if s["action"] == "bake"}
    assert kinds == {"lighting", "prefiltered", "brdf", "visibility"}, summary["plan"]
    assert_same_assets(local_dir, out)
    texts = [(d / layer.name).read_text().replace(os.path.relpath(scene, d), "SCENE") for d in (local_dir, out)]
    assert texts[0] == texts[1]
    code, err, again, _ = _bake(scene, out, "--scheduler", cluster.address, *TINY_CLI)
    assert code == 0, err
    assert again["ran"] == [] and again["baked"] == 0


def test_animated_scene_on_the_cluster_matches_the_local_bake(cluster, tmp_path):
    """The animated example (a rigid orbiter, a UsdSkel arm): its occluder stages (the skin's with
    the joint each sphere follows), own-frame visibility and the static scene's volume over the
    movers' sweep run on the cluster's workers and publish the local bake's bytes."""
    scene_dir = tmp_path / "scene"
    done = subprocess.run([sys.executable, "-m", "sgbake", "example", "dynamic", "-o", str(scene_dir),
                           "--detail", "0.1", "-q"], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    scene = scene_dir / "scene.usda"
    options = [*TINY_CLI, "--occluder-spheres", "4"]
    code, err, summary, _ = _bake(scene, tmp_path / "local", *options)
    assert code == 0, err
    code, err, summary, _ = _bake(scene, tmp_path / "dask", "--scheduler", cluster.address, *options)
    assert code == 0, err
    ran = {s["kind"] for s in summary["plan"] if s["action"] == "bake"}
    assert {"occluders", "visibility"} <= ran, summary["plan"]
    assert_same_assets(tmp_path / "local", tmp_path / "dask")
    texts = [(tmp_path / d / "scene.sgbake.usda").read_text() for d in ("local", "dask")]
    assert texts[0] == texts[1] and "sgbake:occluder:joints" in texts[0]


def test_chunked_stages_are_byte_identical_local_and_on_the_cluster(cluster, tmp_path):
    """A vertex SSDF split into chunks merges to the same bytes inline, on a local pool and on the
    cluster's two workers (each chunk's SSDF depends only on its samples; results return in chunk
    order whichever worker ran them)."""
    from sgbake.scene.tasks import DaskExecutor, LocalExecutor, chunk_mapper
    from sgbake.visibility import bake_visibility
    from sgbake.scene.procedural import displaced_sphere, grid_plane

    meshes = [displaced_sphere(3), grid_plane(4.0, 8, y=-1.2, name="ground")]
    outs = {}
    local = LocalExecutor(2)
    dask = DaskExecutor(cluster.address)
    try:
        dask.prepare(tmp_path / "cache", [])
        for name, mapper in (("whole", None), ("pool", chunk_mapper(local)), ("dask", chunk_mapper(dask))):
            (result,) = bake_visibility(meshes, [0], domain="vertex", resolution=8, out_dir=tmp_path / name,
                                        map_chunks=mapper, chunk_samples=100)
            outs[name] = result
    finally:
        local.close()
        dask.close()
    assert outs["dask"].report.get("chunks", 0) == -(-len(meshes[0].positions) // 100) > 2
    for name in ("pool", "dask"):
        assert_same_asset(outs["whole"].path, outs[name].path)
        assert np.array_equal(np.load(outs["whole"].samples_path)["positions"],
                              np.load(outs[name].samples_path)["positions"])


def test_probe_grid_chunks_through_the_cluster_match_the_local_bake(baked, cluster, tmp_path, monkeypatch):
    """The bake's own chunk path on the cluster (a probe grid always goes through it), in many
    chunks: the same files as the bake in one piece."""
    from sgbake import visibility
    from sgbake.scene.bake import bake_scene

    _, scene, _ = copy_baked(baked["studio"], tmp_path)
    whole = bake_scene(scene, tmp_path / "whole", tiny_options(visibility="volume"), jobs=1)
    monkeypatch.setattr(visibility, "CHUNK_SAMPLES", 50)
    report = bake_scene(scene, tmp_path / "chunked", tiny_options(visibility="volume"), scheduler=cluster.address)
    assert report.executor == f"dask, {cluster.address}"
    assert sorted(report.ran) == sorted(whole.ran)
    assert_same_assets(tmp_path / "whole", tmp_path / "chunked")


# --------------------------------------------------------------------------------------------
# the scheduler: unreachable, gone mid-bake
# --------------------------------------------------------------------------------------------

def test_unreachable_scheduler_is_one_line_within_the_connect_timeout(example_scenes, tmp_path):
    from sgbake.scene.cluster import CONNECT_TIMEOUT_S

    scene = _copy_scene(example_scenes, tmp_path)
    address = f"tcp://127.0.0.1:{_free_port()}"  # nothing listens here
    code, err, summary, seconds = _bake(scene, tmp_path / "out", "--scheduler", address, *TINY_CLI)
    assert code == 1
    line = _error_line(err)
    assert line.startswith(f"sgbake: error: cannot reach the Dask scheduler at {address} within"), line
    assert summary["error"]["code"] != "internal"
    assert seconds < CONNECT_TIMEOUT_S + 20  # start-up and imports of a loaded machine on top
    assert not (tmp_path / "out" / "scene.sgbake.usda").exists() and not (tmp_path / "out" / "assets").exists()


def test_scheduler_gone_mid_bake_fails_at_once_and_publishes_nothing(long_reference, tmp_path):
    """SIGKILL of the scheduler's process group while a worker runs a stage: one line naming the
    scheduler and the stages it was running, within seconds; no layer, no asset; a local rerun
    with the same cache completes and matches the local bake."""
    from sgbake.scene.cluster import LoopbackCluster

    scene, reference, keys = long_reference
    out, cache = tmp_path / "out", tmp_path / "cache"
    visibility = [k for name, k in keys.items() if name.startswith("visibility:")]
    with LoopbackCluster(tmp_path / "cluster", workers=2) as c:
        pids = set(c.worker_pids().values())
        proc = subprocess.Popen(_bake_cmd(scene, out, "--scheduler", c.address, "--cache", str(cache), *LONG_CLI),
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            _wait_for_stage_on_worker(cache, visibility, pids, proc)
            t_kill = time.perf_counter()
            c.stop_scheduler()
            _, err = proc.communicate(timeout=60)
            seconds = time.perf_counter() - t_kill
        finally:
            if proc.poll() is None:
                proc.kill()
    assert proc.returncode == 1, err
    line = _error_line(err)
    assert line.startswith(f"sgbake: error: lost the Dask scheduler at {c.address} while waiting for "), line
    assert "nothing was published" in line
    assert seconds < 10, seconds  # measured ~1 s: the client cancels every future when the connection drops
    assert not (out / "scene.sgbake.usda").exists() and not (out / "assets").exists()
    code, err, summary, _ = _bake(scene, out, "-j", "1", "--cache", str(cache), *LONG_CLI)
    assert code == 0, err
    assert_same_assets(reference, out)


# --------------------------------------------------------------------------------------------
# workers: killed mid-stage, without the shared storage, with another sgbake
# --------------------------------------------------------------------------------------------

def test_worker_killed_mid_stage(long_reference, tmp_path):
    """With ``allowed-failures`` 0 the first death fails the bake in one line naming the stage, and
    a rerun reuses the stages that finished; with Dask's default (3) the task moves to another
    worker and the bake completes. Both end with the local bake's bytes."""
    from sgbake.scene.cluster import LoopbackCluster

    scene, reference, keys = long_reference
    visibility = [k for name, k in keys.items() if name.startswith("visibility:")]
    names = {k: name for name, k in keys.items()}
    strict = {"DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "0"}
    with LoopbackCluster(tmp_path / "cluster", workers=2, scheduler_env=strict) as c:
        # 1. No retries: the bake fails with one line naming the stage whose worker died.
        out, cache = tmp_path / "strict", tmp_path / "cache-strict"
        pids = set(c.worker_pids().values())
        proc = subprocess.Popen(_bake_cmd(scene, out, "--scheduler", c.address, "--cache", str(cache), *LONG_CLI),
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            victim = _wait_for_stage_on_worker(cache, visibility, pids, proc, finished=1)
            os.kill(victim, signal.SIGKILL)
            killed = [p.name.split("-")[1] for p in cache.glob(f".tmp-*-{victim}-*")]
            assert killed  # the stage was still running when its worker died
            _, err = proc.communicate(timeout=120)
        finally:
            if proc.poll() is None:
                proc.kill()
        assert proc.returncode == 1, err
        line = _error_line(err)
        stage = next(names[k] for k in visibility if k[:16] in killed)
        # The stage named is the first awaited of those the dead worker held: the one it was
        # running, or one queued behind it there (Dask counts both as run on that worker).
        match = re.match(r"sgbake: error: stage (\S+) failed: every Dask worker that ran it died \(1 attempt", line)
        assert match and match.group(1) in names.values(), line
        assert not (out / "scene.sgbake.usda").exists()
        # The rerun (the nanny has restarted the killed worker) reuses every finished stage.
        c.wait_for_workers(2)
        finished = sum((cache / k / "result.json").is_file() for k in keys.values())
        code, err, summary, _ = _bake(scene, out, "--scheduler", c.address, "--cache", str(cache), *LONG_CLI)
        assert code == 0, err
        assert summary["cached"] >= finished >= 1 and {stage, match.group(1)} <= set(summary["ran"])
        assert_same_assets(reference, out)

        # 2. Dask's default retries: the killed stage runs again elsewhere and the bake completes.
        import distributed

        with distributed.Client(c.address, set_as_default=False) as client:
            client.run_on_scheduler(lambda dask_scheduler: setattr(dask_scheduler, "allowed_failures", 3))
        out, cache = tmp_path / "retry", tmp_path / "cache-retry"
        pids = set(c.worker_pids().values())
        proc = subprocess.Popen(_bake_cmd(scene, out, "--json", "--scheduler", c.address, "--cache", str(cache),
                                          *LONG_CLI), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            victim = _wait_for_stage_on_worker(cache, visibility, pids, proc)
            os.kill(victim, signal.SIGKILL)
            stdout, err = proc.communicate(timeout=180)
        finally:
            if proc.poll() is None:
                proc.kill()
        assert proc.returncode == 0, err
        assert_same_assets(reference, out)
        # The killed worker's temporary folder is left; the next bake into this cache clears it.
        code, err, _, _ = _bake(scene, out, "--scheduler", c.address, "--cache", str(cache), *LONG_CLI)
        assert code == 0 and not [p for p in cache.glob(".tmp-*") if p.name.split("-")[2] == str(victim)], err


def _unshare_works(tmp_path) -> bool:
    """Whether this user may make a mount namespace and mount a tmpfs in it (``unshare -rm``)."""
    if shutil.which("unshare") is None:
        return False
    probe = tmp_path / "probe"
    probe.mkdir()
    return subprocess.run(["unshare", "-rm", "sh", "-c", 'mount -t tmpfs none "$0"', str(probe)],
                          capture_output=True).returncode == 0


def test_worker_without_the_shared_storage_is_refused(example_scenes, cluster, tmp_path):
    """A worker that sees another file system at the scene's and the cache's path (its own mount
    namespace with an empty tmpfs there, as on a host that does not mount the share): refused
    before any stage runs, in one line naming the worker and what the cluster needs."""
    if not _unshare_works(tmp_path):
        pytest.skip("unprivileged mount namespaces (unshare -rm) are not available here")
    shared = tmp_path / "shared"
    scene = _copy_scene(example_scenes, shared)
    hide = ["unshare", "-rm", "sh", "-c", 'mount -t tmpfs none "$0" && exec "$@"', str(shared)]
    proc = cluster.add_worker(prefix=hide)
    try:
        code, err, summary, _ = _bake(scene, shared / "out", "--scheduler", cluster.address, *TINY_CLI)
    finally:
        cluster.remove_worker(proc)
    assert code == 1, err
    line = _error_line(err)
    assert line.startswith("sgbake: error: Dask worker tcp://127.0.0.1:") and "cannot read" in line, line
    assert line.endswith("the cache folder on storage every worker mounts at the same path (docs/cluster.md)"), line
    assert not (shared / "out" / "scene.sgbake.usda").exists()


def test_worker_with_another_sgbake_is_refused(example_scenes, cluster, tmp_path):
    """A worker importing another sgbake release (a copy of the package with another
    ``__version__`` first on its PYTHONPATH): refused in one line naming it and both versions."""
    import sgbake

    other = tmp_path / "other"
    shutil.copytree(Path(sgbake.__file__).parent, other / "sgbake", ignore=shutil.ignore_patterns("__pycache__"))
    init = other / "sgbake" / "__init__.py"
    init.write_text(init.read_text().replace(f'__version__ = "{sgbake.__version__}"', '__version__ = "0.0.1"'))
    scene = _copy_scene(example_scenes, tmp_path)
    proc = cluster.add_worker(env={"PYTHONPATH": str(other)})
    try:
        code, err, _, _ = _bake(scene, tmp_path / "out", "--scheduler", cluster.address, *TINY_CLI)
    finally:
        cluster.remove_worker(proc)
    assert code == 1, err
    line = _error_line(err)
    assert line.startswith("sgbake: error: Dask worker tcp://127.0.0.1:"), line
    assert f"runs sgbake 0.0.1 (format {sgbake.FORMAT_VERSION}" in line and f"this bake sgbake {sgbake.__version__}" in line
    assert not (tmp_path / "out" / "scene.sgbake.usda").exists()
    assert not list((tmp_path / "out").glob("assets/*"))
