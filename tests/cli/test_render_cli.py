"""``sgbake render``: the reference's progress reaches 100 %, seeds and spp do what they say, the GL
preview's options change the image, ``--compare`` measures against a real reference."""

from __future__ import annotations

import numpy as np
import pytest

from .conftest import sgbake


def _image(path):
    from sgbake.io.images import read_image

    return read_image(path)[0]


@pytest.fixture(scope="module")
def reference(baked, tmp_path_factory):
    """A 24x16 Monte Carlo reference of the baked spheres (2 spp), with its progress lines."""
    out = tmp_path_factory.mktemp("ref") / "ref.exr"
    r = sgbake("render", baked, "-o", out, "--reference", "--spp", "2", "--seed", "1", "--size", "24x16",
               "--progress", "lines", "--json")
    assert r.exit_code == 0, r
    return out, r


def test_reference_progress_counts_samples_and_reaches_100_percent(reference):
    out, r = reference
    image = _image(out)
    covered = int(np.count_nonzero(image[..., 3] > 0))
    assert 0 < covered < 24 * 16  # the ground and spheres do not fill the frame: pixels != samples
    samples = r.json["reference_samples"]
    assert samples == {"done": covered * 2, "total": covered * 2}
    lines = [x for x in r.stderr.splitlines() if x.startswith("sgbake: reference: ")]
    assert lines and lines[-1].startswith(f"sgbake: reference: {covered * 2}/{covered * 2} samples (100%)")
    from sgbake.io.images import read_attributes

    assert read_attributes(out)["sgbake:spp"] == 2 and r.json["size"] == [24, 16]


def test_reference_seed_and_spp(baked, reference, tmp_path):
    out, _ = reference
    same = tmp_path / "same.exr"
    other = tmp_path / "other.exr"
    more = tmp_path / "more.exr"
    for path, seed, spp in ((same, "1", "2"), (other, "2", "2"), (more, "1", "4")):
        r = sgbake("render", baked, "-o", path, "--reference", "--spp", spp, "--seed", seed, "--size", "24x16",
                   "-q")
        assert r.exit_code == 0 and r.stderr == ""  # -q: no progress at all
    assert np.array_equal(_image(same), _image(out))  # deterministic for a seed
    assert not np.array_equal(_image(other), _image(out))
    a, b, c = _image(out)[..., :3], _image(other)[..., :3], _image(more)[..., :3]
    # two 2-spp estimates differ by noise; the 4-spp one is closer to their mean than they are
    # to each other (its variance is half of one 2-spp estimate's)
    spread = np.mean((a - b) ** 2)
    assert spread > 0 and np.mean((c - 0.5 * (a + b)) ** 2) < spread


def test_preview_compare_error_map_irradiance(baked, reference, tmp_path, gl):
    ref, _ = reference
    out = tmp_path / "gl.exr"
    r = sgbake("render", baked, "-o", out, "--size", "24x16", "--compare", ref, "--json", "-q")
    assert r.exit_code == 0, r
    metrics = r.json["metrics"]
    assert 0 < metrics["relative_rmse"] < 1.0 and 0 < metrics["ssim"] <= 1
    assert (tmp_path / "gl-error.png").is_file() and str(tmp_path / "gl-error.png") in r.json["outputs"]
    heat = tmp_path / "heat.png"
    cos = tmp_path / "cos.exr"
    r = sgbake("render", baked, "-o", cos, "--size", "24x16", "--irradiance", "cosine", "--compare", ref,
               "--error-map", heat, "--json", "-q")
    assert r.exit_code == 0 and heat.is_file() and not (tmp_path / "cos-error.png").exists()
    assert not np.allclose(_image(cos), _image(out))  # a different diffuse irradiance form
    wrong = sgbake("render", baked, "-o", tmp_path / "w.exr", "--size", "16x16", "--compare", ref)
    assert wrong.exit_code == 2 and "is 24x16, the render is 16x16" in wrong.stderr


def test_preview_quality_tiers(baked, reference, tmp_path, gl):
    """--quality picks the runtime's tier: FAST is a different image (cosine irradiance, one-fetch
    blend; its error against the reference is measured in benchmarks/runtime_tiers.py, this
    reference is too noisy to rank tiers); an explicit --irradiance overrides the tier's."""
    ref, _ = reference
    errors, images = {}, {}
    for tier in ("fast", "default"):
        out = tmp_path / f"{tier}.exr"
        r = sgbake("render", baked, "-o", out, "--size", "24x16", "--quality", tier, "--compare", ref, "--json", "-q")
        assert r.exit_code == 0 and r.json["quality"] == tier, r
        errors[tier], images[tier] = r.json["metrics"]["relative_rmse"], _image(out)
    assert not np.allclose(images["fast"], images["default"])
    assert errors["default"] < 1.0 and errors["fast"] < 1.0
    r = sgbake("render", baked, "-o", tmp_path / "ft.exr", "--size", "24x16", "--quality", "fast",
               "--irradiance", "tokuyoshi", "-q")
    assert r.exit_code == 0 and not np.allclose(_image(tmp_path / "ft.exr"), images["fast"])
    bad = sgbake("render", baked, "-o", tmp_path / "x.exr", "--quality", "ultra")
    assert bad.exit_code == 2 and "--quality" in bad.stderr


def test_preview_exposure_tonemap_overwrite(baked, tmp_path, gl):
    from PIL import Image

    def png(name, *extra):
        path = tmp_path / name
        r = sgbake("render", baked, "-o", path, "--size", "24x16", "-q", *extra)
        assert r.exit_code == 0, r
        return np.asarray(Image.open(path), np.float64)[..., :3]

    base = png("base.png")
    bright = png("bright.png", "--exposure", "1")
    clamp = png("clamp.png", "--tonemap", "clamp")
    reinhard = png("reinhard.png", "--tonemap", "reinhard")
    assert bright.mean() > base.mean() + 1  # one stop brighter, 8-bit values
    assert not np.array_equal(clamp, base) and not np.array_equal(reinhard, base)
    refused = sgbake("render", baked, "-o", tmp_path / "base.png", "--size", "24x16")
    assert refused.exit_code == 2 and "--overwrite" in refused.stderr
    again = sgbake("render", baked, "--output", tmp_path / "base.png", "--size", "12x8", "--overwrite", "-q")
    assert again.exit_code == 0 and Image.open(tmp_path / "base.png").size == (12, 8)


def test_preview_camera_and_lobes_of_an_unbaked_scene(spheres, tmp_path, gl):
    from sgbake.io.images import read_image

    default = tmp_path / "default.exr"
    named = tmp_path / "named.exr"
    r = sgbake("render", spheres, "-o", default, "--size", "16x12", "--lobes", "2")
    assert r.exit_code == 0, r
    assert "fitting them in memory" in r.stderr  # the input scene carries no lobes
    r = sgbake("render", spheres, "-o", named, "--size", "16x12", "--lobes", "2", "--camera", "/World/Camera", "-q")
    assert r.exit_code == 0, r
    assert np.array_equal(read_image(default)[0], read_image(named)[0])  # the scene's first camera
    four = tmp_path / "four.exr"
    assert sgbake("render", spheres, "-o", four, "--size", "16x12", "--lobes", "4", "-q").exit_code == 0
    assert not np.allclose(read_image(four)[0], read_image(default)[0])
    bad = sgbake("render", spheres, "-o", tmp_path / "bad.exr", "--size", "16x12", "--camera", "/World/Nope")
    assert bad.exit_code in (1, 2) and "/World/Nope" in bad.stderr


def test_background_shows_the_environment_where_no_surface_is(baked, tmp_path, gl):
    """Uncovered pixels: the source map's texel along the camera ray (env), the map averaged
    (blur: within the map's range, smoother), or 0 (none); covered pixels and alpha unchanged."""
    from sgbake.io.images import read_image
    from sgbake.render.scene_input import load_inputs
    from sgbake.sphere import direction_to_latlong

    images = {}
    for mode in ("env", "blur", "none"):
        path = tmp_path / f"{mode}.exr"
        r = sgbake("render", baked, "-o", path, "--size", "24x16", "--background", mode, "-q")
        assert r.exit_code == 0, r
        images[mode] = read_image(path)[0]
    miss = images["none"][..., 3] == 0
    assert miss.any() and (~miss).any()
    for mode in ("env", "blur"):
        np.testing.assert_array_equal(images[mode][~miss], images["none"][~miss])
        np.testing.assert_array_equal(images[mode][..., 3], images["none"][..., 3])
    assert np.all(images["none"][miss, :3] == 0)
    inputs = load_inputs(baked)
    _, dirs = inputs.camera.rays(24, 16)
    env = inputs.environment
    u, v = direction_to_latlong(dirs.reshape(16, 24, 3)[miss])
    h, w = env.shape[:2]
    texel = env[np.clip((v * h).astype(int), 0, h - 1), np.clip((u * w).astype(int), 0, w - 1)]
    np.testing.assert_allclose(images["env"][miss, :3], texel, rtol=1e-5, atol=1e-6)
    blur = images["blur"][miss, :3]
    assert blur.min() >= env.min() - 1e-6 and blur.max() <= env.max() + 1e-6
    assert blur.std() < images["env"][miss, :3].std() + 1e-9  # averaged: no more varied than the map


def test_preview_supersample(baked, tmp_path, gl):
    """--supersample k renders k x k sub-pixels and averages them; auto keeps an untextured scene
    at one sample a pixel (the spheres: no texture)."""
    auto, two, big = tmp_path / "auto.exr", tmp_path / "two.exr", tmp_path / "big.exr"
    r = sgbake("render", baked, "-o", auto, "--size", "24x16", "--json", "-q")
    assert r.exit_code == 0 and r.json["supersample"] == 1, r
    r = sgbake("render", baked, "-o", two, "--size", "24x16", "--supersample", "2", "--json", "-q")
    assert r.exit_code == 0 and r.json["supersample"] == 2, r
    r = sgbake("render", baked, "-o", big, "--size", "48x32", "--supersample", "1", "-q", "--background", "none")
    assert r.exit_code == 0, r
    # the background is drawn after the average (at the output's size), so compare covered pixels
    a, b = _image(two), _image(big).reshape(16, 2, 24, 2, 4).mean(axis=(1, 3))
    inside = b[..., 3] > 0.999
    assert inside.sum() > 100
    np.testing.assert_allclose(a[inside], b[inside], rtol=1e-5, atol=1e-6)
    assert not np.array_equal(_image(auto)[inside], a[inside])  # one sample a pixel is not the block mean
