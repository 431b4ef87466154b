"""Many small meshes (issue #26's floor of eight-vertex boxes, written with plain pxr by
benchmarks.instancing.write_box_field): a crowded scene's small meshes get small lightmaps and
share tasks (one occluder scene per task) and one lightmap atlas a task, each mesh a region of it
with its own key and cache entry; the batches and the instances' shared stages run on Dask
workers too."""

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
    assert all(s.packed and "shared lightmap atlas" in s.reason for s in boxes)  # one atlas a task
    floor = plan.by_name("visibility:/World/Floor")  # 289 vertices: not small, its own task
    assert floor.batch is None and floor.params.lightmap_size is None
    # A few boxes are not a crowd: each keeps the per-mesh default lightmap
    few = read_scene(write_box_field(tmp_path / "few", 4))
    assert all(s.params.lightmap_size is None for s in _box_stages(make_plan(few, BakeOptions(lobes=2)))
               if s.params is not None)
    # --lightmap-size wins over the crowd's size
    sized = make_plan(read_scene(field), BakeOptions(lobes=2, lightmap_size=32))
    assert all(s.params.lightmap_size == 32 and not s.packed for s in _box_stages(sized) if s.action == "bake")


@pytest.fixture(scope="module")
def packed(field, tmp_path_factory, needs_lighting):
    """The crowded field baked with the tiny settings: its boxes' lightmaps share one atlas."""
    from sgbake.scene.bake import bake_scene

    out = tmp_path_factory.mktemp("packed") / "out"
    return bake_scene(field, out, tiny_options(visibility="auto", ssdf_resolution=16), jobs=1), out


def _regions(report, out):
    """``[(stage, result)]`` of the boxes baked into the shared atlas, and the atlas (loaded)."""
    from sgbake.scene.cache import Cache
    from sgbake.visibility import load

    cache = Cache(out / ".sgbake-cache")
    rows = [(s, cache.lookup(s.key)) for s in _box_stages(report.plan) if s.action == "bake"]
    rows = [(s, r) for s, r in rows if r.get("atlas")]
    (atlas,) = {r["atlas"] for _, r in rows}
    return rows, load(next((out / "assets").glob(f"ssdf-atlas-{atlas[:16]}/*.ssdf.exr")))


def test_small_meshes_share_one_lightmap_atlas_within_50_kb_a_mesh(packed):
    report, out = packed
    rows, asset = _regions(report, out)
    boxes = [s for s in _box_stages(report.plan) if s.action == "bake"]
    assert {s.name for s in boxes} <= set(report.ran) and len(rows) == len(boxes) and all(s.packed for s in boxes)
    assert sorted(r["region"] for _, r in rows) == list(range(len(rows)))  # one region each
    assert int(asset.attributes["sgbake:regions"]) == len(rows)
    # One atlas folder, every file published for the boxes (EXR, samples, the engine's KTX2 copy)
    # within 50 KB a box (issue #26; 44 KB here); the crowd's tiles are CROWD_STORED texels at
    # any R >= CROWD_STORED, so these are the bytes of the bake's default R 48 too.
    from sgbake.scene.plan import CROWD_STORED

    assert all(s.params.stored == CROWD_STORED for s in boxes)
    (folder,) = list((out / "assets").glob("ssdf-atlas-*"))
    assert sorted(p.suffix for p in folder.iterdir()) == [".exr", ".ktx2", ".npz"]
    assert sum(p.stat().st_size for p in folder.iterdir()) / len(rows) <= 50_000
    assert not list((out / "assets").glob("ssdf-World_Boxes_*"))  # no box has a file of its own
    # the spot check ran once for the atlas: 64 lobes over it, its mean holding the tiles to the
    # rays (measured 0.039; a single sharp lobe near the horizon of a box's smooth corner normal
    # can be far off on 10^2 tiles: max 0.82 of the 64, p95 0.10 and mean 0.023 over 400 lobes)
    from sgbake.visibility import SPOT_CHECK_LOBES

    spot = rows[0][1]["spot_check"]
    assert spot["spot_lobes"] == SPOT_CHECK_LOBES and spot["spot_mean"] < 0.05, spot


def test_each_region_holds_its_own_meshs_visibility(packed):
    """The visible fraction read at each box's lightmap points through its own region, against
    Embree's rays from those points. Where a lobe is shadowed at one box and open at the next
    (their references differ by more than 0.25), reading the next box's region instead (two
    meshes reading each other's region) is wrong by about that much; its own region is not."""
    from sgbake.scene.plan import stage_meshes
    from sgbake.visibility import OccluderScene
    from sgbake.visibility.reference import reference_visible_fraction
    from sgbake.visibility.texel import region_extras

    report, out = packed
    rows, asset = _regions(report, out)
    meshes, _ = stage_meshes(report.plan.scene, rows[0][0])
    rays = OccluderScene.build(meshes).rays
    points = []  # per box: each lightmap triangle's centroid, its normal and its lightmap UV
    for stage, result in rows:
        mesh, ex = report.plan.scene.meshes[stage.index].mesh, region_extras(asset.extras, result["region"])
        corners = ex["uv_vertex"][ex["uv_faces"]]
        normals = np.asarray(mesh.normals, np.float64)[corners].mean(axis=1)
        points.append((mesh.positions[corners].mean(axis=1), normals / np.linalg.norm(normals, axis=1, keepdims=True),
                       np.asarray(ex["uvs"], np.float64)[ex["uv_faces"]].mean(axis=1)))
    rng = np.random.default_rng(3)
    own, swapped, differ = [], [], []
    for k, (p, n, uv) in enumerate(points):
        q, m, other = points[(k + 1) % len(points)]  # the next box's same triangle
        axis = n + rng.normal(size=n.shape) * 0.8
        axis /= np.linalg.norm(axis, axis=1, keepdims=True)
        sharpness = np.exp(rng.uniform(np.log(4.0), np.log(200.0), len(p)))
        ref = reference_visible_fraction(rays, p, n, axis, sharpness, n=1024)
        differ.append(np.abs(ref - reference_visible_fraction(rays, q, m, axis, sharpness, n=1024)) > 0.25)
        own.append(np.abs(asset.visible_fraction_uv(uv, axis, sharpness, n) - ref))
        swapped.append(np.abs(asset.visible_fraction_uv(other, axis, sharpness, n) - ref))
    own, swapped, differ = np.concatenate(own), np.concatenate(swapped), np.concatenate(differ)
    assert own.mean() < 0.05, own.mean()  # measured 0.034 (34 boxes, R 16, 10^2 tiles, 12^2 regions)
    # measured: 25 of 408 lobes differ; there the own read is 0.081 off, the swapped one 0.45
    assert differ.sum() >= 10, differ.sum()
    assert own[differ].mean() < 0.15 and swapped[differ].mean() > 0.3, (own[differ].mean(), swapped[differ].mean())


def test_the_preview_and_the_validator_read_the_shared_atlas(packed, tmp_path):
    """The GL preview's SSDF of each box (through the engine output and ``primvars:sgbake:st``)
    is its region's lightmap; the floor's single-mesh asset in the same layer loads as before;
    ``sgbake validate`` passes the layer and names a region the atlas does not hold."""
    import shutil

    from sgbake.render.scene_input import load_inputs, preview_visibility
    from sgbake.scene.validate import validate
    from sgbake.visibility.texel import INSET_TEXELS, region_extras

    report, out = packed
    rows, asset = _regions(report, out)
    inputs = load_inputs(report.layer)
    ssdf = dict(zip(inputs.prims, preview_visibility(inputs)))
    size = tuple(int(v) for v in asset.extras["lightmap_size"])
    for stage, result in rows:
        vis = ssdf[stage.targets[0]]
        assert vis is not None and tuple(vis.lightmap_size) == size
        ex = region_extras(asset.extras, result["region"])
        drawn = np.unique(np.round(np.asarray(vis.uvs, np.float64), 6), axis=0)
        assert np.array_equal(drawn, np.unique(np.round(np.asarray(ex["uvs"], np.float64), 6), axis=0))
        x0, y0, w, h = ex["rect"]  # inside its region, a texel (INSET_TEXELS) from its border
        texel, inset = np.asarray(vis.uvs, np.float64) * size, INSET_TEXELS - 1e-4
        assert np.all(texel >= np.array([x0, y0]) + inset) and np.all(texel <= np.array([x0 + w, y0 + h]) - inset)
    floor = ssdf["/World/Floor"]  # its own asset: the layout of every layer before shared atlases
    (entry,) = [m["visibility"] for m in inputs.runtime.manifest["meshes"] if m["prim"] == "/World/Floor"]
    assert floor is not None and floor.domain == "texel" and "region" not in entry and "regions" not in entry
    assert tuple(floor.lightmap_size) == tuple(entry["lightmapSize"]) != size
    with pytest.raises(Exception, match="names no region"):
        region_extras(asset.extras, None)
    assert validate(report.layer, usd=False).valid, validate(report.layer, usd=False).problems
    copy = tmp_path / "copy"
    shutil.copytree(out, copy, ignore=shutil.ignore_patterns(".sgbake-cache"))
    layer = copy / report.layer.name
    text = layer.read_text()
    assert text.count("sgbake:visibility:region = 1\n") == 1
    layer.write_text(text.replace("sgbake:visibility:region = 1\n", "sgbake:visibility:region = 999\n"))
    found = validate(layer, usd=False)
    assert not found.valid and any("region is 999" in p.message for p in found.problems), found.problems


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


def test_a_stage_whose_shared_atlas_is_damaged_or_gone_is_baked_again(packed, tmp_path):
    """A box's cache entry holds no file of its own: its hit is its atlas's (sgbake.scene.cache)."""
    import shutil

    from sgbake.scene.cache import Cache

    report, out = packed
    rows, _ = _regions(report, out)
    stage, result = rows[0]
    cache = Cache(tmp_path / "cache")
    shutil.copytree(out / ".sgbake-cache", cache.root)  # copies, not the fixture's linked files
    assert cache.lookup(stage.key) is not None and cache.verify(stage.key)
    exr = cache.entry(result["atlas"]) / result["file"]
    data = bytearray(exr.read_bytes())
    data[len(data) // 2] ^= 0xFF  # same size: only the digest tells
    exr.write_bytes(bytes(data))
    assert cache.lookup(stage.key) is not None and not Cache(cache.root).verify(stage.key)
    shutil.rmtree(cache.entry(result["atlas"]))
    assert cache.lookup(stage.key) is None
