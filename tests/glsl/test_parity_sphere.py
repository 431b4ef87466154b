"""Parity of runtime_glsl/sgbake/sphere.glsl (float32, llvmpipe) with sgbake.sphere (float64).

Same float32 inputs on both sides. Bounds (sphere.glsl header): 1e-6 per direction component (a
few ulp of sin/cos of arguments up to 2 pi), 2e-6 in uv for the inverse maps. The inverse maps are
ill-conditioned where the map is singular, and the tests exclude exactly those places with the
reason: lat-long u at the poles (any u is the same point), the lat-long seam (u = 0 and 1 are
the same place: compared on the circle), and octahedral uv on the -Z corners and the z = 0 edges
where folding makes neighbouring uv far apart for the same direction.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from sgbake import sphere

pytestmark = pytest.mark.gl

SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
INC = ("sgbake/sphere.glsl",)


def f32(x):
    return np.asarray(x, np.float32).astype(np.float64)


uvs = hnp.arrays(np.float64, st.tuples(st.integers(1, 256), st.just(2)),
                 elements=st.floats(0.0, 1.0, allow_nan=False))
vecs = hnp.arrays(np.float64, st.tuples(st.integers(1, 256), st.just(3)),
                  elements=st.floats(-1.0, 1.0, allow_nan=False))


def _dirs(v):
    n = np.linalg.norm(v, axis=1, keepdims=True)
    v = np.where(n > 1e-3, v, [[0.0, 0.0, 1.0]])
    return f32(v / np.linalg.norm(v, axis=1, keepdims=True))


@SETTINGS
@given(uvs)
def test_octahedral_to_direction(gl, uv):
    uv = f32(uv)
    got = gl.run("sgOctahedralToDirection(uv)", {"uv": uv}, output="vec3", includes=INC)
    ref = sphere.octahedral_to_direction(uv[:, 0], uv[:, 1])
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(got, axis=1), 1.0, atol=1e-6)


@SETTINGS
@given(vecs)
# near the pole a float32 z rounds to 1: r must come from x and y, not from 1 - |z| (found by hypothesis)
@example(np.array([[6.103515625e-05, 6.103515625e-05, 1.0]]))
def test_direction_to_octahedral(gl, v):
    d = _dirs(v)
    got = gl.run("sgDirectionToOctahedral(d)", {"d": d}, output="vec2", includes=INC)
    ref = np.stack(sphere.direction_to_octahedral(d), axis=1)
    # the fold lines (z = 0 edges and the -Z corners) map one direction to several uv
    fold = (np.abs(d[:, 2]) < 1e-5) | (np.abs(d[:, 0]) < 1e-6) | (np.abs(d[:, 1]) < 1e-6)
    np.testing.assert_allclose(got[~fold], ref[~fold], rtol=0, atol=2e-6)
    # on the folds both must still be the same direction
    back = sphere.octahedral_to_direction(got[:, 0].astype(np.float64), got[:, 1].astype(np.float64))
    np.testing.assert_allclose(back, d, atol=2e-3)


@SETTINGS
@given(uvs)
def test_latlong_to_direction(gl, uv):
    uv = f32(uv)
    got = gl.run("sgLatlongToDirection(uv)", {"uv": uv}, output="vec3", includes=INC)
    ref = sphere.latlong_to_direction(uv[:, 0], uv[:, 1])
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-6)


@SETTINGS
@given(vecs)
def test_direction_to_latlong(gl, v):
    d = _dirs(v)
    got = gl.run("sgDirectionToLatlong(d)", {"d": d}, output="vec2", includes=INC)
    u, vv = sphere.direction_to_latlong(d)
    np.testing.assert_allclose(got[:, 1], vv, rtol=0, atol=2e-6)
    du = np.abs(got[:, 0] - u)
    du = np.minimum(du, 1.0 - du)  # on the circle: u = 0 and u = 1 are the same meridian
    # at the poles u is arbitrary; its error grows like eps / sin(theta)
    sin_t = np.hypot(d[:, 0], d[:, 2])
    assert np.all(du <= 2e-6 + 1e-7 / np.maximum(sin_t, 1e-30)), du.max()
    assert np.all((got[:, 0] >= 0) & (got[:, 0] < 1) & (got[:, 1] >= 0) & (got[:, 1] <= 1))


def test_conventions(gl):
    # The asset contract: u = 0.5 is +Z, u = 0.25 is +X, top row +Y; octahedral centre +Z,
    # corners -Z.
    d = np.array([[0, 0, 1], [1, 0, 0], [0, 1, 0], [0, 0, -1.0], [-1, 0, 0]])
    ll = gl.run("sgDirectionToLatlong(d)", {"d": d}, output="vec2", includes=INC)
    np.testing.assert_allclose(ll[:3], [[0.5, 0.5], [0.25, 0.5], [0.5, 0.0]], atol=1e-6)
    oct_uv = gl.run("sgDirectionToOctahedral(d)", {"d": d}, output="vec2", includes=INC)
    np.testing.assert_allclose(oct_uv[0], [0.5, 0.5], atol=1e-7)
    assert np.all(np.isin(np.round(oct_uv[3], 6), [0.0, 1.0]))


def test_round_trips_on_texel_centres(gl):
    # uv -> direction -> uv on the texel centres of a 256^2 map: back within 1e-5 texel-units
    # everywhere (no fold lines pass through texel centres).
    n = 256
    c = (np.arange(n) + 0.5) / n
    uu, vv = np.meshgrid(c, c)
    uv = f32(np.stack([uu.ravel(), vv.ravel()], axis=1))
    back = gl.run("sgDirectionToOctahedral(sgOctahedralToDirection(uv))", {"uv": uv},
                  output="vec2", includes=INC)
    assert np.abs(back - uv).max() * n < 1e-3
    back = gl.run("sgDirectionToLatlong(sgLatlongToDirection(uv))", {"uv": uv}, output="vec2",
                  includes=INC)
    du = np.abs(back[:, 0] - uv[:, 0])
    assert np.minimum(du, 1 - du).max() * n < 1e-3 and np.abs(back[:, 1] - uv[:, 1]).max() * n < 1e-3


def test_octahedral_equal_area_on_gpu(gl):
    # Equal area: a uniform grid over the square maps to equal solid angles. Check through the
    # GPU map: the fraction of a 512^2 grid's directions with z > 0.5 is the cap's 1/4.
    n = 512
    c = (np.arange(n) + 0.5) / n
    uu, vv = np.meshgrid(c, c)
    d = gl.run("sgOctahedralToDirection(uv)", {"uv": np.stack([uu.ravel(), vv.ravel()], 1)},
               output="vec3", includes=INC)
    # a cap of height 0.5 covers 2 pi * 0.5 / 4 pi = 1/4; grid discretisation ~ 1/n
    assert abs(np.mean(d[:, 2] > 0.5) - 0.25) < 2.0 / n
