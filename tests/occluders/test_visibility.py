"""``lobe_visibility`` and ``cap_blocked_fraction`` against the oracle (sgbake.occluders.reference).

Required bounds (absolute error of the visible fraction, sharpness 0.5..1e4): one sphere 0.01,
unions 0.02. The module states what was measured (one sphere 4e-4, unions 0.014); the tests hold
it to ``SINGLE`` and ``UNION`` below, with margin for cases the sweeps did not hit.
"""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sgbake import testing as T
from sgbake.errors import UsageError
from sgbake.occluders import reference as R
from sgbake.occluders.visibility import cap_blocked_fraction, lobe_visibility

SINGLE = 1e-3
UNION = 0.02
SHARPNESS = [0.5, 2.0, 10.0, 100.0, 1e3, 1e4]


def single_sweep():
    """One sphere at distance 1 from the origin: r/D, sharpness, axis angle (about the cap edge)."""
    rows = []
    for ratio in [1e-6, 1e-3, 0.01, 0.1, 0.3, 0.6, 0.9, 0.99, 1.0]:
        a = np.arcsin(ratio)
        for eta in SHARPNESS:
            sig = 1.0 / np.sqrt(eta)
            for ang in np.clip(np.r_[a * np.array([0, 0.5, 1.0, 1.5]), a + sig * np.array([-2, -1, 1, 2]), 1.0, 3.0], 0, np.pi):
                rows.append((ratio, eta, ang))
    return rows


def test_single_sphere_sweep():
    rows = np.array(single_sweep())
    worst = 0.0
    for ratio in np.unique(rows[:, 0]):
        sub = rows[rows[:, 0] == ratio]
        axes = np.stack([np.sin(sub[:, 2]), np.zeros(len(sub)), np.cos(sub[:, 2])], 1)
        s = [[0.0, 0.0, 1.0, ratio]]
        got = lobe_visibility(np.zeros((len(sub), 3)), axes, sub[:, 1], s)
        ref = R.reference_visibility(np.zeros((len(sub), 3)), axes, sub[:, 1], s)
        worst = max(worst, np.max(np.abs(got - ref)))
    assert worst <= SINGLE, worst


@pytest.mark.parametrize("scale", [1e-6, 1.0, 1e6])
def test_touching_is_a_hemisphere_and_inside_is_zero(scale):
    # touching: the sphere of radius 1 centred at distance 1 (exactly representable at any scale)
    for eta in [0.5, 10.0, 1e4]:
        for ang in [0.0, 0.7, np.pi / 2, 2.5]:
            axis = [np.sin(ang), 0.0, np.cos(ang)]
            got = lobe_visibility([[0, 0, 0]], [axis], eta, [[0, 0, scale, scale]])[0]
            assert got == pytest.approx(T.reference_halfspace_fraction(eta, ang - np.pi / 2), abs=SINGLE)
    inside = lobe_visibility([[0, 0, 0]] * 2, [[0, 0, 1], [0, 1, 0]], 3.0, [[0, 0, 0.5 * scale, scale]])
    assert np.all(inside == 0.0)


@pytest.mark.parametrize("ratio", [1e-6, 1e-3, 0.5, 1.0, 2.0, 1e6])
def test_radius_over_distance_extremes(ratio):
    d = 7.0
    axes = np.array([[0, 0, 1.0], [0.6, 0, 0.8], [0, 1.0, 0]])
    for eta in [0.5, 1e4]:
        got = lobe_visibility(np.zeros((3, 3)), axes, eta, [[0, 0, d, ratio * d]])
        ref = R.reference_visibility(np.zeros((3, 3)), axes, eta, [[0, 0, d, ratio * d]])
        assert np.all(np.isfinite(got))
        assert np.max(np.abs(got - ref)) <= SINGLE


def limb(n=6):
    k = np.arange(n)
    c = np.stack([0.3 * (k - (n - 1) / 2), 0.05 * (k - (n - 1) / 2) ** 2, np.full(n, 1.5)], 1)
    return np.c_[c, 0.35 * (1 - 0.05 * np.abs(k - (n - 1) / 2))]


def aimed_lobes(rng, spheres, count, spread=0.3):
    p = rng.normal(size=(count, 3)) * 0.2
    target = spheres[rng.integers(len(spheres), size=count), :3] + rng.normal(size=(count, 3)) * spread
    a = target - p
    return p, a / np.linalg.norm(a, axis=1, keepdims=True), 10 ** rng.uniform(-0.3, 4, count)


def test_limb_of_six_overlapping_spheres():
    rng = np.random.default_rng(7)
    s = limb()
    p, a, e = aimed_lobes(rng, s, 80, 0.4)
    err = lobe_visibility(p, a, e, s) - R.reference_visibility(p, a, e, s)
    assert np.max(np.abs(err)) <= UNION


@pytest.mark.parametrize("m,count", [(2, 40), (5, 30), (12, 20), (32, 6), (64, 3)])
def test_random_clusters(m, count):
    rng = np.random.default_rng(m)
    s = np.c_[rng.normal(size=(m, 3)) * 0.5 + [0, 0, 2.0], 10 ** rng.uniform(-1.3, -0.3, m)]
    p, a, e = aimed_lobes(rng, s, count)
    err = lobe_visibility(p, a, e, s) - R.reference_visibility(p, a, e, s)
    assert np.max(np.abs(err)) <= UNION


def test_disjoint_caps_are_exact_sums():
    s = np.array([[0, 0, 3.0, 0.5], [3.0, 0, 0, 0.7], [0, -2.0, -2.0, 0.4]])
    axis = np.array([[0.3, 0.1, 0.9]]) / np.linalg.norm([0.3, 0.1, 0.9])
    for eta in [0.5, 3.0]:
        got = lobe_visibility([[0, 0, 0]], axis, eta, s)[0]
        assert got == pytest.approx(R.reference_visibility([[0, 0, 0]], axis, eta, s)[0], abs=SINGLE)


def test_horizon_cull_only_removes_spheres_below_the_plane():
    below = [0, -3.0, 0.5, 1.0]
    across = [0, -0.5, 2.0, 1.0]  # crosses the plane y = 0: kept whole
    x, n = [[0, 0, 0]], [[0, 1.0, 0]]
    axis = [[0, -0.6, 0.8]]
    assert lobe_visibility(x, axis, 2.0, [below], normals=n)[0] == 1.0
    assert lobe_visibility(x, axis, 2.0, [below])[0] < 0.95
    both = lobe_visibility(x, axis, 2.0, [below, across], normals=n)[0]
    assert both == pytest.approx(lobe_visibility(x, axis, 2.0, [across])[0], abs=1e-15)
    ref = R.reference_visibility(x, axis, 2.0, [below, across], normals=n)[0]
    assert both == pytest.approx(ref, abs=SINGLE)
    # zero normals (probes) cull nothing
    assert lobe_visibility(x, axis, 2.0, [below], normals=[[0, 0, 0]])[0] < 0.95


def test_cap_blocked_fraction_against_oracle():
    worst = 0.0
    for a in [1e-6, 1e-2, 0.3, 1.0, np.pi / 2]:
        for eta in SHARPNESS:
            for b in np.clip(np.r_[0.0, 0.5 * a, a, 1.5 * a, a + 2 / np.sqrt(eta), 2.0, 3.0], 0, np.pi):
                got = cap_blocked_fraction(b, a, eta)
                ref = R.reference_blocked_fraction([0, 0, 0], [np.sin(b), 0, np.cos(b)], eta, [[0, 0, 1.0, np.sin(a)]])
                worst = max(worst, abs(got - ref))
    assert worst <= SINGLE, worst
    assert cap_blocked_fraction(np.zeros((2, 3)), 0.1, 5.0).shape == (2, 3)


def test_shapes_and_dtype():
    out = lobe_visibility(np.zeros((5, 3), np.float32), np.tile([0, 0, 2.0], (5, 1)), np.full(5, 3.0),
                          np.array([[0, 0, 2.0, 0.5]], np.float32))
    assert out.dtype == np.float64 and out.shape == (5,)
    assert lobe_visibility(np.zeros((3, 3)), np.tile([0, 0, 1.0], (3, 1)), 3.0, np.zeros((0, 4))).tolist() == [1.0] * 3
    assert lobe_visibility(np.zeros((0, 3)), np.zeros((0, 3)), 3.0, [[0, 0, 1, 0.5]]).shape == (0,)


@pytest.mark.parametrize("kwargs,match", [
    (dict(sharpness=0.0), "sharpness"), (dict(sharpness=np.nan), "sharpness"),
    (dict(spheres=[[0, 0, 1, -1.0]]), "radii"), (dict(spheres=[[0, 0, 1]]), "shape"),
    (dict(axes=[[0, 0, 0.0]]), "non-zero"), (dict(points=[[np.inf, 0, 0]]), "finite"),
])
def test_bad_input_is_a_usage_error(kwargs, match):
    args = dict(points=[[0, 0, 0.0]], axes=[[0, 0, 1.0]], sharpness=1.0, spheres=[[0, 0, 2, 1.0]])
    args.update(kwargs)
    with pytest.raises(UsageError, match=match):
        lobe_visibility(**args)


log_uniform = st.floats(-6, 6).map(lambda x: 10.0 ** x)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(eta=st.floats(-3, 6).map(lambda x: 10.0 ** x), dist=log_uniform, ratio=log_uniform,
       seed=st.integers(0, 2 ** 32 - 1), m=st.integers(1, 64), offset=st.floats(-1e6, 1e6))
def test_stress_finite_and_in_range(eta, dist, ratio, seed, m, offset):
    # Extreme distances, radii and sharpness: finite, in [0, 1], and monotone in the sphere set.
    rng = np.random.default_rng(seed)
    x = np.full((4, 3), offset)
    a = rng.normal(size=(4, 3))
    c = x[0] + dist * rng.normal(size=(m, 3))
    r = ratio * dist * rng.uniform(0.1, 1.0, m)
    s = np.c_[c, r]
    normals = rng.normal(size=(4, 3))
    v = lobe_visibility(x, a, eta, s)
    vn = lobe_visibility(x, a, eta, s, normals=normals)
    for out in (v, vn):
        assert np.all(np.isfinite(out)) and np.all((out >= 0.0) & (out <= 1.0))
    assert np.all(vn >= v - 1e-12)  # culling only removes occluders
    assert np.all(lobe_visibility(x, a, eta, s[:1]) >= v - UNION)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(eta=st.floats(np.log10(0.5), 4).map(lambda x: 10.0 ** x), ratio=st.floats(-6, 0).map(lambda x: 10.0 ** x),
       ang=st.floats(0.0, np.pi), dist=st.floats(-3, 3).map(lambda x: 10.0 ** x))
def test_single_sphere_random(eta, ratio, ang, dist):
    axis = [np.sin(ang), 0.0, np.cos(ang)]
    s = [[0.0, 0.0, dist, ratio * dist]]
    got = lobe_visibility([[0, 0, 0]], [axis], eta, s)[0]
    assert abs(got - (1.0 - R.reference_blocked_fraction([0, 0, 0], axis, eta, s))) <= SINGLE
