"""The sphere-fit report against independent references: analytic balls, the exact lobe-vs-spheres
oracle (sgbake.occluders.reference), and paired-sample noise measured against many more rays."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sgbake.io.meshes import Mesh, merge_meshes
from sgbake.occluders._fit_geometry import (InsideTest, points_in_spheres, rays_hit_spheres,
                                            union_signed_distance)
from sgbake.occluders.metrics import evaluate_spheres, probe_lobes, visibility_errors
from sgbake.occluders.reference import reference_visibility
from sgbake.scene.procedural import icosphere
from sgbake.visibility.rays import RayScene


@pytest.fixture(scope="module")
def ball():
    return icosphere(4)  # 5120 faces; faces within 0.0012 of the unit sphere


def _box_points(n, half, seed):
    return np.random.default_rng(seed).uniform(-half, half, size=(n, 3))


def test_inside_test_matches_the_analytic_ball(ball):
    pts = _box_points(20000, 1.3, 0)
    r = np.linalg.norm(pts, axis=1)
    clear = np.abs(r - 1.0) > 0.005
    test = InsideTest(ball)
    assert np.array_equal(test.inside(pts)[clear], (r < 1.0)[clear])
    assert np.array_equal(test.solid(pts)[clear], (r < 1.0)[clear])


def test_inside_test_needs_no_consistent_normals_nor_closed_surface(ball):
    pts = _box_points(20000, 1.3, 1)
    r = np.linalg.norm(pts, axis=1)
    faces = ball.faces.copy()
    faces[::2] = faces[::2, ::-1]            # every other triangle wound the wrong way
    centres = ball.positions[faces].mean(axis=1)
    keep = ~((centres[:, 1] > 0.97))         # a hole of about 1.5 % of the area at the top
    broken = Mesh(ball.positions, faces[keep], ball.normals, name="broken")
    clear = (np.abs(r - 1.0) > 0.02)
    solid = InsideTest(broken).solid(pts)
    wrong = (solid != (r < 1.0)) & clear
    assert wrong.mean() < 1e-3, wrong.sum()


def test_solid_fills_a_hollow_shell_and_overlapping_parts():
    outer = icosphere(3)
    inner = icosphere(3, radius=0.9)
    inner = Mesh(inner.positions, inner.faces[:, ::-1].copy(), -inner.normals, name="inner")
    shell = merge_meshes([outer, inner])
    pts = _box_points(8000, 1.2, 2)
    r = np.linalg.norm(pts, axis=1)
    test = InsideTest(shell)
    deep = r < 0.85
    assert not test.inside(pts)[deep].any()  # parity: the walls only
    assert test.solid(pts)[deep].all()       # the solid: a full ball
    # two interpenetrating balls: parity counts their overlap twice (outside); the solid is the union
    a = icosphere(3, center=(-0.5, 0.0, 0.0))
    b = icosphere(3, center=(0.5, 0.0, 0.0))
    union = merge_meshes([a, b])
    pts = _box_points(20000, 1.6, 3)
    da = np.linalg.norm(pts - [-0.5, 0, 0], axis=1)
    db = np.linalg.norm(pts - [0.5, 0, 0], axis=1)
    truth = (da < 1.0) | (db < 1.0)
    clear = (np.abs(da - 1.0) > 0.01) & (np.abs(db - 1.0) > 0.01)
    solid = InsideTest(union).solid(pts)
    assert np.array_equal(solid[clear], truth[clear])


def test_sphere_rays_match_the_exact_oracle():
    """The metric's V_spheres (1024 stratified rays) against the exact lobe-vs-spheres integral."""
    rng = np.random.default_rng(4)
    spheres = np.concatenate([rng.normal(size=(6, 3)) * 0.5, rng.uniform(0.2, 0.5, (6, 1))], axis=1)
    origins, axes, sharp = probe_lobes(np.zeros(3), 1.2, 24, rng)

    class Empty:  # no mesh: the mesh's visibility is 1 everywhere
        @staticmethod
        def occluded(o, d):
            return np.zeros(len(o), bool)

    _, v_spheres, v_mesh = visibility_errors(Empty, spheres, origins, axes, sharp, 1024)
    exact = reference_visibility(origins, axes, sharp, spheres)
    assert np.all(v_mesh == 1.0)
    assert np.max(np.abs(v_spheres - exact)) < 0.01
    assert abs(np.mean(v_spheres - exact)) < 0.002


def test_a_mesh_that_is_a_sphere_is_matched_by_one_sphere():
    mesh = icosphere(5)  # 20480 faces, within 3e-4 of the unit sphere
    rep = evaluate_spheres(mesh, np.array([[0.0, 0.0, 0.0, 1.0]]), points=128, volume_samples=100000,
                           surface_samples_count=50000)
    assert rep["visibility_error_mean"] < 0.002
    assert rep["visibility_error_p95"] < 0.01
    assert rep["volume_outside"] < 0.01 and rep["volume_uncovered"] < 0.005
    assert rep["hausdorff_mesh_to_spheres"] < 0.002 + rep["hausdorff_resolution"]
    assert rep["hausdorff_spheres_to_mesh"] < 0.002 + rep["hausdorff_resolution"]


def test_visibility_error_of_a_wrong_radius_against_the_oracle(ball):
    """Mesh: the unit ball; spheres: one of radius 0.8. Per lobe the error must be the exact
    difference of the two balls' visibilities (the oracle integrates both)."""
    rng = np.random.default_rng(5)
    origins, axes, sharp = probe_lobes(np.zeros(3), 1.0, 32, rng)
    small = np.array([[0.0, 0.0, 0.0, 0.8]])
    err, _, _ = visibility_errors(RayScene([ball]), small, origins, axes, sharp, 2048)
    exact = np.abs(reference_visibility(origins, axes, sharp, small)
                   - reference_visibility(origins, axes, sharp, np.array([[0.0, 0.0, 0.0, 1.0]])))
    assert np.max(np.abs(err - exact)) < 0.015
    assert abs(err.mean() - exact.mean()) < 0.003
    assert exact.mean() > 0.05  # the case is not trivial


def _lens(r1, r2, d):
    """Volume of the intersection of two balls of radii r1, r2 at distance d (neither inside
    the other)."""
    return (np.pi * (r1 + r2 - d) ** 2 * (d * d + 2 * d * r2 - 3 * r2 * r2 + 2 * d * r1
                                          + 6 * r1 * r2 - 3 * r1 * r1) / (12 * d))


def test_volumes_and_hausdorff_of_two_balls_against_closed_forms(ball):
    """Unit ball mesh against spheres (+-0.5, 0, 0) of radius 0.6: volumes from the lens formula,
    Hausdorff distances from the construction."""
    spheres = np.array([[0.5, 0.0, 0.0, 0.6], [-0.5, 0.0, 0.0, 0.6]])
    rep = evaluate_spheres(ball, spheres, points=16, volume_samples=200000, surface_samples_count=100000)
    ball_v, small_v = 4.0 / 3.0 * np.pi, 4.0 / 3.0 * np.pi * 0.6 ** 3
    outside = 2.0 * (small_v - _lens(1.0, 0.6, 0.5))      # the two caps beyond the unit sphere
    union = 2.0 * small_v - _lens(0.6, 0.6, 1.0)
    assert rep["volume_outside"] == pytest.approx(outside / ball_v, abs=0.004)
    assert rep["volume_uncovered"] == pytest.approx((ball_v - (union - outside)) / ball_v, abs=0.01)
    tol = rep["hausdorff_resolution"] + 0.003
    # mesh -> spheres: the unit sphere's circle x = 0 is farthest from both spheres
    assert rep["hausdorff_mesh_to_spheres"] == pytest.approx(np.sqrt(1.25) - 0.6, abs=tol)
    # spheres -> mesh: the circle where the two spheres meet (x = 0, radius sqrt(0.11))
    assert rep["hausdorff_spheres_to_mesh"] == pytest.approx(1.0 - np.sqrt(0.11), abs=tol)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), m=st.integers(1, 12), scale=st.floats(1e-3, 1e3))
def test_sphere_kernels_against_numpy(seed, m, scale):
    rng = np.random.default_rng(seed)
    spheres = np.concatenate([rng.normal(size=(m, 3)), rng.uniform(0.05, 1.0, (m, 1))], axis=1) * scale
    o = rng.normal(size=(500, 3)) * 2 * scale
    d = rng.normal(size=(500, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    v = spheres[None, :, :3] - o[:, None, :]
    t = np.maximum(np.einsum("nmk,nk->nm", v, d), 0.0)
    perp = np.linalg.norm(v - t[..., None] * d[:, None, :], axis=2)
    hit = (perp <= spheres[None, :, 3]).any(axis=1)
    margin = np.min(np.abs(perp - spheres[None, :, 3]), axis=1) > 1e-9 * scale
    assert np.array_equal(rays_hit_spheres(o, d, spheres)[margin], hit[margin])
    dist = np.linalg.norm(o[:, None, :] - spheres[None, :, :3], axis=2) - spheres[None, :, 3]
    sd = union_signed_distance(o, spheres)
    assert np.all(np.isfinite(sd))
    np.testing.assert_allclose(sd, dist.min(axis=1), rtol=1e-12, atol=1e-12 * scale)
    np.testing.assert_array_equal(points_in_spheres(o, spheres), dist.min(axis=1) <= 0.0)


def test_paired_sample_noise_is_small():
    """1024 directions per lobe (the report's default) against 16384 on fitted spheres."""
    from sgbake.occluders.fit import fit_spheres
    from sgbake.occluders.params import SphereFitParams
    from sgbake.scene.procedural import torus

    mesh = torus()
    spheres = fit_spheres(mesh, SphereFitParams(count=12, method="coverage", samples=8000),
                          evaluate=False).spheres
    origins, axes, sharp = probe_lobes(np.zeros(3), 1.4, 128, np.random.default_rng(7))
    scene = RayScene([mesh])
    coarse, _, _ = visibility_errors(scene, spheres, origins, axes, sharp, 1024)
    fine, _, _ = visibility_errors(scene, spheres, origins, axes, sharp, 16384)
    assert fine.mean() > 0.01  # not trivially zero
    assert abs(coarse.mean() - fine.mean()) < 0.002
    assert np.percentile(np.abs(coarse - fine), 95) < 0.008
