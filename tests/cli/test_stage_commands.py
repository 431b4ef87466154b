"""``brdf``, ``light``, ``ssdf``: every option changes the written asset the way its help says."""

from __future__ import annotations

import numpy as np
import pytest

from .conftest import sgbake


# -- brdf ----------------------------------------------------------------------------------------

def test_brdf_model_lobes_resolution_variant(tmp_path):
    from sgbake.brdf import load_lut
    from sgbake.io.images import read_attributes

    ggx, seed, ward = tmp_path / "ggx.exr", tmp_path / "seed.exr", tmp_path / "ward.exr"
    r = sgbake("brdf", "--model", "ggx", "--lobes", "1", "--resolution", "4x3", "-o", ggx, "--json", "-q")
    assert r.exit_code == 0, r
    assert r.json["resolution"] == [4, 3] and r.json["lobes"] == 1 and r.json["variant"] == "cosine-weighted"
    assert load_lut(ggx).data.shape == (3, 4, 1, 4)
    r = sgbake("brdf", "--lobes", "2", "--resolution", "4", "--variant", "seed", "--output", seed, "-q")
    assert r.exit_code == 0, r
    lut = load_lut(seed)
    assert lut.data.shape == (4, 4, 2, 4)  # "N" alone is NxN
    assert read_attributes(seed)["sgbake:variant"] == "seed"
    r = sgbake("brdf", "--model", "ward", "--lobes", "1", "--resolution", "4x3", "-o", ward, "-q")
    assert r.exit_code == 0 and read_attributes(ward)["sgbake:model"] == "ward"
    assert not np.allclose(load_lut(ward).data, load_lut(ggx).data)
    again = sgbake("brdf", "--lobes", "1", "--resolution", "4x3", "-o", ggx)
    assert again.exit_code == 2 and "--overwrite" in again.stderr
    replaced = sgbake("brdf", "--lobes", "2", "--resolution", "4x3", "-o", ggx, "--overwrite", "-q")
    assert replaced.exit_code == 0 and load_lut(ggx).data.shape == (3, 4, 2, 4)


def test_brdf_merl_file_and_misuse(tmp_path):
    from sgbake.brdf import load_lut, merl

    path = tmp_path / "ggx.binary"
    merl.write_merl(path, merl.tabulate("ggx", 0.4, f0=np.array([0.9, 0.6, 0.3])))
    out = tmp_path / "merl.exr"
    r = sgbake("brdf", "--model", "merl", "--merl", path, "--lobes", "1", "--resolution", "4x2",
               "-o", out, "--json", "-q")
    assert r.exit_code == 0, r
    # a measured BRDF has one roughness: one row, whatever the second size says
    assert r.json["model"] == "merl" and load_lut(out).data.shape == (1, 4, 1, 4)
    r = sgbake("brdf", "--merl", path, "-o", tmp_path / "x.exr")
    assert r.exit_code == 2 and "--merl is only used with --model merl" in r.stderr
    r = sgbake("brdf", "--resolution", "4x", "-o", tmp_path / "x.exr")
    assert r.exit_code == 2 and "'--resolution'" in r.stderr and "4x" in r.stderr
    assert not (tmp_path / "x.exr").exists()


# -- light ---------------------------------------------------------------------------------------

def _light(env, out, *extra):
    r = sgbake("light", env, "-o", out, "--json", "-q", *extra)
    assert r.exit_code == 0, r
    return r.json


def test_light_lobes_levels_base_size_no_usd(sky, tmp_path):
    from sgbake.lighting import load_prefiltered

    doc = _light(sky, tmp_path / "a", "--lobes", "3", "--levels", "3", "--base-size", "16")
    assert doc["lobes"] == 3 and len(doc["level_sharpness"]) == 3
    chain = load_prefiltered(tmp_path / "a" / "prefiltered.exr")
    assert len(chain.sharpness) == 3 and chain.levels[0].shape[1] == 16
    assert (tmp_path / "a" / "light.usda").is_file()
    doc = _light(sky, tmp_path / "b", "--lobes", "2", "--levels", "0", "--no-usd")
    assert not (tmp_path / "b" / "light.usda").exists()
    assert all(not p.endswith("light.usda") for p in doc["outputs"])


def test_light_max_error_picks_the_smallest_k(sky, tmp_path):
    loose = _light(sky, tmp_path / "a", "--max-error", "0.5", "--levels", "0", "--no-usd")
    tight = _light(sky, tmp_path / "b", "--max-error", "0.2", "--levels", "0", "--no-usd")
    assert loose["errors"]["radiance"] <= 0.5 and tight["errors"]["radiance"] <= 0.2
    assert 1 <= loose["lobes"] <= tight["lobes"]
    both = sgbake("light", sky, "-o", tmp_path / "c", "--lobes", "2", "--max-error", "0.1")
    assert both.exit_code == 2 and "--lobes" in both.stderr and "--max-error" in both.stderr


def test_light_sharpness_range_and_list(sky, tmp_path):
    spaced = _light(sky, tmp_path / "a", "--lobes", "1", "--levels", "3", "--base-size", "16",
                    "--sharpness-range", "1", "16", "--no-usd")
    assert spaced["level_sharpness"] == pytest.approx([16.0, 4.0, 1.0])  # log-spaced, sharpest first
    listed = _light(sky, tmp_path / "b", "--lobes", "1", "--base-size", "16", "--sharpness", "8,2", "--no-usd")
    assert listed["level_sharpness"] == pytest.approx([8.0, 2.0])
    bad = sgbake("light", sky, "-o", tmp_path / "c", "--sharpness", "8,x")
    assert bad.exit_code == 2 and "--sharpness must be comma-separated numbers" in bad.stderr


def test_light_rotate_turns_the_lobes_about_y(sky, tmp_path):
    # one lobe: the fit follows the map's dominant direction, so turning the map by 90 degrees
    # about +Y turns the lobe axis with it (up to the resampling of the rotated map)
    a = _lobe_axis(sky, tmp_path / "a")
    b = _lobe_axis(sky, tmp_path / "b", "--rotate", "90")
    c, s = 0.0, 1.0  # cos, sin of 90 degrees; R_y maps (x, y, z) to (c x + s z, y, -s x + c z)
    rotated = np.array([c * a[0] + s * a[2], a[1], -s * a[0] + c * a[2]])
    assert abs(a[1]) < 0.99  # the axis is not +Y itself, so the check means something
    assert np.degrees(np.arccos(np.clip(b @ rotated, -1, 1))) < 5.0


def _lobe_axis(env, out, *extra):
    from pxr import Usd, UsdLux

    _light(env, out, "--lobes", "1", "--levels", "0", *extra)
    stage = Usd.Stage.Open(str(out / "light.usda"))
    (dome,) = [p for p in stage.Traverse() if p.IsA(UsdLux.DomeLight)]
    return np.asarray(dome.GetAttribute("sgbake:lobes:axis").Get()[0], np.float64)


def test_light_sanitize(sky, tmp_path):
    from sgbake.io.images import read_image, write_exr

    pixels, _ = read_image(sky)
    pixels = pixels.copy()
    pixels[0, :3] = np.nan
    bad = write_exr(tmp_path / "nan.exr", pixels[..., :3])
    refused = sgbake("light", bad, "-o", tmp_path / "a", "--lobes", "1")
    assert refused.exit_code == 1 and "nan.exr" in refused.stderr
    doc = _light(bad, tmp_path / "b", "--lobes", "1", "--levels", "0", "--sanitize", "--no-usd")
    assert doc["counts"]["sanitized"] == {"nan": 3, "inf": 0, "negative": 0}  # pixels


# -- ssdf ----------------------------------------------------------------------------------------

def _ssdf(*args):
    r = sgbake("ssdf", *args, "--json", "-q")
    assert r.exit_code == 0, r
    return r.json


def test_ssdf_resolution_stored_quantization_threads(meshes, tmp_path):
    from sgbake.visibility import load

    ground, block = meshes
    a = _ssdf(ground, block, "-o", tmp_path / "a", "-r", "8", "--stored-resolution", "4",
              "--quantization", "16", "--threads", "1")
    assert a["resolution"] == 8
    asset = load(tmp_path / "a" / "ground.ssdf.exr")
    assert (asset.resolution, asset.stored_resolution, asset.bits) == (8, 4, 16)
    b = _ssdf(ground, block, "--output", tmp_path / "b", "--resolution", "8x8", "--stored-resolution", "4",
              "--quantization", "16", "-j", "2")
    # threads change nothing in the result
    assert np.array_equal(load(tmp_path / "b" / "ground.ssdf.exr").tiles, asset.tiles)
    assert b["rays"] == a["rays"]
    refused = sgbake("ssdf", ground, "-o", tmp_path / "a")
    assert refused.exit_code == 2 and "--overwrite" in refused.stderr
    again = _ssdf(ground, block, "-o", tmp_path / "a", "-r", "4", "--overwrite")
    assert load(tmp_path / "a" / "ground.ssdf.exr").resolution == 4 and again["resolution"] == 4
    assert sgbake("ssdf", ground, "-o", tmp_path / "c", "-r", "8x4").exit_code == 2


def test_ssdf_target_and_texel_domain(meshes, tmp_path):
    ground, block = meshes
    doc = _ssdf(ground, block, "-o", tmp_path / "t", "--target", "block.obj", "--domain", "texel",
                "--lightmap-size", "16", "-r", "4")
    (result,) = doc["results"]
    assert result["name"] == "block" and result["domain"] == "texel"
    assert not (tmp_path / "t" / "ground.ssdf.exr").exists()
    from sgbake.visibility import load

    asset = load(tmp_path / "t" / "block.ssdf.exr")
    assert asset.domain == "texel"
    bad = sgbake("ssdf", ground, "-o", tmp_path / "u", "--target", "nothing")
    assert bad.exit_code == 2 and "--target 'nothing' matches no mesh" in bad.stderr


def test_ssdf_volume_box_and_dims(meshes, tmp_path):
    from sgbake.visibility import load

    ground, block = meshes
    doc = _ssdf(ground, block, "-o", tmp_path / "v", "--domain", "volume", "--box", "-1", "0.1", "-1", "1", "1", "1",
                "--dims", "2", "3", "2", "-r", "4")
    paths = {r["path"] for r in doc["results"] if r["path"]}
    (path,) = paths
    asset = load(path)
    assert asset.domain == "volume" and asset.sample_count == 2 * 3 * 2
    probes = np.asarray(asset.positions)
    assert np.all(probes.min(axis=0) >= np.array([-1, 0.1, -1]) - 1e-6)
    assert np.all(probes.max(axis=0) <= np.array([1, 1, 1]) + 1e-6)
    assert len(np.unique(probes[:, 1].round(6))) == 3  # three layers along y


def test_light_refuses_to_replace_without_overwrite(sky, tmp_path):
    first = _light(sky, tmp_path / "a", "--lobes", "1", "--levels", "2", "--base-size", "16")
    assert len(first["outputs"]) == 2
    before = (tmp_path / "a" / "light.usda").read_text()
    refused = sgbake("light", sky, "-o", tmp_path / "a", "--lobes", "2", "--levels", "2", "--base-size", "16")
    assert refused.exit_code == 2 and "prefiltered.exr exists; pass --overwrite" in refused.stderr
    assert (tmp_path / "a" / "light.usda").read_text() == before
    # --no-usd and no chain write neither file: nothing to refuse
    assert _light(sky, tmp_path / "a", "--lobes", "1", "--levels", "0", "--no-usd")["outputs"] == []
    again = _light(sky, tmp_path / "a", "--lobes", "2", "--levels", "2", "--base-size", "16", "--overwrite")
    assert again["lobes"] == 2 and (tmp_path / "a" / "light.usda").read_text() != before
