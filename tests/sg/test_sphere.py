"""Sphere parameterizations: round trips, conventions, exact texel solid angles."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from sgbake import sphere
from sgbake import testing as T

unit_st = st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)).filter(
    lambda v: np.linalg.norm(v) > 1e-3).map(lambda v: np.asarray(v) / np.linalg.norm(v))


def test_latlong_convention():
    # DESIGN.md: u = 0.5 is +Z, u = 0.25 is +X, the top row is +Y.
    assert np.allclose(sphere.latlong_to_direction(0.5, 0.5), [0, 0, 1], atol=1e-15)
    assert np.allclose(sphere.latlong_to_direction(0.25, 0.5), [1, 0, 0], atol=1e-15)
    assert np.allclose(sphere.latlong_to_direction(0.3, 0.0), [0, 1, 0], atol=1e-15)


@settings(max_examples=300, deadline=None)
@given(d=unit_st)
def test_round_trips(d):
    u, v = sphere.direction_to_latlong(d)
    assert np.allclose(sphere.latlong_to_direction(u, v), d, atol=1e-12)
    u, v = sphere.direction_to_octahedral(d)
    assert 0 <= u <= 1 and 0 <= v <= 1
    assert np.allclose(sphere.octahedral_to_direction(u, v), d, atol=1e-12)
    f, s, t = sphere.direction_to_cube(d)
    assert np.allclose(sphere.cube_to_direction(f, s, t), d, atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(u=st.floats(0, 1), v=st.floats(0, 1))
def test_octahedral_inverse_from_square(u, v):
    d = sphere.octahedral_to_direction(u, v)
    assert np.linalg.norm(d) == pytest.approx(1.0, abs=1e-12)
    u2, v2 = sphere.direction_to_octahedral(d)
    # The square's boundary folds onto itself (edges meet at -Z): compare directions there.
    assert np.allclose(sphere.octahedral_to_direction(u2, v2), d, atol=1e-12)


def test_cube_faces_follow_opengl():
    # Face centres point along their axis; OpenGL table: +X face, s -> -Z, t -> -Y.
    centres = sphere.cube_to_direction(np.arange(6), 0.5, 0.5)
    assert np.allclose(centres, [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
    d = sphere.cube_to_direction(0, 1.0, 0.5)
    assert d[2] < 0 and abs(d[1]) < 1e-15
    d = sphere.cube_to_direction(0, 0.5, 1.0)
    assert d[1] < 0


@pytest.mark.parametrize("n", [1, 3, 16, 64])
def test_solid_angles_sum_to_4pi(n):
    assert sphere.latlong_solid_angles(2 * n, n).sum() * 2 * n == pytest.approx(4 * np.pi, rel=1e-13)
    assert 6 * sphere.cube_solid_angles(n).sum() == pytest.approx(4 * np.pi, rel=1e-13)
    assert sphere.octahedral_solid_angles(n).sum() == pytest.approx(4 * np.pi, rel=1e-13)


def _fraction_in_texel(count, to_index):
    # Monte Carlo-free check: count Fibonacci points that fall into each texel.
    w = sphere.fibonacci_directions(count)
    return np.bincount(to_index(w), minlength=0) * (4 * np.pi / count)


def test_texel_solid_angles_match_point_counts():
    # Dense Fibonacci points (equal area each) binned per texel estimate its solid angle; the
    # counting error is about one point's area per texel boundary length (~1e-3 relative here).
    n, count = 8, 4_000_000
    w = sphere.fibonacci_directions(count)
    f, s, t = sphere.direction_to_cube(w)
    idx = (f * n + np.minimum((t * n).astype(int), n - 1)) * n + np.minimum((s * n).astype(int), n - 1)
    est = np.bincount(idx, minlength=6 * n * n).reshape(6, n, n) * (4 * np.pi / count)
    exact = np.broadcast_to(sphere.cube_solid_angles(n), (6, n, n))
    assert np.max(np.abs(est / exact - 1)) < 0.01
    u, v = sphere.direction_to_octahedral(w)
    idx = np.minimum((v * n).astype(int), n - 1) * n + np.minimum((u * n).astype(int), n - 1)
    est = np.bincount(idx, minlength=n * n) * (4 * np.pi / count)
    assert np.max(np.abs(est / (4 * np.pi / n ** 2) - 1)) < 0.01


def test_texel_centre_directions_are_unit():
    for d in (sphere.latlong_directions(8, 4), sphere.cube_directions(4), sphere.octahedral_directions(5)):
        assert np.allclose(np.linalg.norm(d, axis=-1), 1.0, atol=1e-14)
    d = sphere.cube_directions(4)
    f, s, t = sphere.direction_to_cube(d)
    assert np.array_equal(f, np.broadcast_to(np.arange(6)[:, None, None], f.shape))


def test_fibonacci_integrates_smooth_functions():
    # ∫ (x^2 + 2 y z + 1) = 4 pi / 3 + 4 pi.
    val = T.fibonacci_integral(lambda w: w[:, 0] ** 2 + 2 * w[:, 1] * w[:, 2] + 1.0, n=200_000)
    assert val == pytest.approx(4 * np.pi / 3 + 4 * np.pi, rel=1e-5)


@settings(max_examples=100, deadline=None)
@given(n=unit_st)
def test_orthonormal_basis(n):
    t, b = sphere.orthonormal_basis(n)
    m = np.stack([t, b, n])
    assert np.allclose(m @ m.T, np.eye(3), atol=1e-12)
    assert np.allclose(np.cross(t, b), n, atol=1e-12)
