"""``sgbake.runtime.load``: a bake read from its manifest and KTX2 files alone gives the arrays and
block bytes the render path (``sgbake.render.scene_input``, which reads the layer and the EXRs)
uploads, and refuses a light the shader build cannot hold."""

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


def test_loaded_arrays_equal_what_the_render_path_uploads(studio):
    from sgbake.lighting.runtime import pack_lighting_block
    from sgbake.render.scene_input import load_inputs, preview_lighting, preview_lut, preview_visibility
    from sgbake.runtime import load
    from sgbake.scene.read import read_scene
    from sgbake.visibility.asset import unpack_atlas

    scene = load(studio.parent)
    inputs = load_inputs(studio)
    lighting = preview_lighting(inputs)
    chain = lighting.prefiltered
    want = pack_lighting_block(lighting.axis, lighting.sharpness, lighting.amplitude, chain.sharpness,
                               scale=lighting.scale)
    assert scene.lighting_block == want
    assert len(scene.prefiltered) == len(chain.levels)
    for mip, level in zip(scene.prefiltered, chain.levels):
        assert mip.shape == level.shape[:3] + (4,)
        rounded = level.astype(np.float32).astype(mip.dtype)   # RGBA16F: the EXR's values rounded to half
        assert mip[..., :3].tobytes() == rounded.tobytes()
    lut = preview_lut(inputs, lighting)
    (table,) = scene.manifest["brdf"]["tables"]
    assert scene.brdf_tables[table["texture"]][table["layer"]].tobytes() == lut.texture().tobytes()
    assert scene.brdf_info[:12] == np.array([lut.lobe_count, *lut.roughness_range], np.float32).tobytes()
    order = [m.path for m in read_scene(studio).meshes]   # the render inputs' mesh order
    ssdf = dict(zip(order, preview_visibility(inputs)))
    assert scene.visibility and set(scene.visibility) <= set(ssdf)
    for prim, vis in scene.visibility.items():
        ref = ssdf[prim]
        assert tuple(vis.tiles) == (ref.tile_size, ref.gutter, ref.stored_resolution, ref.per_row)
        count = vis.entry["sampleCount"]
        v = vis.atlas.astype(np.float64) / np.iinfo(vis.atlas.dtype).max   # what a UNORM sampler returns
        got = unpack_atlas(v * vis.dequantize[0] + vis.dequantize[1], count, *vis.tiles[[0, 3]])
        # float32 constants (the block's) against the preview's float32 radians
        assert np.allclose(got, unpack_atlas(ref.atlas, count, *vis.tiles[[0, 3]]), rtol=0, atol=2e-6)
    assert scene.bindings["PREFILTERED_MAP"] == {"name": "sgPrefilteredMap", "binding": 1, "set": 0}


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
