"""The EXR -> KTX2 conversions on synthetic assets over the ranges users hit: radiance from 0 to
beyond half's range (a sun), SSDF codes of 1 to 16 bits; stated errors hold, no NaN or Inf."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sgbake.errors import AssetError
from sgbake.export import ktx2
from sgbake.export.textures import HALF_MAX, chain_texture, ssdf_encoding, ssdf_texture


def _chain(path, levels, sharpness):
    from sgbake.lighting.chain import write_prefiltered
    from sgbake.lighting.prefilter import PrefilteredChain

    write_prefiltered(path, PrefilteredChain([np.asarray(lv, np.float32) for lv in levels], np.asarray(sharpness)))
    return path


@settings(max_examples=15, deadline=None)
@given(log_peak=st.floats(-6.0, 7.0), seed=st.integers(0, 10_000))
def test_chain_conversion_error_is_half_rounding_or_exact(tmp_path_factory, log_peak, seed):
    rng = np.random.default_rng(seed)
    base = 8
    levels = [rng.exponential(1.0, (6, base >> m, base >> m, 3)) * 10.0 ** log_peak for m in range(4)]
    levels[0][0, 0, 0, 0] = 0.0                 # black texels occur (and subnormal ones for small peaks)
    path = _chain(tmp_path_factory.mktemp("chain") / "prefiltered.exr", levels, [512, 128, 32, 8])
    texture, info = chain_texture(path)
    assert info["levelSizes"] == [8, 4, 2, 1] and info["levelSharpness"] == [512, 128, 32, 8]
    back = ktx2.decode(ktx2.encode(texture))
    exact = max(float(np.float32(lv).max()) for lv in levels) > HALF_MAX
    assert back.format == ("VK_FORMAT_R32G32B32A32_SFLOAT" if exact else "VK_FORMAT_R16G16B16A16_SFLOAT")
    for lv, got in zip(levels, back.levels):
        want = lv.astype(np.float32).astype(np.float64)
        got = got[0, ..., :3].astype(np.float64)
        assert np.isfinite(got).all()
        bound = 0.0 if exact else np.maximum(2.0 ** -11 * np.abs(want), 2.0 ** -25)
        assert np.all(np.abs(got - want) <= bound)


def _ssdf(path, bits, codes_tiles):
    from sgbake.visibility.asset import write_asset
    from sgbake.visibility.ssdf import dequantize_constants

    s = codes_tiles.shape[0]
    attrs = {"sgbake:domain": "vertex", "sgbake:resolution": 4, "sgbake:storedResolution": 4,
             "sgbake:tileSize": 6, "sgbake:gutter": 1, "sgbake:quantization": bits,
             "sgbake:maxDistance": 1.5, "sgbake:sampleCount": s,
             "sgbake:dequantize": list(dequantize_constants(bits, 1.5))}
    samples = {"positions": np.zeros((s, 3), np.float32), "normals": np.zeros((s, 3), np.float32)}
    return write_asset(path, codes_tiles.astype(np.float32), attrs, samples, bits=bits)[0]


@pytest.mark.parametrize("bits", [1, 8, 11, 12, 16])
def test_ssdf_codes_are_kept_and_the_constants_give_radians(tmp_path, bits):
    from sgbake.visibility.asset import read_asset, unpack_atlas

    rng = np.random.default_rng(bits)
    codes = rng.integers(0, 1 << bits, (7, 6, 6))
    codes[0, 0, 0], codes[0, 0, 1] = 0, (1 << bits) - 1
    path = _ssdf(tmp_path / "m.ssdf.exr", bits, codes)
    texture, header, enc = ssdf_texture(path)
    stored = 8 if bits <= 8 else 16
    assert texture.format == ("VK_FORMAT_R8_UNORM" if stored == 8 else "VK_FORMAT_R16_UNORM")
    level = ktx2.decode(ktx2.encode(texture)).levels[0][0, 0, ..., 0]
    assert np.array_equal(unpack_atlas(level, 7, 6, int(header["sgbake:tilesPerRow"])), codes)
    v = level.astype(np.float64) / ((1 << stored) - 1)           # what a UNORM sampler returns
    d = unpack_atlas(v * enc["dequantize"][0] + enc["dequantize"][1], 7, 6, int(header["sgbake:tilesPerRow"]))
    assert np.allclose(d, read_asset(path).tiles, rtol=0, atol=1e-6)   # header maxDistance is float32
    assert enc["maxError"] == pytest.approx(3.0 / ((1 << bits) - 1) / 2)


@settings(max_examples=50, deadline=None)
@given(bits=st.integers(1, 16), code=st.integers(0, 65535), max_distance=st.floats(0.01, 3.2))
def test_ssdf_encoding_maps_every_code_to_its_distance(bits, code, max_distance):
    from sgbake.visibility.ssdf import dequantize, dequantize_constants

    code = code % (1 << bits)
    enc = ssdf_encoding(bits, dequantize_constants(bits, max_distance))
    v = code / ((1 << enc["storedBits"]) - 1)
    d = v * enc["dequantize"][0] + enc["dequantize"][1]
    assert d == pytest.approx(float(dequantize(code, bits, max_distance)), abs=1e-12)
    assert -max_distance - 1e-12 <= d <= max_distance + 1e-12


def test_assets_that_are_not_what_they_claim_are_refused(tmp_path):
    from sgbake.io.images import write_exr

    other = write_exr(tmp_path / "x.exr", np.zeros((4, 4, 3), np.float32), {"sgbake:content": "brdf-lut"})
    with pytest.raises(AssetError, match="not an sgbake prefiltered chain"):
        chain_texture(other)
    with pytest.raises(AssetError, match="not an SSDF asset"):
        ssdf_texture(other)
    from sgbake.export.textures import lut_array

    bad = np.ones((4, 8, 4), np.float32)
    bad[1, 2, 3] = np.inf
    lut = write_exr(tmp_path / "lut.exr", bad, {"sgbake:content": "brdf-lut", "sgbake:model": "ggx", "sgbake:lobes": 2})
    with pytest.raises(AssetError, match="NaN or infinite"):
        lut_array([lut])
    path = _ssdf(tmp_path / "m.ssdf.exr", 8, np.full((2, 6, 6), 3))
    from sgbake.io.images import read_image

    pixels, attrs = read_image(path)
    write_exr(path, pixels + 0.5, attrs, half=True, channel_names=("ssdf",))   # not integer codes
    with pytest.raises(AssetError, match="not 8-bit codes"):
        ssdf_texture(path)
