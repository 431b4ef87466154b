"""The task interface: the same bake through a Dask LocalCluster gives the same bytes."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from sgbake.cli import cli

from sgbake.scene.bake import bake_scene
from sgbake.scene.tasks import LocalExecutor, make_executor

from .conftest import TINY_CLI, assert_same_assets, copy_baked, tiny_options


def _square(x):
    return x * x


def test_local_executor_interface_inline_and_errors():
    ex = LocalExecutor(1)
    futures = ex.map(_square, [1, 2, 3])
    assert ex.gather(futures) == [1, 4, 9]
    bad = ex.submit(int, "x")  # an error travels through the future, as from a pool
    with pytest.raises(ValueError):
        bad.result()
    ex.close()


@pytest.mark.slow  # a LocalCluster of two worker processes: about 20 s on 2 shared cores
def test_dask_local_cluster_gives_byte_identical_assets(baked, tmp_path):
    distributed = pytest.importorskip("distributed")
    layer, scene, _ = copy_baked(baked["studio"], tmp_path)
    local_dir, dask_dir = tmp_path / "local", tmp_path / "dask"
    local = bake_scene(scene, local_dir, tiny_options(), jobs=1)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            executor = make_executor(client=client)
            assert executor.gather(executor.map(_square, [2, 3])) == [4, 9]
            # Through the command line, as a pipeline would: --scheduler ADDRESS.
            result = CliRunner().invoke(cli, ["bake", str(scene), "-o", str(dask_dir), "--scheduler",
                                              cluster.scheduler_address, "--json", *TINY_CLI])
            assert result.exit_code == 0, result.output
            remote = json.loads(result.output.splitlines()[-1])
            assert remote["executor"] == f"dask, {cluster.scheduler_address}"
    assert sorted(remote["ran"]) == sorted(local.ran) and len(local.ran) >= 2
    assert_same_assets(local_dir, dask_dir)
