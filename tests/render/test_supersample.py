"""Supersampling the GL preview (sgbake.render.supersample, ``sgbake render --supersample``): the
block mean, and the preview's minified texture against the texels' average over each pixel's
footprint, computed on the CPU from the texture file (no GL, no Monte Carlo noise)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scene"))

from sgbake.render.supersample import AUTO_TEXTURED, auto_factor, box_downsample  # noqa: E402

SIZE = 48


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 4), st.integers(1, 6), st.integers(1, 6),
       arrays(np.float32, (24, 24, 4), elements=st.floats(0.0, 1e4, width=32)))
def test_box_downsample_keeps_the_mean_and_constants(k, h, w, pixels):
    image = pixels[:h * k, :w * k]
    out = box_downsample(image, k)
    assert out.shape == (h, w, 4) and out.dtype == np.float32 and np.isfinite(out).all()
    np.testing.assert_allclose(out.mean(axis=(0, 1)), image.astype(np.float64).mean(axis=(0, 1)), rtol=1e-5, atol=1e-3)
    np.testing.assert_allclose(out[0, 0], image[:k, :k].astype(np.float64).mean(axis=(0, 1)), rtol=1e-5, atol=1e-3)
    np.testing.assert_array_equal(box_downsample(np.full((2 * k, 3 * k, 4), 7.5, np.float32), k), 7.5)


def test_box_downsample_rejects_a_size_that_is_no_multiple():
    with pytest.raises(ValueError, match="not a multiple of 2"):
        box_downsample(np.zeros((5, 4, 4), np.float32), 2)


def test_auto_factor():
    assert auto_factor([{"diffuseColor": (1, 1, 1)}]) == 1
    assert auto_factor([{}, {"textures": {"diffuseColor": object()}}]) == AUTO_TEXTURED
    # a cut-out keeps one sample a pixel: the reference cuts at the pixel centre
    assert auto_factor([{"opacityThreshold": 0.5, "textures": {"opacity": object()}}]) == 1


def _footprint_average(scene):
    """Per pixel (SIZE^2): the checker's texels averaged over 16 x 16 points of the pixel's st
    footprint (ray differentials on the floor's plane), and which pixels see the checker."""
    from sgbake.render.reference import Materials, TriangleScene, intersect, st_footprint
    from sgbake.render.scene_input import load_inputs
    from sgbake.render.textures import sample_bilinear

    inputs = load_inputs(scene)
    mats = Materials.from_preview_surfaces(inputs.materials)
    tri = TriangleScene.from_meshes(inputs.meshes, mats)
    o, d = inputs.camera.rays(SIZE, SIZE)
    hits = intersect(tri, o.reshape(-1, 3), d.reshape(-1, 3))
    foot = st_footprint(tri, hits, inputs.camera, SIZE, SIZE)
    tex = mats.surfaces[0]["textures"]["diffuseColor"]
    values = np.asarray(tex.values, np.float64)
    g = (np.arange(16) + 0.5) / 16 - 0.5
    box = sum(sample_bilinear(values, hits.st + foot[:, :, 0] * a + foot[:, :, 1] * b, tex.wrap)
              for a in g for b in g) / 256
    image = np.zeros((SIZE * SIZE, 3))
    on = np.zeros(SIZE * SIZE, bool)
    image[hits.mask] = box[:, :3]
    on[np.flatnonzero(hits.mask)[hits.material == 0]] = True
    return image.reshape(SIZE, SIZE, 3), on.reshape(SIZE, SIZE)


@pytest.fixture(scope="module")
def minified(tmp_path_factory):
    """The material test floor with a 256^2 checker of 64 cells (about 5 texels a pixel at 48^2) and
    the same floor with a white texture: their ratio is the preview's filtered albedo alone."""
    from material_scenes import checker, sgbake, write_png, write_textured_scene

    from sgbake.io.images import read_image

    images = {}
    for name, low in (("checker", 0.1), ("white", 1.0)):
        root = tmp_path_factory.mktemp(name)
        scene = write_textured_scene(root)
        write_png(root / "checker.png", checker(256, 64, low=low, high=0.9 if low < 1 else 1.0))
        for k in ("1", "auto"):
            res = sgbake("render", scene, "-o", root / f"k{k}.exr", "--size", SIZE, "--supersample", k, "--json")
            assert res.exit_code == 0, res.output
            images[name, k] = read_image(root / f"k{k}.exr")[0]
            images[name, k, "json"] = json.loads(res.stdout)
        if name == "checker":
            images["box"] = _footprint_average(scene)
    return images


def test_supersampled_preview_is_closer_to_the_pixel_footprint(minified):
    box, on_checker = minified["box"]
    inner = on_checker.copy()
    inner[[0, -1], :] = inner[:, [0, -1]] = False
    errors = {}
    for k in ("1", "auto"):
        white = minified["white", k][..., :3]
        assert (white[inner] > 0).all()
        albedo = minified["checker", k][..., :3] / white
        errors[k] = float(np.sqrt(np.sum((albedo[inner] - box[inner]) ** 2) / np.sum(box[inner] ** 2)))
    assert minified["checker", "auto", "json"]["supersample"] == AUTO_TEXTURED
    assert minified["checker", "1", "json"]["supersample"] == 1
    # measured: the trilinear kernel at one sample a pixel K1, at 2 x 2 K2 (decision 211)
    print(errors)
    assert errors["auto"] < 0.8 * errors["1"], errors
