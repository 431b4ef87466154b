"""Prefiltered chain and SH convolution against brute-force texel sums written here in numpy."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from sgbake import sphere
from sgbake.lighting import sh
from sgbake.lighting.prefilter import brute_force_prefiltered, default_level_sharpness, prefilter
from sgbake.errors import UsageError


def _brute(img, dirs, eta):
    """sum_j L_j Omega_j G / sum_j Omega_j G over every texel, plain numpy (the oracle)."""
    h, w = img.shape[:2]
    src = sphere.latlong_directions(w, h).reshape(-1, 3)
    om = np.broadcast_to(sphere.latlong_solid_angles(w, h), (h, w)).reshape(-1)
    g = np.exp(-0.5 * eta * np.sum((dirs[:, None, :] - src[None]) ** 2, axis=-1)) * om[None]
    return (g @ img.reshape(-1, 3).astype(np.float64)) / g.sum(axis=1, keepdims=True)


def test_sh_projection_synthesis_is_the_texel_sum():
    rng = np.random.default_rng(1)
    img = rng.random((16, 32, 3))
    eta = 3.0
    lmax = sh.sg_band_limit(eta, 1e-12)
    grid = sh.synthesise_latlong(sh.project_latlong(img, lmax), sh.sg_zonal_kernel(eta, lmax), 24, 12)
    dirs = sphere.latlong_directions(24, 12).reshape(-1, 3)
    src = sphere.latlong_directions(32, 16).reshape(-1, 3)
    om = np.broadcast_to(sphere.latlong_solid_angles(32, 16), (16, 32)).reshape(-1)
    g = np.exp(eta * (dirs @ src.T - 1.0)) * om
    from sgbake.sg import integral
    ref = g @ img.reshape(-1, 3) / integral(eta, 1.0)
    # addition theorem: identical up to the 1e-12 kernel truncation and float64 rounding
    np.testing.assert_allclose(grid.reshape(-1, 3), ref, rtol=1e-9, atol=1e-12)


def _brute_compensated(img, dirs, eta, size):
    """``P - (Omega / 12) (lap N - P lap D) / D`` (``N / D = P``) at cube texels (the SH path's bilinear compensation), with
    ``lap_xi exp(eta (w.xi - 1)) = G (eta^2 (1 - t^2) - 2 eta t)``, ``t = w.xi`` (the Laplacian
    of a zonal function ``f(t)`` on the sphere is ``(1 - t^2) f'' - 2 t f'``), in plain numpy."""
    h, w = img.shape[:2]
    src = sphere.latlong_directions(w, h).reshape(-1, 3)
    om = np.broadcast_to(sphere.latlong_solid_angles(w, h), (h, w)).reshape(-1)
    t = dirs @ src.T
    g = np.exp(-0.5 * eta * np.sum((dirs[:, None, :] - src[None]) ** 2, axis=-1)) * om[None]
    lap = g * (eta * eta * (1.0 - t * t) - 2.0 * eta * t)
    rgb = img.reshape(-1, 3).astype(np.float64)
    omega = np.broadcast_to(sphere.cube_solid_angles(size)[None], (6, size, size)).reshape(-1, 1)
    p = (g @ rgb) / g.sum(axis=1, keepdims=True)
    return p - omega / 12.0 * (lap @ rgb - p * lap.sum(axis=1, keepdims=True)) / g.sum(axis=1, keepdims=True)


#: A turn about a tilted axis (a DomeLight under any rotation): world texel w reads the map at w @ R.
_TILT = (np.array([[0.6, 0.0, 0.8], [0.0, 1.0, 0.0], [-0.8, 0.0, 0.6]])
         @ np.array([[1.0, 0.0, 0.0], [0.0, 0.8, -0.6], [0.0, 0.6, 0.8]]))


@pytest.mark.parametrize("method,to_world", [("sh", None), ("direct", None), ("sh", _TILT)])
def test_levels_match_brute_force(sun_map, method, to_world):
    img = sun_map[::2, ::2].copy()  # 64 x 32 keeps the numpy oracle small
    eta = default_level_sharpness(32, 4)      # 64, 16, 4, 1
    chain = prefilter(img, eta, 32, method=method, to_world=to_world)
    for lv, e in zip(chain.levels, chain.sharpness):
        dirs = sphere.cube_directions(lv.shape[1]).reshape(-1, 3)
        dirs = dirs if to_world is None else dirs @ to_world
        # the SH path stores P less (Omega / 12) lap P, for the runtime's bilinear reads
        ref = _brute(img, dirs, e) if method == "direct" else _brute_compensated(img, dirs, e, lv.shape[1])
        err = np.sqrt(np.mean((lv.reshape(-1, 3) - ref) ** 2) / np.mean(ref ** 2))
        # the acceptance bound of issue #3 is 0.5 %; measured 1e-4..6e-4 (Keys interpolation of a
        # grid with 4 steps per lobe width) for "sh", rounding only for "direct"
        assert err < 5e-3, (method, e, err)
        assert lv.dtype == np.float32


def test_constant_map_stays_constant():
    img = np.full((32, 64, 3), 2.5, np.float32)
    chain = prefilter(img, [4096.0, 100.0, 1.0, 0.01], 16)
    for lv in chain.levels:
        # the discrete normaliser makes a weighted mean of a constant exact, even for lobes
        # sharper than the source's texels (eta = 4096 on 64 x 32)
        np.testing.assert_allclose(lv, 2.5, rtol=2e-5)


def test_windowed_reference_equals_full_sum(sun_map):
    img = sun_map[::2, ::2].copy()
    dirs = sphere.fibonacci_directions(50)
    for eta in (0.3, 30.0, 3000.0):
        np.testing.assert_allclose(brute_force_prefiltered(img, dirs, eta), _brute(img, dirs, eta),
                                   rtol=1e-9, atol=1e-12)


@settings(max_examples=15, deadline=None)
@given(st.floats(1e-3, 1e5), st.floats(1e-6, 6.5e4))
def test_no_nan_any_sharpness(eta, peak):
    img = np.full((8, 16, 3), 1e-3, np.float32)
    img[2, 5] = peak
    chain = prefilter(img, [eta], 4)
    assert np.all(np.isfinite(chain.levels[0])) and chain.levels[0].min() >= 0.0


def test_bad_parameters():
    img = np.ones((8, 16, 3), np.float32)
    with pytest.raises(UsageError):
        prefilter(img, [1.0, 10.0], 8)         # not decreasing
    with pytest.raises(UsageError):
        prefilter(img, [10.0, 1.0], 6)         # not a power of two
    with pytest.raises(UsageError):
        prefilter(img, list(np.geomspace(100, 1, 5)), 8)   # more levels than mips
