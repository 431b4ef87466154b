"""The prefiltered EXR, its reader, the GLSL twin on Mesa llvmpipe, the CLI and light.usda."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from sgbake import sphere
from sgbake.errors import AssetError
from sgbake.io.images import read_attributes, write_exr
from sgbake.lighting import bake_environment, load_prefiltered, prefilter, write_prefiltered
from sgbake.lighting.runtime import pack_lighting_block, sg_light_irradiance, sg_light_radiance


@pytest.fixture
def chain_file(tmp_path, sun_map):
    chain = prefilter(sun_map, [256.0, 64.0, 16.0, 4.0], 16)
    return write_prefiltered(tmp_path / "p.exr", chain, source="sun"), chain


def test_header_and_roundtrip(chain_file):
    path, chain = chain_file
    attrs = read_attributes(path)
    assert attrs["sgbake:layout"] == "cube-mip-strip" and attrs["sgbake:content"] == "prefiltered-radiance"
    assert attrs["sgbake:levelSizes"] == [16, 8, 4, 2]
    assert attrs["sgbake:levelSharpness"] == [256.0, 64.0, 16.0, 4.0]
    assert attrs["sgbake:formatVersion"] == 1
    env = load_prefiltered(path)
    np.testing.assert_array_equal(env.sharpness, chain.sharpness)
    for a, b in zip(env.levels, chain.levels):
        np.testing.assert_array_equal(a, b)


def test_sample_at_texel_centres_and_levels(chain_file):
    path, chain = chain_file
    env = load_prefiltered(path)
    dirs = sphere.cube_directions(16).reshape(-1, 3)
    # at a texel centre bilinear filtering returns the texel itself
    np.testing.assert_allclose(env.sample(dirs, 256.0), chain.levels[0].reshape(-1, 3), rtol=1e-6)
    # half way in log(eta) between two levels is their mean
    d = sphere.fibonacci_directions(64)
    mid = env.sample(d, np.sqrt(256.0 * 64.0))
    np.testing.assert_allclose(mid, 0.5 * (env.sample_level(0, d) + env.sample_level(1, d)), rtol=1e-9)
    # outside the range the end levels hold
    np.testing.assert_allclose(env.sample(d, 1e5), env.sample_level(0, d))
    np.testing.assert_allclose(env.sample(d, 1e-3), env.sample_level(3, d))


def test_seamless_sampling_is_continuous_across_edges():
    # a level holding a smooth field of the direction: sampling must be continuous across every
    # face edge and corner (seamless filtering), within the field's change over one texel
    s = 8
    field = lambda d: np.stack([d[..., 0] + 2, d[..., 1] + 2, d[..., 2] + 2], axis=-1)  # noqa: E731
    from sgbake.lighting.chain import PrefilteredEnvironment
    env = PrefilteredEnvironment([field(sphere.cube_directions(s))], [10.0])
    d = sphere.fibonacci_directions(4000)
    err = np.abs(env.sample(d, 10.0) - field(d)).max()
    # bilinear interpolation of a linear function of the direction on the cube: error from the
    # projection's curvature, below (texel 2/8)^2 = 0.06
    assert err < 0.06, err


def test_not_a_chain(tmp_path):
    write_exr(tmp_path / "x.exr", np.ones((4, 8, 3), np.float32))
    with pytest.raises(AssetError, match="x.exr"):
        load_prefiltered(tmp_path / "x.exr")


def test_glsl_parity(gl, chain_file):
    path, _ = chain_file
    env = load_prefiltered(path)
    rng = np.random.default_rng(5)
    dirs = sphere.normalize(rng.normal(size=(512, 3)))
    # include directions exactly on face edges and corners
    dirs[:8] = sphere.normalize(np.array([[1, 1, 0.3], [1, -1, 0.2], [0.2, 1, 1], [1, 1, 1],
                                          [-1, 1, -1], [1, 0.999, 0.1], [0, 0, 1], [0.5, -1, -1]]))
    etas = np.exp(rng.uniform(np.log(1.0), np.log(1000.0), 512))
    axis = sphere.normalize(rng.normal(size=(3, 3)))
    sharp = np.array([2.0, 30.0, 400.0])
    amp = rng.random((3, 3)) + 0.1
    block = pack_lighting_block(axis, sharp, amp, env.sharpness, max_lobes=8, max_levels=8)
    defines = {"SGBAKE_LIGHTING_MAX_LOBES": 8, "SGBAKE_LIGHTING_MAX_LEVELS": 8}
    tex = {"sgPrefilteredMap": {"kind": "cube", "levels": [lv.astype(np.float32) for lv in env.levels]}}
    got = gl.run("sgPrefiltered(dir, eta)", {"dir": dirs, "eta": etas}, output="vec3",
                 includes=("sgbake/lighting.glsl",), textures=tex,
                 uniforms={"SgbakeLighting": block}, defines=defines)
    ref = env.sample(dirs, etas)
    scale = np.abs(ref).max()
    # float32 storage, llvmpipe's 8-bit bilinear weights (1/256 of a texel step) and its corner
    # handling: 1 % of the largest value; typical differences are 1e-4
    assert np.abs(got - ref).max() < 1e-2 * scale, np.abs(got - ref).max() / scale
    assert np.median(np.abs(got - ref)) < 1e-3 * scale
    # the three-level rule (shade.glsl's default) against its twin: the same texel reads, then
    # float32 log / exp, whose relative error (about 1e-6) is far below the reads' 1 %
    from sgbake.render.inputs import Lighting
    from sgbake.render.shade import prefiltered

    got = gl.run("sgPrefilteredQuadratic(dir, eta)", {"dir": dirs, "eta": etas}, output="vec3",
                 includes=("sgbake/lighting.glsl",), textures=tex,
                 uniforms={"SgbakeLighting": block}, defines=defines)
    ref = prefiltered(Lighting(axis, sharp, amp, env), dirs, etas, "quadratic")
    assert np.all(np.isfinite(got))
    assert np.abs(got - ref).max() < 1e-2 * scale, np.abs(got - ref).max() / scale
    assert np.median(np.abs(got - ref)) < 1e-3 * scale
    rad = gl.run("sgLightRadiance(dir)", {"dir": dirs}, output="vec3", includes=("sgbake/lighting.glsl",),
                 textures=tex, uniforms={"SgbakeLighting": block}, defines=defines)
    np.testing.assert_allclose(rad, sg_light_radiance(axis, sharp, amp, dirs), rtol=2e-4, atol=1e-6)
    irr = gl.run("sgLightIrradiance(dir)", {"dir": dirs}, output="vec3", includes=("sgbake/lighting.glsl",),
                 textures=tex, uniforms={"SgbakeLighting": block}, defines=defines)
    # sg.glsl's bound for the Tokuyoshi fit: 2e-6 of each lobe's energy (float32)
    np.testing.assert_allclose(irr, sg_light_irradiance(axis, sharp, amp, dirs), rtol=1e-4, atol=1e-4)


def test_bake_and_usd(tmp_path, sun_map):
    from pxr import Usd

    write_exr(tmp_path / "env.exr", sun_map)
    from sgbake.lighting.params import ChainParams, LightingParams

    res = bake_environment(tmp_path / "env.exr", tmp_path / "out", LightingParams(lobes=4),
                           ChainParams.from_spacing(levels=3, base_size=16))
    assert res.prefiltered_path.exists() and res.usd_path.exists()
    stage = Usd.Stage.Open(str(res.usd_path))
    prim = stage.GetPrimAtPath("/Environment/DomeLight")
    # the authored list (GetAppliedSchemas() lists it only once the schema plug-in is registered)
    listop = prim.GetMetadata("apiSchemas")
    assert "SgbakeEnvironmentAPI" in list(listop.prependedItems) + list(listop.explicitItems)
    assert prim.GetAttribute("inputs:texture:format").Get() == "latlong"
    assert prim.GetAttribute("inputs:texture:file").Get().path == "../env.exr"
    axis = np.array(prim.GetAttribute("sgbake:lobes:axis").Get())
    np.testing.assert_allclose(axis, res.axis, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(np.array(prim.GetAttribute("sgbake:lobes:sharpness").Get()), res.sharpness, rtol=1e-6)
    np.testing.assert_allclose(np.array(prim.GetAttribute("sgbake:lobes:amplitude").Get()), res.amplitude, rtol=1e-6)
    assert prim.GetAttribute("sgbake:prefiltered:file").Get().path == "./prefiltered.exr"
    assert list(prim.GetAttribute("sgbake:prefiltered:sharpness").Get()) == res.level_sharpness
    assert str(prim.GetAttribute("sgbake:lobes:axis").GetTypeName()) == "vector3f[]"
    assert str(prim.GetAttribute("sgbake:lobes:amplitude").GetTypeName()) == "color3f[]"
    assert set(res.errors) >= {"radiance", "irradiance", "gamma"}


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "sgbake", *map(str, args)], capture_output=True,
                          text=True, timeout=300)


def test_cli_json_and_bad_maps(tmp_path, sun_map):
    write_exr(tmp_path / "env.exr", sun_map[::2, ::2].copy())
    proc = _cli("light", tmp_path / "env.exr", "-o", tmp_path / "out", "--lobes", "3", "--levels", "2",
                "--base-size", "8", "--json", "-q")
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["command"] == "light" and summary["lobes"] == 3
    assert len(summary["outputs"]) == 2 and "fit" in summary["timings"]
    assert summary["errors"]["radiance"] < 1.0

    bad = np.ones((16, 32, 3), np.float32)
    bad[2, 3] = np.nan
    write_exr(tmp_path / "nan.exr", bad)
    write_exr(tmp_path / "two.exr", np.ones((16, 32, 2), np.float32))
    data = (tmp_path / "env.exr").read_bytes()
    (tmp_path / "trunc.exr").write_bytes(data[: len(data) // 3])
    for name in ("nan.exr", "two.exr", "trunc.exr"):
        out = tmp_path / f"out-{name}"
        proc = _cli("light", tmp_path / name, "-o", out)
        assert proc.returncode == 1, (name, proc.stderr)
        lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
        assert len(lines) == 1 and name in lines[0] and "Traceback" not in proc.stderr, proc.stderr
        assert not out.exists()
    proc = _cli("light", tmp_path / "env.exr", "-o", tmp_path / "o2", "--lobes", "0")
    assert proc.returncode == 2
