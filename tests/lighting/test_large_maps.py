"""Large maps in bounded memory: the energy-preserving box reduction, the blocked SH projection
and the procedural sun sky that the 8k/16k measurements use."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings, strategies as st

from sgbake import sphere
from sgbake.lighting import sh
from sgbake.lighting.bake import fit_map
from sgbake.lighting.environment import box_reduce, resample_latlong
from sgbake.scene.procedural import sky_map, sun_sky_map


@settings(max_examples=25, deadline=None)
@given(h=st.sampled_from([8, 16, 24, 48]), factor=st.sampled_from([2, 4, 8]), seed=st.integers(0, 999),
       scale=st.floats(1e-6, 1e6))
def test_box_reduction_keeps_every_box_energy(h, factor, seed, scale):
    h = max(h, factor) // factor * factor
    rng = np.random.default_rng(seed)
    img = (rng.random((h, 2 * h, 3)) ** 8 * scale).astype(np.float32)
    out = box_reduce(img, factor, block_rows=3)
    assert out.shape == (h // factor, 2 * h // factor, 3) and out.dtype == np.float32
    assert np.all(np.isfinite(out)) and np.all(out >= 0)
    om_in = sphere.latlong_solid_angles(2 * h, h)
    om_out = sphere.latlong_solid_angles(2 * h // factor, h // factor)
    # sum L Omega over each output texel is the source's over its f x f texels (float32 storage)
    src = (img.astype(np.float64) * om_in[..., None]).reshape(h // factor, factor, -1, factor, 3).sum(axis=(1, 3))
    np.testing.assert_allclose(out * om_out[..., None], src, rtol=2e-6, atol=1e-30)
    # the dense overlap-matrix resampler (an independent construction) agrees
    np.testing.assert_allclose(out, resample_latlong(img, 2 * h // factor), rtol=2e-5, atol=1e-6 * scale)


def test_fit_map_reduces_only_wide_maps():
    img = np.ones((64, 128, 3), np.float32)
    assert fit_map(img, 128) is img
    assert fit_map(img, 32).shape == (16, 32, 3)
    assert fit_map(np.ones((60, 120, 3), np.float32), 32).shape == (20, 40, 3)   # factor 3: 40 >= 32 columns


def test_blocked_projection_is_the_whole_sum(monkeypatch):
    rng = np.random.default_rng(2)
    img = rng.random((32, 64, 3)) ** 4
    whole = sh.project_latlong(img, 12, ones=True)
    monkeypatch.setattr(sh, "PROJECT_BLOCK_TEXELS", 64 * 6)   # 3 row pairs per block
    blocked = sh.project_latlong(img, 12, ones=True)
    ref = sh.project_latlong(np.concatenate([img, np.ones((32, 64, 1))], axis=2), 12)
    np.testing.assert_allclose(blocked, whole, rtol=0, atol=1e-13)
    np.testing.assert_allclose(whole, ref, rtol=0, atol=1e-13)


def test_sun_sky_is_sky_map_with_a_small_sun():
    # with sky_map's own sun the two generators agree (float32 storage)
    np.testing.assert_allclose(sun_sky_map(256, sun_peak=3000.0, sun_diameter_degrees=3.0),
                               sky_map(256, 128), rtol=1e-6, atol=1e-6)
    img = sun_sky_map(2048, sun_peak=1e5, sun_diameter_degrees=0.5).astype(np.float64)
    om = sphere.latlong_solid_angles(2048, 1024)
    sky = np.where(img[..., :1] > 10.0, 0.0, img)
    sun_energy = ((img - sky)[..., 0] * om).sum() / 1e5
    cap = 2.0 * np.pi * (1.0 - np.cos(np.radians(0.25)))
    # coverage by 8 x 8 sub-samples of 0.18-degree texels: 0.5 % of the disk's solid angle
    # (the sky under the sun's texels, 1e-5 of the sun's radiance, is inside that)
    assert abs(sun_energy / cap - 1.0) < 5e-3
    assert img.max() <= 1e5 * (1 + 1e-6)


def test_the_error_report_reads_the_fitted_map_reduced_to_report_width(tmp_path, monkeypatch):
    # sgbake light scores a map wider than REPORT_WIDTH on its box reduction (decision 161)
    from sgbake.io.images import write_exr
    from sgbake.lighting import bake
    from sgbake.lighting.metrics import fit_errors
    from sgbake.lighting.params import ChainParams, LightingParams

    img = sun_sky_map(64)
    write_exr(tmp_path / "sky.exr", img, {})
    monkeypatch.setattr(bake, "REPORT_WIDTH", 32)
    res = bake.bake_environment(tmp_path / "sky.exr", tmp_path / "out", LightingParams(lobes=3),
                                ChainParams(), write_usd=False)
    from sgbake.lighting.fit import FitResult

    fit = FitResult(res.axis, res.sharpness, res.amplitude)
    loaded, _ = bake.load_environment(tmp_path / "sky.exr")
    expected = fit_errors(box_reduce(loaded, 2), fit)
    assert res.errors["radiance"] == expected["radiance"]
    assert res.errors["irradiance"] == expected["irradiance"]
    assert res.errors["gamma"] == expected["gamma"]
