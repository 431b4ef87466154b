"""`sgbake bake` end to end on the three examples: plans, skips, cache, safe concurrent use."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
from click.testing import CliRunner

from sgbake.cli import cli
from sgbake.scene.bake import bake_scene
from sgbake.scene.validate import validate

from .conftest import TINY_CLI, assert_same_assets, copy_baked, tiny_options


@pytest.mark.parametrize("name", ["spheres", "studio", "diffuse"])
def test_every_example_bakes_and_validates_clean(baked, name):
    layer, folder, _ = baked[name]
    report = validate(layer)
    assert report.valid, report.to_text()
    assert report.checked["lights"] == 1 and report.checked["meshes"] >= 2


def test_baked_layer_reads_without_the_plugin(baked):
    # A fresh interpreter that never imports sgbake: values are authored, so they read by name.
    import subprocess
    import sys

    layer = baked["spheres"][0]
    code = ("from pxr import Usd; s = Usd.Stage.Open(%r); d = s.GetPrimAtPath('/World/Lights/Environment'); "
            "print(len(d.GetAttribute('sgbake:lobes:axis').Get()), "
            "d.GetAttribute('sgbake:prefiltered:file').Get().resolvedPath != '')" % str(layer))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["2", "True"]  # TINY: 2 lobes; the chain file resolves


def test_dry_run_of_diffuse_scene_shows_specular_stages_skipped(example_scenes, tmp_path, needs_lighting):
    args = ["bake", str(example_scenes["diffuse"]), "-o", str(tmp_path / "out"), "--dry-run", *TINY_CLI]
    text = CliRunner().invoke(cli, args)
    assert text.exit_code == 0, text.output
    lines = {line.split()[1]: line for line in text.output.splitlines()}
    assert lines["prefiltered"].startswith("skip") and "no specular material" in lines["prefiltered"]
    assert lines["brdf"].startswith("skip") and "no specular material" in lines["brdf"]
    assert lines["lighting"].startswith("bake")
    machine = CliRunner().invoke(cli, args + ["--json"])
    plan = {s["name"]: s for s in json.loads(machine.output)["plan"]}
    assert plan["prefiltered"]["action"] == "skip" and plan["brdf"]["action"] == "skip"
    assert not (tmp_path / "out" / "scene.sgbake.usda").exists()  # a dry run writes nothing


def test_unchanged_second_bake_does_no_stage_work(baked, tmp_path):
    layer, scene, out = copy_baked(baked["spheres"], tmp_path)
    first_seconds = baked["spheres"][2]
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        report = bake_scene(scene, out, tiny_options(), jobs=1)
        times.append(time.perf_counter() - t0)
        assert report.ran == []
    assert all(s["action"] in ("cached", "skip") for s in report.summary()["stages"])
    # An unchanged second bake takes at most 10 % of the first (best of 3, under load).
    assert min(times) <= 0.10 * first_seconds, (times, first_seconds)
    assert validate(report.layer).valid


def _set_roughness(scene_path, material, value):
    from pxr import Usd, UsdShade

    stage = Usd.Stage.Open(str(scene_path))
    shader = UsdShade.Shader(stage.GetPrimAtPath(f"{material}/PreviewSurface"))
    shader.GetInput("roughness").Set(float(value))
    stage.Save()


def test_roughness_change_reruns_only_what_depends_on_it(baked, tmp_path):
    layer, scene, out = copy_baked(baked["spheres"], tmp_path)
    before = validate(layer)
    assert before.valid
    # Every sphere turns smooth: the chain's lower end moves, so only the chain re-runs (not the lobe fit);
    # the BRDF table (all roughness) and every SSDF are reused.
    for i, name in enumerate(("Rough05", "Rough25", "Rough45", "Rough70", "Rough95")):
        _set_roughness(scene, f"/World/Materials/{name}", 0.02 + 0.01 * i)
    stale = validate(layer)
    assert {p.code for p in stale.problems} == {"stale"}  # the old layer knows it is out of date
    report = bake_scene(scene, out, tiny_options(), jobs=1)
    assert report.ran == ["prefiltered"]
    assert validate(report.layer).valid
    # A change that keeps the chain's rungs re-runs nothing.
    _set_roughness(scene, "/World/Materials/Rough45", 0.045)
    assert bake_scene(scene, out, tiny_options(), jobs=1).ran == []


def test_a_second_concurrent_bake_fails_with_a_clear_message(baked, tmp_path):
    from sgbake.scene.lock import bake_lock

    layer, scene, out = copy_baked(baked["studio"], tmp_path)
    with bake_lock(out):
        result = CliRunner().invoke(cli, ["bake", str(scene), "-o", str(out), *TINY_CLI])
    assert result.exit_code == 1
    assert "another sgbake bake is writing this folder" in result.output and "pid" in result.output
    # Released: the same bake now succeeds.
    result = CliRunner().invoke(cli, ["bake", str(scene), "-o", str(out), *TINY_CLI])
    assert result.exit_code == 0, result.output


@pytest.mark.slow  # two spawned workers import numba, pxr and Embree: about 20 s on 2 shared cores
def test_process_pool_gives_the_same_bytes_as_inline(baked, tmp_path):
    # The same scene file both ways (assets record their source mesh's path in their header).
    layer, scene, _ = copy_baked(baked["studio"], tmp_path)
    inline, pooled = tmp_path / "inline", tmp_path / "pooled"
    assert len(bake_scene(scene, inline, tiny_options(), jobs=1).ran) >= 2
    report = bake_scene(scene, pooled, tiny_options(), jobs=2)
    assert len(report.ran) >= 2
    assert_same_assets(inline, pooled)


def test_bad_inputs_exit_codes(tmp_path, example_scenes):
    missing = CliRunner().invoke(cli, ["bake", str(tmp_path / "nope.usda"), "-o", str(tmp_path / "o")])
    assert missing.exit_code == 1 and "nope.usda" in missing.output
    bad = CliRunner().invoke(cli, ["bake", str(example_scenes["studio"]), "-o", str(tmp_path / "o"), "--max-error", "-1"])
    assert bad.exit_code == 2 and "--max-error" in bad.output
    bad = CliRunner().invoke(cli, ["bake", str(example_scenes["studio"]), "-o", str(tmp_path / "o"),
                                   "--visibility", "texel", "--lightmap-size", "2"])
    assert bad.exit_code == 2 and "--lightmap-size" in bad.output and len(bad.output.strip().splitlines()) == 1
    assert not (tmp_path / "o" / "scene.sgbake.usda").exists()


def test_readme_commands_example_then_bake(tmp_path, needs_lighting):
    runner = CliRunner()
    made = runner.invoke(cli, ["example", "studio", "-o", str(tmp_path / "studio"), "--detail", "0.25"])
    assert made.exit_code == 0, made.output
    baked = runner.invoke(cli, ["bake", str(tmp_path / "studio" / "scene.usda"), "-o", str(tmp_path / "baked"),
                                "-j", "1", "--json", *TINY_CLI])
    assert baked.exit_code == 0, baked.output
    doc = json.loads(baked.output.splitlines()[-1])
    layer = tmp_path / "baked" / "scene.sgbake.usda"
    assert doc["layer"] == str(layer) and str(layer) in doc["outputs"]
    assert set(doc["ran"]) >= {"lighting", "brdf:ggx"} and "total" in doc["timings"]
    assert all(p.startswith(str(tmp_path / "baked")) for p in doc["outputs"])
    assert validate(layer).valid
    # Asset paths in the layer are relative to it.
    text = layer.read_text()
    assert "@./assets/" in text and str(tmp_path) not in text


def test_layer_values_equal_the_stage_results(baked):
    # What the layer says is what the stages computed (float32 storage: 1e-7 relative).
    import json as _json

    from sgbake.scene.cache import Cache
    from sgbake.usd.layer import read_baked

    layer, folder, _ = baked["spheres"]
    data = read_baked(layer)
    (dome,) = data.environment.values()
    from sgbake.usd.layer import read_layer_data

    keys = _json.loads(read_layer_data(layer)["stages"])
    cache = Cache(folder / ".sgbake-cache")
    result = _json.loads((cache.entry(keys["lighting"]) / "result.json").read_text())
    np.testing.assert_allclose(dome["sgbake:lobes:axis"], result["axis"], rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(dome["sgbake:lobes:sharpness"], result["sharpness"], rtol=1e-6)
    np.testing.assert_allclose(dome["sgbake:lobes:amplitude"], result["amplitude"], rtol=1e-6)
    result = _json.loads((cache.entry(keys["prefiltered"]) / "result.json").read_text())
    np.testing.assert_allclose(dome["sgbake:prefiltered:sharpness"], result["level_sharpness"], rtol=1e-7)
    from sgbake.io.images import read_attributes

    header = read_attributes(dome["sgbake:prefiltered:file"])
    np.testing.assert_allclose(header["sgbake:levelSharpness"], result["level_sharpness"], rtol=1e-12)
    models = {m["sgbake:brdf:model"] for m in data.materials.values()}
    assert models == {"ggx", "diffuse"}
    domains = {p: m["sgbake:visibility:domain"] for p, m in data.meshes.items()}
    assert domains["/World/Geometry/Ground"] == "vertex"  # the spheres shadow the ground


@pytest.mark.slow  # spawned workers import numba, pxr and Embree
def test_probe_volume_split_into_chunks_across_the_pool(baked, tmp_path, monkeypatch):
    # A probe grid is baked as sample chunks spread over the executor (issue 6, item 7); every
    # probe's SSDF depends only on that probe, so the assets equal the one-chunk bake's bytes.
    import sgbake.visibility as visibility
    from sgbake.scene import tasks

    layer, scene, _ = copy_baked(baked["studio"], tmp_path)
    whole, chunked = tmp_path / "whole", tmp_path / "chunked"
    bake_scene(scene, whole, tiny_options(visibility="volume"), jobs=1)

    handed = []  # chunk counts the executor was handed
    real_mapper = tasks.chunk_mapper

    def spying_mapper(executor):
        inner = real_mapper(executor)

        def map_chunks(fn, args):
            handed.append(len(args))
            return inner(fn, args)
        return map_chunks

    monkeypatch.setattr(visibility, "CHUNK_SAMPLES", 50)
    monkeypatch.setattr(tasks, "chunk_mapper", spying_mapper)
    report = bake_scene(scene, chunked, tiny_options(visibility="volume"), jobs=2)
    assert any(name.startswith("visibility") for name in report.ran)
    assert len(handed) == 1 and handed[0] > 1  # one grid, several chunks through the pool
    assert_same_assets(whole, chunked)
