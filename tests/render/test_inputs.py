"""The in-memory runtime inputs and the metrics' numeric safety."""

from __future__ import annotations

import functools

import numpy as np
from hypothesis import given, settings, strategies as st

from sgbake import sg
from sgbake.render.inputs import prefiltered_from_latlong
from sgbake.sphere import cube_directions, latlong_directions


def test_prefiltered_chain_matches_closed_form():
    # Environment = one SG (xi_e, 10, 1) sampled at the texel centres of a 64 x 128 map;
    # P(xi, eta_m) = ∫ G_e G / ∫ G by the exact inner product and integral (Iwasaki 2013,
    # eq. (7)-(9)), checked at every cube texel of every level. The error is the piecewise-constant
    # map's discretisation (the widest texel is 2.8 degrees, the environment lobe 18 degrees wide)
    # plus the lighting stage's own (0.1 %, docs/lighting.md): measured 5.4e-4 of the peak at the
    # sharpest level (eta 64), so the bound is 2e-3.
    axis = np.array([0.3, 0.8, 0.52]); axis /= np.linalg.norm(axis)
    d = latlong_directions(128, 64)
    px = np.repeat(np.exp(10.0 * (d @ axis - 1.0))[..., None], 3, axis=2)
    env = prefiltered_from_latlong(px, base_size=32, levels=4)
    assert env.sizes == [32, 16, 8, 4] and np.all(np.diff(env.sharpness) < 0)  # level 0 sharpest
    from sgbake.sphere import cube_solid_angles, normalize

    def p_of_t(t, eta):  # P at a direction with xi . axis = t (zonal about the axis)
        side = normalize(np.cross(axis, [0.0, 0.0, 1.0]))
        t = np.clip(t, -1.0, 1.0)
        dirs = t[..., None] * axis + np.sqrt(1.0 - t * t)[..., None] * side
        return sg.inner_product(axis, 10.0, 1.0, dirs, eta, 1.0) / sg.integral(eta, 1.0)

    for lv, eta in zip(env.levels, env.sharpness):
        dirs = cube_directions(lv.shape[1])
        exact = sg.inner_product(axis, 10.0, 1.0, dirs, eta, 1.0) / sg.integral(eta, 1.0)
        t, dt = np.clip(dirs @ axis, -1 + 1e-3, 1 - 1e-3), 1e-4
        # texels hold P - (Omega/12) lap P for bilinear reads (docs/decisions/140); lap of a zonal
        # f(t) is (1 - t^2) f'' - 2 t f' (central differences, error ~1e-8)
        f1 = (p_of_t(t + dt, eta) - p_of_t(t - dt, eta)) / (2 * dt)
        f2 = (p_of_t(t + dt, eta) - 2 * p_of_t(t, eta) + p_of_t(t - dt, eta)) / dt ** 2
        exact = exact - cube_solid_angles(lv.shape[1])[None] / 12.0 * ((1 - t * t) * f2 - 2 * t * f1)
        assert np.max(np.abs(lv[..., 0] - exact)) < 2e-3, eta


def test_prefiltered_constant_map_is_exact():
    env = prefiltered_from_latlong(np.full((16, 32, 3), 2.5), base_size=16, levels=5)
    for lv in env.levels:
        np.testing.assert_allclose(lv, 2.5, rtol=1e-5)  # float32 storage of a weighted mean


@settings(max_examples=30, deadline=None)
@given(scale=st.floats(0.0, 1e30), exposure=st.floats(-20, 20))
def test_tonemap_and_metrics_are_finite(scale, exposure):
    from sgbake.render.metrics import compare, error_map
    from sgbake.render.tonemap import OPERATORS, tonemap

    rng = np.random.default_rng(1)
    a = rng.uniform(0, 1, (12, 12, 4)) * scale
    a[..., 3] = 1.0
    b = np.zeros_like(a); b[..., 3] = 1.0
    for op in OPERATORS:
        t = tonemap(a[..., :3], exposure, op)
        assert np.all(np.isfinite(t)) and t.min() >= 0 and t.max() <= 1
    m = compare(a, b, exposure)
    assert np.isfinite(m["ssim"]) and np.isfinite(m["relmse"])
    e = error_map(a, b)
    assert np.all(np.isfinite(e)) and e.min() >= 0 and e.max() <= 1


@settings(max_examples=40, deadline=None)
@given(log_eta=st.floats(np.log(1e-4), np.log(1e5)), seed=st.integers(0, 2**31 - 1))
def test_twin_prefiltered_lookup_is_a_bounded_mean(log_eta, seed):
    # sg_shade's P(xi, eta) (the chain reader's lookup) over the sharpness range users hit: a
    # blend of bilinear taps of non-negative levels, so it is finite and lies between the chain's
    # smallest and largest texel (float64 rounding: 1e-12 relative), also on face edges and corners.
    from sgbake.render.inputs import Lighting
    from sgbake.render.shade import prefiltered
    from sgbake.sphere import normalize

    rng = np.random.default_rng(seed)
    env = _random_chain()
    light = Lighting(np.zeros((0, 3)), np.zeros(0), np.zeros((0, 3)), env)
    d = normalize(np.concatenate([rng.normal(size=(64, 3)),
                                  rng.choice([-1.0, 1.0], size=(8, 3)) * [1.0, 1.0, rng.uniform(0, 1)]]))
    lo = min(lv.min() for lv in env.levels)
    hi = max(lv.max() for lv in env.levels)
    for blend in ("log", "sqrt", "quadratic"):  # quadratic: clamped to its three levels' values
        p = prefiltered(light, d.reshape(8, 9, 3), np.full((8, 9), np.exp(log_eta)), blend)
        assert p.shape == (8, 9, 3) and np.all(np.isfinite(p))
        assert p.min() >= lo * (1 - 1e-12) and p.max() <= hi * (1 + 1e-12)


@functools.lru_cache(maxsize=1)
def _random_chain():
    """A chain of a noisy map (every texel different), made once for all hypothesis examples."""
    return prefiltered_from_latlong(np.random.default_rng(3).uniform(0.0, 50.0, (16, 32, 3)),
                                    base_size=8, levels=4)
