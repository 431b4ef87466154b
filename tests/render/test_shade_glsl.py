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
    # `sgbake render` of a bake shades its specular term from the bake's prefiltered chain, read
    # from the engine output (the manifest's KTX2 cube, sgbake.runtime.load), every level of it;
    # the same scene unbaked has no chain (its lobes are fitted in memory, no visibility).
    import json

    from sgbake.cli import cli
    from sgbake.io.images import read_image
    from sgbake.runtime import load
    from sgbake.scene.examples import build_example
    from tests.scene.material_scenes import TINY_CLI

    scene = build_example("spheres", tmp_path / "ex", detail=0.25)
    runner = CliRunner()
    res = runner.invoke(cli, ["bake", str(scene), "-o", str(tmp_path / "baked"), "-q", *TINY_CLI])
    assert res.exit_code == 0, res.output
    layer = tmp_path / "baked" / "scene.sgbake.usda"

    def preview(source, name):
        out = tmp_path / name
        res = runner.invoke(cli, ["render", str(source), "-o", str(out), "--size", "32x24", "--json", "-q",
                                  "--background", "none"])
        assert res.exit_code == 0, res.output
        return read_image(out)[0], json.loads(res.stdout.strip().splitlines()[-1])

    baked, summary = preview(layer, "baked.exr")
    levels = load(layer).manifest["lighting"]["prefiltered"]["levelSharpness"]
    assert summary["prefiltered_levels"] == len(levels) > 1
    cov = baked[..., 3] > 0
    assert cov.sum() > 100 and np.isfinite(baked).all() and baked[cov][:, :3].max() > 0
    unbaked, summary = preview(scene, "unbaked.exr")
    assert "prefiltered_levels" not in summary and np.isfinite(unbaked).all()


def test_cli_preview_reads_every_visibility_domain(tmp_path):
    # `sgbake render` of a layer baked with texel-domain (lightmap) or volume-domain (probe grid)
    # visibility must shade with those assets, not as if unoccluded: on the `diffuse` example
    # (objects resting on a ground under a sky with a sun) each domain must land closer to the
    # Monte Carlo reference than the bake without visibility. Measured (32x24, 64 spp, detail
    # 0.25: a ground of 8 x 8 cells, a box of 12 triangles): none 0.225, vertex 0.186, texel 0.115,
    # volume 0.134 (0.129 with probes on the ground moved in front of it, 0.200 when the one under
    # the box moved into it too: docs/visibility.md); bounds 0.7 x none for the lightmap and the
    # grid, below none for the vertices (their samples are the coarse mesh's corners).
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
