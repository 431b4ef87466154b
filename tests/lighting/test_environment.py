"""Reading maps: layouts, rotation, bad pixels, bad files (real files through OpenImageIO)."""

from __future__ import annotations

import numpy as np
import pytest

from sgbake import sphere
from sgbake.errors import InputError
from sgbake.io.images import write_exr
from sgbake.lighting.environment import (cube_faces_from_image, load_environment, resample_latlong,
                                         rotate_latlong)


def _field(d):
    # smooth, direction-dependent test radiance, distinct per channel
    return np.stack([1.5 + d[..., 0], 1.5 + d[..., 1], 1.5 + d[..., 2] * d[..., 0]], axis=-1)


def test_latlong_roundtrip(tmp_path):
    img = _field(sphere.latlong_directions(64, 32)).astype(np.float32)
    write_exr(tmp_path / "m.exr", img)
    got, report = load_environment(tmp_path / "m.exr")
    assert report.layout == "latlong" and got.dtype == np.float32
    np.testing.assert_array_equal(got, img)


@pytest.mark.parametrize("layout", ["hcross", "vcross", "hstrip", "vstrip"])
def test_cube_layouts_match_the_directions(tmp_path, layout):
    s = 32
    faces = _field(sphere.cube_directions(s)).astype(np.float32)    # (6, s, s, 3)
    if layout == "hstrip":
        img = np.concatenate(list(faces), axis=1)
    elif layout == "vstrip":
        img = np.concatenate(list(faces), axis=0)
    elif layout == "hcross":
        img = np.zeros((3 * s, 4 * s, 3), np.float32)
        for f, (c, r) in zip(range(6), [(2, 1), (0, 1), (1, 0), (1, 2), (1, 1), (3, 1)]):
            img[r * s:(r + 1) * s, c * s:(c + 1) * s] = faces[f]
    else:
        img = np.zeros((4 * s, 3 * s, 3), np.float32)
        for f, (c, r) in zip(range(5), [(2, 1), (0, 1), (1, 0), (1, 2), (1, 1)]):
            img[r * s:(r + 1) * s, c * s:(c + 1) * s] = faces[f]
        img[3 * s:, s:2 * s] = faces[5][::-1, ::-1]
    np.testing.assert_array_equal(cube_faces_from_image(img, layout), faces)
    write_exr(tmp_path / "c.exr", img)
    got, report = load_environment(tmp_path / "c.exr")
    assert report.layout == layout and got.shape == (2 * s, 4 * s, 3)
    ref = _field(sphere.latlong_directions(4 * s, 2 * s))
    # bilinear resampling of a smooth field with gradient <= 1 per radian on texels of 2/32 rad
    # (edge clamping moves a sample by at most half a texel): 0.04 absolute
    assert np.max(np.abs(got - ref)) < 0.04


def test_rotation_moves_plus_z_towards_plus_x():
    img = np.zeros((32, 64, 3), np.float32)
    u, v = sphere.direction_to_latlong(np.array([0.0, 0.0, 1.0]))
    img[16, int(u * 64)] = 1.0
    rot = rotate_latlong(img, 90.0)
    row, col = np.argwhere(rot[..., 0] > 0)[0]
    d = sphere.latlong_to_direction((col + 0.5) / 64, (row + 0.5) / 32)
    assert d[0] > 0.99  # +Z rotated by +90 degrees about +Y is +X (right-handed)
    # a whole turn is the identity; the energy is kept by any rotation
    np.testing.assert_array_equal(rotate_latlong(img, 360.0), img)
    assert np.isclose(rotate_latlong(img, 33.3).sum(), img.sum(), rtol=1e-6)


def test_nan_inf_negative_are_errors_or_sanitized(tmp_path):
    img = np.ones((16, 32, 3), np.float32)
    img[3, 5, 1] = np.nan
    img[4, 7] = np.inf
    img[9, 2, 0] = -1.0
    write_exr(tmp_path / "bad.exr", img)
    with pytest.raises(InputError) as exc:
        load_environment(tmp_path / "bad.exr")
    msg = str(exc.value)
    assert "bad.exr" in msg and "1 nan" in msg and "1 inf" in msg and "1 negative" in msg
    assert "row 3, column 5" in msg and "\n" not in msg
    got, report = load_environment(tmp_path / "bad.exr", sanitize=True)
    assert report.sanitized == {"nan": 1, "inf": 1, "negative": 1}
    assert np.all(np.isfinite(got)) and got.min() == 0.0


def test_bright_sun_is_normal_input(tmp_path):
    img = np.ones((16, 32, 3), np.float32)
    img[4, 4] = 65000.0
    write_exr(tmp_path / "sun.exr", img)
    got, _ = load_environment(tmp_path / "sun.exr")
    assert got.max() == 65000.0


def test_bad_files(tmp_path):
    write_exr(tmp_path / "two.exr", np.ones((16, 32, 2), np.float32))
    with pytest.raises(InputError, match="2 channel"):
        load_environment(tmp_path / "two.exr")
    write_exr(tmp_path / "odd.exr", np.ones((10, 33, 3), np.float32))
    with pytest.raises(InputError, match="layout"):
        load_environment(tmp_path / "odd.exr")
    good = tmp_path / "good.exr"
    write_exr(good, np.ones((64, 128, 3), np.float32), compression="none")
    data = good.read_bytes()
    (tmp_path / "trunc.exr").write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError, match="trunc.exr"):
        load_environment(tmp_path / "trunc.exr")
    with pytest.raises(InputError, match="not found"):
        load_environment(tmp_path / "missing.hdr")


def test_resample_keeps_the_integral():
    rng = np.random.default_rng(0)
    img = rng.random((48, 96, 3)).astype(np.float32)
    for w in (64, 32, 20):
        small = resample_latlong(img, w)
        big_int = np.sum(sphere.latlong_solid_angles(96, 48)[..., None] * img, axis=(0, 1))
        small_int = np.sum(sphere.latlong_solid_angles(w, w // 2)[..., None] * small, axis=(0, 1))
        # area averaging is exact up to float32 storage of the result
        np.testing.assert_allclose(small_int, big_int, rtol=1e-5)
