"""Many small meshes (issue #26's floor of eight-vertex boxes, written with plain pxr by
benchmarks.instancing.write_box_field): a crowded scene's small meshes get small lightmaps and
share tasks (one occluder scene per task), each stage keeping its own key and the bytes a task of
its own writes; the batches and the instances' shared stages run on Dask workers too."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.instancing import as_instances, write_box_field
from sgbake.scene.plan import BATCH_STAGES, CROWD_LIGHTMAP, CROWD_MESHES, BakeOptions, make_plan
from sgbake.scene.read import read_scene

from .conftest import assert_same_assets, tiny_options

BOXES = CROWD_MESHES + 2


@pytest.fixture(scope="module")
def field(tmp_path_factory):
    return write_box_field(tmp_path_factory.mktemp("field"), BOXES)


def _box_stages(plan):
    return [s for s in plan.stages if s.kind == "visibility" and "/Boxes/" in s.name]


def test_crowded_scene_plans_small_lightmaps_in_shared_tasks(field, tmp_path):
    plan = make_plan(read_scene(field), BakeOptions(lobes=2, ssdf_resolution=8))
    boxes = [s for s in _box_stages(plan) if s.action == "bake"]
    assert len(boxes) > CROWD_MESHES // 2  # most boxes see the floor or a neighbour
    assert all(s.params.domain == "texel" and s.params.lightmap_size == CROWD_LIGHTMAP for s in boxes)
    assert all(s.batch is not None for s in boxes)
    assert len({s.batch for s in boxes}) == -(-len(boxes) // BATCH_STAGES)
    assert all("one task with the other small meshes" in s.reason for s in boxes)
    floor = plan.by_name("visibility:/World/Floor")  # 289 vertices: not small, its own task
    assert floor.batch is None and floor.params.lightmap_size is None
    # A few boxes are not a crowd: each keeps the per-mesh default lightmap
    few = read_scene(write_box_field(tmp_path / "few", 4))
    assert all(s.params.lightmap_size is None for s in _box_stages(make_plan(few, BakeOptions(lobes=2)))
               if s.params is not None)
    # --lightmap-size wins over the crowd's size
    sized = make_plan(read_scene(field), BakeOptions(lobes=2, lightmap_size=32))
    assert all(s.params.lightmap_size == 32 for s in _box_stages(sized) if s.action == "bake")


def test_batched_stages_write_the_bytes_of_their_own_tasks_and_stay_small(field, tmp_path, needs_lighting):
    from sgbake.scene.bake import bake_scene
    from sgbake.scene.plan import stage_meshes
    from sgbake.scene.tasks import run_visibility

    from .conftest import assert_same_asset

    report = bake_scene(field, tmp_path / "out", tiny_options(visibility="auto", ssdf_resolution=16), jobs=1)
    boxes = [s for s in _box_stages(report.plan) if s.action == "bake"]
    assert {s.name for s in boxes} <= set(report.ran)
    for stage in boxes[:2]:  # each alone, as its own task would run it (its own occluder scene)
        meshes, target = stage_meshes(report.plan.scene, stage)
        alone = run_visibility(stage.key, stage.params, target, meshes, str(tmp_path / "alone"))
        published = next((tmp_path / "out" / "assets").glob(f"*-{stage.key[:16]}"))
        for name in alone["files"]:
            assert_same_asset(tmp_path / "alone" / stage.key / name, published / name)
    # the spot check spreads 64 lobes over the task, at least one a stage (decision 191), and
    # holds the baked tiles to the ray-traced visible fraction
    from sgbake.scene.cache import Cache
    from sgbake.scene.plan import CROWD_STORED
    from sgbake.visibility import SPOT_CHECK_LOBES

    cache = Cache(tmp_path / "out" / ".sgbake-cache")
    spots = [cache.lookup(s.key)["spot_check"] for s in boxes]
    per_stage = max(1, SPOT_CHECK_LOBES // len({s.key for s in boxes}))
    assert all(0 < spot["spot_lobes"] <= per_stage for spot in spots), spots[:3]
    assert max(spot["spot_max"] for spot in spots) < 0.1 and np.mean([spot["spot_mean"] for spot in spots]) < 0.05
    # A crowd's tiles are CROWD_STORED texels at any R >= 12, so these are the bytes of the bake's
    # default R 48 too: everything published for a box, the engine's uncompressed KTX2 copy of the
    # atlas (derived after the layer, docs/engine-output.md) included, within 50 KB (measured
    # 48.3 KB at R 48; 70 KB with 16^2 tiles, 300 KB with the per-mesh 32^2 lightmap).
    assert all(s.params.stored == CROWD_STORED for s in boxes)
    folders = [next((tmp_path / "out" / "assets").glob(f"*-{s.key[:16]}")) for s in boxes]
    per_box = [sum(p.stat().st_size for p in f.iterdir()) for f in folders]
    assert max(per_box) <= 50_000, max(per_box)
    from sgbake.io.images import read_image

    for folder in folders:  # R8: one byte per atlas texel and a header
        (exr,), (ktx,) = list(folder.glob("*.ssdf.exr")), list(folder.glob("*.ktx2"))
        texels = read_image(exr)[0].shape[0] * read_image(exr)[0].shape[1]
        assert texels < ktx.stat().st_size <= texels + 4096, (ktx.stat().st_size, texels)


@pytest.mark.slow  # a LocalCluster of two worker processes: about 30 s on 2 shared cores
def test_batches_and_shared_instances_run_on_dask_workers(field, tmp_path, needs_lighting):
    distributed = pytest.importorskip("distributed")
    from sgbake.scene.bake import bake_scene

    options = tiny_options(visibility="auto", ssdf_resolution=8)
    instanced = as_instances(read_scene(field))
    local = bake_scene(field, tmp_path / "local", options, jobs=1)
    local_instanced = bake_scene(field, tmp_path / "local-instanced", options, jobs=1, scene=instanced)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            remote = bake_scene(field, tmp_path / "dask", options, client=client)
            remote_instanced = bake_scene(field, tmp_path / "dask-instanced", options, client=client,
                                          scene=as_instances(read_scene(field)))
    assert remote.executor.startswith("dask") and sorted(remote.ran) == sorted(local.ran)
    assert any(s.batch is not None for s in remote.plan.stages)
    assert_same_assets(tmp_path / "local", tmp_path / "dask")
    assert sorted(remote_instanced.ran) == sorted(local_instanced.ran)
    assert_same_assets(tmp_path / "local-instanced", tmp_path / "dask-instanced")
    for a, b in (("local", "dask"), ("local-instanced", "dask-instanced")):
        assert (tmp_path / a / "scene.sgbake.usda").read_text() == (tmp_path / b / "scene.sgbake.usda").read_text()
