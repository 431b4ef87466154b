"""``sgbake.runtime.load``: a bake read from its manifest and KTX2 files alone (through USD's asset
resolver, a usdz too) gives the arrays and block bytes of the bake's own EXR assets and USD
properties, which ``sgbake render`` draws with, and refuses a light the shader build cannot
hold."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from sgbake.errors import InputError, UsageError

TINY = dict(lobes=2, base_size=16, brdf_resolution=(4, 4), brdf_lobes=2, ssdf_resolution=4)


@pytest.fixture(scope="module")
def studio(tmp_path_factory):
    from sgbake.scene.bake import bake_scene
    from sgbake.scene.examples import build_example
    from sgbake.scene.plan import BakeOptions

    root = tmp_path_factory.mktemp("runtime")
    scene = build_example("studio", root / "scene", detail=0.25)
    return bake_scene(scene, root / "baked", BakeOptions(**TINY, visibility="texel")).layer


def test_loaded_arrays_equal_the_bakes_own_assets(studio):
    """What the loader gives (and sgbake render draws with) against the sources the KTX2 files
    and the manifest are made from: the layer's USD properties and the EXR assets."""
    from sgbake.brdf.lut import load_lut
    from sgbake.lighting import load_prefiltered
    from sgbake.lighting.runtime import pack_lighting_block
    from sgbake.render.gl import MeshSsdf
    from sgbake.runtime import load
    from sgbake.usd import _spec as spec
    from sgbake.usd.layer import read_baked
    from sgbake.visibility import load as load_ssdf
    from sgbake.visibility.asset import unpack_atlas

    scene = load(studio.parent)
    baked = read_baked(studio)
    (dome,) = baked.environment.values()
    chain = load_prefiltered(dome.get(spec.PREFILTERED_FILE))
    lobes = [np.asarray(dome.get(n), np.float64) for n in (spec.LOBES_AXIS, spec.LOBES_SHARPNESS, spec.LOBES_AMPLITUDE)]
    want = pack_lighting_block(lobes[0].reshape(-1, 3), lobes[1], lobes[2].reshape(-1, 3), chain.sharpness)
    assert scene.lighting_block == want
    assert len(scene.prefiltered) == len(chain.levels)
    for mip, level in zip(scene.prefiltered, chain.levels):
        assert mip.shape == level.shape[:3] + (4,)
        rounded = level.astype(np.float32).astype(mip.dtype)   # RGBA16F: the EXR's values rounded to half
        assert mip[..., :3].tobytes() == rounded.tobytes()
    (table,) = scene.manifest["brdf"]["tables"]
    lut = load_lut(next(m.get(spec.BRDF_FILE) for m in baked.materials.values() if m.get(spec.BRDF_FILE)))
    assert scene.brdf_tables[table["texture"]][table["layer"]].tobytes() == lut.texture().tobytes()
    assert scene.brdf_info[:12] == np.array([lut.lobe_count, *lut.roughness_range], np.float32).tobytes()
    assert scene.visibility and set(scene.visibility) <= set(baked.meshes)
    for prim, vis in scene.visibility.items():
        asset = load_ssdf(baked.meshes[prim].get(spec.VISIBILITY_FILE))
        ref = MeshSsdf.from_asset(asset, asset.positions)
        assert tuple(vis.tiles) == (ref.tile_size, ref.gutter, ref.stored_resolution, ref.per_row)
        count = vis.entry["sampleCount"]
        v = vis.atlas.astype(np.float64) / np.iinfo(vis.atlas.dtype).max   # what a UNORM sampler returns
        got = unpack_atlas(v * vis.dequantize[0] + vis.dequantize[1], count, *vis.tiles[[0, 3]])
        # float32 constants (the block's) against the EXR's float32 radians
        assert np.allclose(got, unpack_atlas(ref.atlas, count, *vis.tiles[[0, 3]]), rtol=0, atol=2e-6)
    assert scene.bindings["PREFILTERED_MAP"] == {"name": "sgPrefilteredMap", "binding": 1, "set": 0}


def test_the_loader_reads_a_package_through_ar(studio, tmp_path):
    """``sgbake package`` output: the manifest and KTX2 files are package members, read through
    USD's asset resolver, with the same arrays as the folder's; a manifest naming a file outside
    its folder is refused."""
    from click.testing import CliRunner

    from sgbake.cli import cli
    from sgbake.runtime import load

    usdz = tmp_path / "scene.usdz"
    r = CliRunner().invoke(cli, ["package", str(studio), "-o", str(usdz), "-q"])
    assert r.exit_code == 0, r.output
    packed, folder = load(usdz), load(studio)
    assert packed.lighting_block == folder.lighting_block and packed.manifest == folder.manifest
    assert all(a.tobytes() == b.tobytes() for a, b in zip(packed.prefiltered, folder.prefiltered))
    assert all(packed.visibility[p].atlas.tobytes() == v.atlas.tobytes() for p, v in folder.visibility.items())
    copy = tmp_path / "bake"
    shutil.copytree(studio.parent, copy, ignore=shutil.ignore_patterns(".sgbake-cache"))
    manifest = copy / "scene.sgbake.json"
    data = json.loads(manifest.read_text())
    data["brdf"]["textures"][0]["file"] = "../" + data["brdf"]["textures"][0]["file"]
    manifest.write_text(json.dumps(data))
    with pytest.raises(InputError, match="outside its folder"):
        load(copy)


def test_a_light_with_more_lobes_than_the_build_is_an_error(studio):
    from sgbake.runtime import load

    with pytest.raises(UsageError, match="the light has 2 lobes, more than the SGBAKE_LIGHTING_MAX_LOBES = 1"):
        load(studio, max_lobes=1)
    with pytest.raises(UsageError, match="SGBAKE_LIGHTING_MAX_LEVELS"):
        load(studio, max_levels=0)
    assert len(load(studio, max_lobes=2).lighting_block) == 32 * 2 + 4 * 16 + 32   # block size of docs/runtime.md


def test_missing_or_foreign_manifest_is_an_input_error(studio, tmp_path):
    from sgbake.runtime import load

    with pytest.raises(InputError, match="expected one"):
        load(tmp_path)
    copy = tmp_path / "bake"
    shutil.copytree(studio.parent, copy, ignore=shutil.ignore_patterns(".sgbake-cache"))
    manifest = copy / "scene.sgbake.json"
    data = json.loads(manifest.read_text())
    data["manifestVersion"] = 99
    manifest.write_text(json.dumps(data))
    with pytest.raises(InputError, match="manifest version 99"):
        load(copy)
