"""shade.glsl and the standalone example compile for every profile, and the CLI's contract."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest
from click.testing import CliRunner

from sgbake.glsl.bundle import PROFILES, bundle


#: Every variant shade.glsl keeps (docs/decisions/030-runtime-variants.md): no define (the
#: defaults), each name of each family, and the two families' non-default names together.
VARIANTS = [{}, {"SGBAKE_SHADE_IRRADIANCE_TOKUYOSHI": 1}, {"SGBAKE_SHADE_IRRADIANCE_COSINE_SG": 1},
            {"SGBAKE_SHADE_BLEND_QUADRATIC": 1}, {"SGBAKE_SHADE_BLEND_SQRT": 1},
            {"SGBAKE_SHADE_IRRADIANCE_COSINE_SG": 1, "SGBAKE_SHADE_BLEND_SQRT": 1},
            {"SGBAKE_SHADE_OCCLUDERS": 1}, {"SGBAKE_SHADE_OCCLUDERS": 1, "SGBAKE_OCCLUDERS_MAX": 16,
                                            "SGBAKE_SHADE_BLEND_SQRT": 1}]


def _glslang(glslang, tmp_path, src, stage):
    path = tmp_path / f"shader.{stage}"
    path.write_text(src)
    return subprocess.run([glslang, str(path)], capture_output=True, text=True)


@pytest.mark.parametrize("profile", PROFILES)
@pytest.mark.parametrize("entry, stage", [("examples/sgbake_example.frag", "frag"),
                                          ("examples/sgbake_example.vert", "vert")])
@pytest.mark.parametrize("defines", VARIANTS + [{"SGBAKE_EXAMPLE_SSDF_VERTEX": 1},
                                                {"SGBAKE_EXAMPLE_SSDF_VERTEX": 1, "SGBAKE_EXAMPLE_SSDF_TEXEL": 1,
                                                 "SGBAKE_EXAMPLE_SSDF_VOLUME": 1, "SGBAKE_SHADE_BLEND_SQRT": 1,
                                                 "SGBAKE_SHADE_OCCLUDERS": 1}])
def test_compiles(glslang, tmp_path, profile, entry, stage, defines):
    res = _glslang(glslang, tmp_path, bundle(entry, profile, defines=defines), stage)
    assert res.returncode == 0, res.stdout + res.stderr


@pytest.mark.parametrize("defines, replacement", [
    ({"SGBAKE_SHADE_IRRADIANCE": 1}, "SGBAKE_SHADE_IRRADIANCE_TOKUYOSHI"),
    ({"SGBAKE_SHADE_IRRADIANCE": 0}, "SGBAKE_SHADE_IRRADIANCE_COSINE_SG"),
    ({"SGBAKE_SHADE_PREFILTERED": 2}, "SGBAKE_SHADE_BLEND_QUADRATIC"),
    ({"SGBAKE_SHADE_PREFILTERED": 1}, "SGBAKE_SHADE_BLEND_SQRT"),
    ({"SGBAKE_SHADE_BLEND_QUADRATIC": 1, "SGBAKE_SHADE_BLEND_SQRT": 1}, "at most one SGBAKE_SHADE_BLEND_"),
    ({"SGBAKE_SHADE_IRRADIANCE_TOKUYOSHI": 1, "SGBAKE_SHADE_IRRADIANCE_COSINE_SG": 1},
     "at most one SGBAKE_SHADE_IRRADIANCE_"),
])
def test_old_spellings_and_conflicts_stop_the_compile(glslang, tmp_path, defines, replacement):
    # The numbered switches of earlier releases are refused with #error naming what replaces
    # them (not silently ignored: an engine that still sets SGBAKE_SHADE_PREFILTERED 1 would
    # otherwise get the default blend without noticing); so are two names of one family.
    res = _glslang(glslang, tmp_path, bundle("examples/sgbake_example.frag", "450", defines=defines), "frag")
    assert res.returncode != 0
    assert replacement in res.stdout + res.stderr, res.stdout


def test_tonemap_and_metrics_basics():
    from sgbake.render.metrics import relative_rmse, ssim
    from sgbake.render.tonemap import srgb_oetf, tonemap

    # sRGB OETF at its published points (IEC 61966-2-1): 0 -> 0, 1 -> 1, 0.0031308 -> 0.04045.
    np.testing.assert_allclose(srgb_oetf([0.0, 0.0031308, 1.0]), [0.0, 0.04045, 1.0], atol=1e-5)
    assert np.all(np.diff(tonemap(np.linspace(0, 100, 50)[:, None] * np.ones(3))[:, 0]) >= 0)
    rng = np.random.default_rng(0)
    a = rng.uniform(0, 1, (32, 32, 3))
    assert relative_rmse(a, a) == 0.0 and abs(ssim(a, a) - 1.0) < 1e-12
    # 10 % everywhere is a relative RMSE of exactly 0.1
    assert abs(relative_rmse(1.1 * a, a) - 0.1) < 1e-12
    assert ssim(a + rng.normal(0, 0.3, a.shape), a) < 0.9


def test_cli_errors(tmp_path):
    from sgbake.cli import cli

    runner = CliRunner()
    res = runner.invoke(cli, ["render", str(tmp_path / "missing.usda"), "-o", str(tmp_path / "x.png")])
    assert res.exit_code == 1 and "missing.usda" in res.output
    res = runner.invoke(cli, ["render", "a.usda", "-o", str(tmp_path / "x.jpg")])
    assert res.exit_code == 2 and ".exr or .png" in res.output
    # (a bare "12" is a 12 x 12 frame since the shared WxH option type)
    for size in ("abc", "12x0"):
        res = runner.invoke(cli, ["render", "a.usda", "-o", str(tmp_path / "x.png"), "--size", size])
        assert res.exit_code == 2 and "--size" in res.output


def test_cli_reference_and_compare(tmp_path):
    # End to end on a generated example: a reference render, then the same render compared with
    # it (same seed, so every metric is exact: relative RMSE 0, SSIM 1) and its heat map written.
    import json

    from sgbake.cli import cli
    from sgbake.io.images import read_image
    from sgbake.scene.examples import build_example

    scene = build_example("spheres", tmp_path / "ex", detail=0.25)
    runner = CliRunner()
    ref = tmp_path / "ref.exr"
    res = runner.invoke(cli, ["render", str(scene), "-o", str(ref), "--reference", "--spp", "2", "--size", "32x24", "-q"])
    assert res.exit_code == 0, res.output
    img, attrs = read_image(ref)
    assert img.shape == (24, 32, 4) and img[..., 3].sum() > 0 and np.all(np.isfinite(img))
    res = runner.invoke(cli, ["render", str(scene), "-o", str(tmp_path / "again.png"), "--reference", "--spp", "2",
                              "--size", "32x24", "--compare", str(ref), "--json", "-q"])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout.strip().splitlines()[-1])
    assert summary["metrics"]["relative_rmse"] == 0.0 and abs(summary["metrics"]["ssim"] - 1.0) < 1e-9
    assert (tmp_path / "again-error.png").exists()
    res = runner.invoke(cli, ["render", str(scene), "-o", str(ref), "--reference", "--spp", "2", "--size", "32x24"])
    assert res.exit_code == 2 and "--overwrite" in res.output


def test_cli_preview_reads_the_baked_chain(tmp_path):
    # The preview of a layer that carries sgbake:lobes:* and sgbake:prefiltered:file (texture
    # units, asset contract "Radiance units"): both go through sgLightScale, so doubling the
    # DomeLight's intensity must double every pixel, the specular term from the chain included
    # (float32: 1e-5 relative). Without the chain file the spheres lose their specular term.
    import json

    from pxr import Sdf, Usd, UsdLux

    from sgbake.cli import cli
    from sgbake.io.images import read_image
    from sgbake.lighting import fit_mixture, load_environment, write_prefiltered
    from sgbake.lighting.prefilter import PrefilteredChain
    from sgbake.render.inputs import prefiltered_from_latlong
    from sgbake.scene.examples import build_example
    from sgbake.scene.read import read_scene

    scene = build_example("spheres", tmp_path / "ex", detail=0.25)
    info = read_scene(scene)
    env, _ = load_environment(info.dome.texture, rotate=info.dome.rotation_y)
    fit = fit_mixture(np.asarray(env, np.float64), lobes=4)
    chain = prefiltered_from_latlong(env, base_size=32, levels=6)
    write_prefiltered(tmp_path / "ex" / "prefiltered.exr", PrefilteredChain(chain.levels, chain.sharpness))
    stage = Usd.Stage.Open(str(scene))
    dome = stage.GetPrimAtPath(info.dome.path)
    dome.CreateAttribute("sgbake:lobes:axis", Sdf.ValueTypeNames.Vector3fArray).Set(
        [tuple(map(float, a)) for a in fit.axis])
    dome.CreateAttribute("sgbake:lobes:sharpness", Sdf.ValueTypeNames.FloatArray).Set(
        [float(e) for e in fit.sharpness])
    dome.CreateAttribute("sgbake:lobes:amplitude", Sdf.ValueTypeNames.Color3fArray).Set(
        [tuple(map(float, a)) for a in fit.amplitude])
    dome.CreateAttribute("sgbake:prefiltered:file", Sdf.ValueTypeNames.Asset).Set(Sdf.AssetPath("./prefiltered.exr"))
    stage.GetRootLayer().Save()
    runner = CliRunner()

    def preview(name, intensity):
        UsdLux.DomeLight(stage.GetPrimAtPath(info.dome.path)).GetIntensityAttr().Set(float(intensity))
        stage.GetRootLayer().Save()
        out = tmp_path / name
        res = runner.invoke(cli, ["render", str(scene), "-o", str(out), "--size", "32x24", "--json", "-q"])
        assert res.exit_code == 0, res.output
        return read_image(out)[0], json.loads(res.stdout.strip().splitlines()[-1])

    one, summary = preview("one.exr", 1.0)
    two, _ = preview("two.exr", 2.0)
    assert summary["prefiltered_levels"] == 6
    cov = one[..., 3] > 0
    assert cov.sum() > 100 and one[cov][:, :3].max() > 0
    np.testing.assert_allclose(two[cov][:, :3], 2.0 * one[cov][:, :3], rtol=1e-5, atol=1e-7)
    dome.GetAttribute("sgbake:prefiltered:file").Set(Sdf.AssetPath(""))
    diffuse, summary = preview("diffuse.exr", 1.0)
    assert "prefiltered_levels" not in summary
    assert np.all(diffuse[cov][:, :3] <= one[cov][:, :3] + 1e-6) and diffuse[cov][:, :3].sum() < one[cov][:, :3].sum()


def test_cli_preview_reads_every_visibility_domain(tmp_path):
    # `sgbake render` of a layer baked with texel-domain (lightmap) or volume-domain (probe grid)
    # visibility must shade with those assets, not as if unoccluded: on the `diffuse` example
    # (objects resting on a ground under a sky with a sun) each domain must land closer to the
    # Monte Carlo reference than the bake without visibility. Measured (32x24, 64 spp, detail
    # 0.25: a ground of 8 x 8 cells, a box of 12 triangles): none 0.225, vertex 0.186, texel 0.115,
    # volume 0.134; bounds 0.7 x none for the lightmap and the grid, below none for the vertices
    # (their samples are the coarse mesh's corners).
    import json

    from sgbake.cli import cli
    from sgbake.scene.examples import build_example

    scene = build_example("diffuse", tmp_path / "ex", detail=0.25)
    runner = CliRunner()
    ref = tmp_path / "ref.exr"
    res = runner.invoke(cli, ["render", str(scene), "-o", str(ref), "--reference", "--spp", "64", "--size", "32x24", "-q"])
    assert res.exit_code == 0, res.output
    errors = {}
    for domain in ("none", "vertex", "texel", "volume"):
        baked = tmp_path / f"baked-{domain}"
        args = ["bake", str(scene), "-o", str(baked), "--visibility", domain, "--ssdf-resolution", "8", "-q"]
        if domain == "texel":
            args += ["--lightmap-size", "32"]
        res = runner.invoke(cli, args)
        assert res.exit_code == 0, res.output
        res = runner.invoke(cli, ["render", str(baked / "scene.sgbake.usda"), "-o", str(tmp_path / f"{domain}.exr"),
                                  "--size", "32x24", "--compare", str(ref), "--json", "-q"])
        assert res.exit_code == 0, res.output
        summary = json.loads(res.stdout.strip().splitlines()[-1])
        expected = [None] * 3 if domain == "none" else [domain] * 3
        assert summary["visibility_domains"] == expected, summary["visibility_domains"]
        errors[domain] = summary["metrics"]["relative_rmse"]
    assert errors["vertex"] < errors["none"], errors
    for domain in ("texel", "volume"):
        assert errors[domain] < 0.7 * errors["none"], errors
