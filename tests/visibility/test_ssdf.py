"""SSDF from binary maps: the fast kernel against brute force, the analytic cap, tiles, quantization."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sgbake.sphere import octahedral_to_direction
from sgbake.visibility.ssdf import (
    ASIN_P, _asin_many, add_gutter, asin_coefficients, dequantize, fold_octahedral, horizon_band,
    map_directions, neighbour_table, quantize, ssdf_brute_force, ssdf_from_hits, texel_pitch,
    tile_bilinear,
)


def _random_map(rng, resolution):
    dirs = map_directions(resolution)
    hit = np.zeros(len(dirs), bool)
    for _ in range(rng.integers(1, 5)):
        c = rng.normal(size=3)
        c /= np.linalg.norm(c)
        hit |= dirs @ c > np.cos(rng.uniform(0.05, 1.2))
    return hit


def test_fold_is_continuous_across_every_edge():
    # a point just outside the square and its folded image are next to each other on the sphere
    e = 1e-5
    for u, v in [(1 + e, 0.3), (-e, 0.7), (0.2, 1 + e), (0.8, -e), (1 + e, 1 + e), (-e, -e), (1 + e, -e), (-e, 1 + e)]:
        fu, fv = fold_octahedral(u, v)
        inside = octahedral_to_direction(min(max(u, 0), 1), min(max(v, 0), 1))
        assert np.linalg.norm(octahedral_to_direction(fu, fv) - inside) < 1e-3


@pytest.mark.parametrize("resolution", [8, 16, 32])
def test_neighbours_are_near_and_symmetric(resolution):
    nbr = neighbour_table(resolution)
    dirs = map_directions(resolution)
    dist = np.linalg.norm(dirs[:, None, :] - dirs[nbr], axis=-1)
    # equal-area texels are stretched up to about 2x along the diagonals: neighbours within 3 h
    assert dist.max() < 3.0 * texel_pitch(resolution)
    pairs = {(a, b) for a in range(len(dirs)) for b in nbr[a]}
    asym = sum((b, a) not in pairs for a, b in pairs)
    assert asym == 0


@pytest.mark.parametrize("resolution,stored", [(4, 4), (8, 8), (16, 16), (16, 8), (32, 11), (64, 16)])
def test_kernel_equals_brute_force(resolution, stored):
    # The kernel searches only texels of the other state that touch this one; the reference
    # searches every texel. Equal to float32 rounding of the squared chords (< 1e-6 rad).
    rng = np.random.default_rng(resolution * 100 + stored)
    worst = 0.0
    for trial in range(12):
        hit = _random_map(rng, resolution) if trial % 3 else rng.random(resolution * resolution) < 0.3
        normal = None if trial % 4 == 0 else rng.normal(size=3)
        if normal is not None:
            normal /= np.linalg.norm(normal)
        fast = ssdf_from_hits(hit[None], None if normal is None else normal[None], resolution, stored)[0]
        ref = ssdf_brute_force(hit, normal, resolution, map_directions(stored))
        worst = max(worst, np.abs(fast - ref).max())
    assert worst < 1e-6


def test_polynomial_arcsine_is_its_fit_and_within_its_bound():
    # the written-out coefficients are the fit's (to the digits printed), and the stated bound
    # (3.6e-12 rad, docstring of asin_coefficients) holds on a dense grid and at the ends
    np.testing.assert_allclose(ASIN_P, asin_coefficients(7), rtol=1e-9, atol=1e-12)
    x = np.concatenate([np.linspace(-1.0, 1.0, 2_000_001), [-1.0, -0.5, -0.0, 0.0, 0.5, 1.0],
                        0.5 + np.array([-1e-16, 1e-16]), 1.0 - np.logspace(-16, -1, 50)])
    got = np.empty_like(x)
    _asin_many(x, got)
    assert np.isfinite(got).all()
    assert np.abs(got - np.arcsin(x)).max() < 3.6e-12


@pytest.mark.parametrize("resolution", [4, 8, 32, 64])
def test_horizon_band_holds_every_texel_that_touches_the_horizon(resolution):
    # for random normals, every above-horizon texel with a below-horizon neighbour is in the band
    rng = np.random.default_rng(resolution)
    dirs = map_directions(resolution)
    nbr = neighbour_table(resolution)
    band = horizon_band(resolution)
    for _ in range(50):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        dots = dirs @ n
        touches = (dots > 0) & (dots[nbr] <= 0).any(axis=1)
        assert (dots[touches] <= band[touches]).all()


def test_cap_distance_matches_geometry():
    # a spherical cap of half-angle alpha about c is occluded: the exact signed distance of a
    # direction q is angle(q, c) - alpha. The discrete SSDF is within the texel pitch of it
    # (boundary located to half a texel, centres up to 0.75 h from the true edge).
    resolution = 64
    dirs = map_directions(resolution)
    c = np.array([0.3, 0.5, 0.8])
    c /= np.linalg.norm(c)
    alpha = 0.6
    hit = dirs @ c > np.cos(alpha)
    q = map_directions(32)
    d = ssdf_from_hits(hit[None], None, resolution, 32, max_distance=np.pi)[0]
    exact = np.arccos(np.clip(q @ c, -1, 1)) - alpha
    near = np.abs(exact) < 1.0
    assert np.abs(d - exact)[near].max() < texel_pitch(resolution)


def test_horizon_is_exact_without_geometry():
    # nothing hit: the SSDF is the analytic horizon distance asin(n . q) everywhere
    n = np.array([0.2, 0.9, -0.1])
    n /= np.linalg.norm(n)
    q = map_directions(16)
    d = ssdf_from_hits(np.zeros((1, 32 * 32), bool), n[None], 32, 16)[0]
    expected = np.arcsin(np.clip(q @ n, -1, 1))
    below = expected <= 0
    # above the horizon exact; below, the distance to the nearest visible texel centre can win
    # over the horizon's by at most the half-texel boundary convention
    np.testing.assert_allclose(d[~below], expected[~below], atol=1e-6)
    assert (d[below] <= 1e-6).all() and (np.abs(d[below] - expected[below]) < texel_pitch(32)).all()


@settings(max_examples=60, deadline=None)
@given(st.floats(-4.0, 4.0), st.sampled_from([8, 16]), st.floats(1e-3, np.pi))
def test_quantization_error_bound(d, bits, max_distance):
    codes = quantize(np.array([d]), bits, max_distance)
    back = dequantize(codes, bits, max_distance)
    clipped = np.clip(d, -max_distance, max_distance)
    assert np.isfinite(back).all()
    assert abs(back[0] - clipped) <= max_distance / ((1 << bits) - 1) + 1e-12


def test_gutter_bilinear_reproduces_centres_and_is_continuous():
    rs = 8
    rng = np.random.default_rng(3)
    # a smooth function on the sphere, sampled at texel centres
    c = rng.normal(size=3)
    c /= np.linalg.norm(c)
    values = (map_directions(rs) @ c)[None]
    tiles = add_gutter(values, rs, 1)
    # at texel centres bilinear returns the stored value exactly
    got = tile_bilinear(tiles, np.zeros(rs * rs, int), map_directions(rs), rs)
    np.testing.assert_allclose(got, values[0], atol=1e-12)
    # across the octahedral edges the interpolant has no jump: points either side of an edge
    e = 1e-7
    for (u, v), (uo, vo) in [((e, 0.3), (-e, 0.3)), ((1 - e, 0.6), (1 + e, 0.6)), ((0.4, e), (0.4, -e)),
                             ((0.7, 1 - e), (0.7, 1 + e)), ((e, e), (-e, -e))]:
        inside = octahedral_to_direction(u, v)
        other = octahedral_to_direction(*fold_octahedral(uo, vo))  # the point just across the edge
        assert np.linalg.norm(inside - other) < 1e-5
        a = tile_bilinear(tiles, [0], inside[None], rs)[0]
        b = tile_bilinear(tiles, [0], other[None], rs)[0]
        assert abs(a - b) < 1e-4
    # and the interpolant stays close to the smooth function: measured 0.082 at Rs = 8 (pitch
    # 0.44 rad; bilinear error grows as h^2 and with the map's shear near the diagonals)
    q = rng.normal(size=(500, 3))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    err = np.abs(tile_bilinear(tiles, np.zeros(500, int), q, rs) - q @ c)
    assert err.max() < 0.1


@settings(max_examples=80, deadline=None)
@given(st.floats(1e-4, 1e5), st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-1.0, 1.0),
       st.sampled_from([8, 16]))
def test_visible_fraction_is_finite_in_unit_interval(eta, x, y, z, bits):
    # the whole runtime path (dequantize -> bilinear -> T) on a random tile, any lobe users hit
    from sgbake.visibility.runtime import SsdfLayout, ssdf_lookup, ssdf_visible_fraction

    v = np.array([x, y, z])
    if np.linalg.norm(v) < 1e-6:
        v = np.array([0.0, 0.0, 1.0])
    v /= np.linalg.norm(v)
    rng = np.random.default_rng(int(1e6 * abs(x)) % 1000)
    codes = rng.integers(0, 1 << bits, size=(1, 64)).astype(np.float64)
    tiles = add_gutter(codes, 8, 1) / ((1 << bits) - 1)
    layout = SsdfLayout(10, 1, 8, 1, (np.pi, -0.5 * np.pi))
    d = ssdf_lookup(tiles[0], layout, 0, v[None])
    f = ssdf_visible_fraction(eta, d)
    assert np.isfinite(f).all() and (f >= 0).all() and (f <= 1).all()


@pytest.mark.parametrize("bits", [8, 16])
def test_quantized_tiles_equal_the_numpy_chain(bits):
    # the fused numba pass must give the codes of quantize + add_gutter exactly, ties included
    from sgbake.visibility.ssdf import quantized_tiles

    rng = np.random.default_rng(bits)
    d = rng.uniform(-2.0, 2.0, (50, 16 * 16)).astype(np.float32)
    m = 0.5 * np.pi
    levels = float((1 << bits) - 1)
    d[0, :200] = ((np.arange(200) + 0.5) / levels * 2 * m - m).astype(np.float32)  # half-way codes
    d[1, :3] = [m, -m, 0.0]
    expected = add_gutter(quantize(d, bits, m), 16, 1)
    np.testing.assert_array_equal(quantized_tiles(d, bits, m, 16, 1), expected)
    if bits <= 11:  # the float16 tiles the EXR gets hold the same codes
        half = quantized_tiles(d, bits, m, 16, 1, half=True)
        assert half.dtype == np.float16
        np.testing.assert_array_equal(half.astype(np.float32), expected)
    else:
        with pytest.raises(ValueError):
            quantized_tiles(d, bits, m, 16, 1, half=True)
