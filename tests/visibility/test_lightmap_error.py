"""The lightmap side chosen by the measured interpolation error (sgbake.visibility.lightmap_error),
against closed forms on real Embree scenes: a floor beside a long wall (the view factor of an
infinite strip) and the Cornell box when the shared meshes are there."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sgbake.scene.procedural import box_between, grid_plane
from sgbake.visibility.lightmap_error import (ERROR_BOUND, bilinear_lightmap, choose_lightmap, cosine_directions,
                                              interpolation_error, irradiance_terms, largest_side, surface_probes,
                                              texels_read, trimmed_error)
from sgbake.visibility.rays import RayScene
from sgbake.visibility.texel import default_lightmap_size, expand_lightmap, texel_samples

#: Height of the wall beside the floor.
WALL = 1.0


@pytest.fixture(scope="module")
def walled():
    """A 2 x 2 floor (two triangles, its own UVs) whose edge x = -1 meets a wall 1 high and 100
    long: at distance d from it the floor sees the sky through ``1/2 + d / (2 sqrt(d^2 + 1))``
    of its cosine-weighted hemisphere (the view factor of an infinite strip, crossed strings)."""
    floor = grid_plane(2.0, 1)
    wall = box_between((-1.2, 0.0, -50.0), (-1.0, WALL, 50.0), name="wall")
    return floor, RayScene([floor, wall])


def _open_sky(d):
    return 0.5 + d / (2.0 * np.sqrt(d * d + WALL * WALL))


def test_cosine_directions_have_the_cosine_density():
    d = cosine_directions(256)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-12)
    assert (d[:, 2] > 0).all()
    # E[cos] = 2/3 and E[cos^2] = 1/2 under cos / pi; the azimuths balance: E[x] = E[y] = 0
    assert abs(d[:, 2].mean() - 2.0 / 3.0) < 1e-4
    assert abs((d[:, 2] ** 2).mean() - 0.5) < 1e-3
    assert np.abs(d[:, :2].mean(axis=0)).max() < 5e-3


def test_visible_fraction_beside_a_wall_matches_the_view_factor(walled):
    floor, rays = walled
    x = np.linspace(-0.99, 0.99, 41)
    points = np.stack([x, np.zeros_like(x), np.zeros_like(x)], 1)
    terms = irradiance_terms(rays, points, np.tile([0.0, 1.0, 0.0], (41, 1)))
    assert terms.shape == (41, 7) and np.isfinite(terms).all()
    # 256 directions of a Fibonacci disk: measured 0.013 at most (0.005 with 1024)
    np.testing.assert_allclose(terms[:, 0], _open_sky(x + 1.0), atol=0.02)
    # the lobe along +Y sees the open sky; the one along -X looks at the wall
    assert (terms[:, 3] > terms[:, 2]).all()


def _sphere_quadrature(rows=200):
    """Midpoint lat-long quadrature of the sphere: ``(directions (N, 3), solid angles (N,))``."""
    theta = (np.arange(rows) + 0.5) / rows * np.pi
    phi = (np.arange(2 * rows) + 0.5) / (2 * rows) * 2 * np.pi
    t, p = np.meshgrid(theta, phi, indexing="ij")
    w = np.stack([np.sin(t) * np.cos(p), np.cos(t), np.sin(t) * np.sin(p)], -1).reshape(-1, 3)
    return w, (np.sin(t) * (np.pi / rows) * (np.pi / rows)).reshape(-1)


_SPHERE = _sphere_quadrature()


@settings(max_examples=15, deadline=None)
@given(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(0.05, 1.0))
def test_lobe_terms_under_an_open_sky_match_quadrature(nx, nz, ny):
    # one far triangle below the point: nothing above any horizon, so each term is the plain
    # integral of lobe x cosine / pi, checked against a fine lat-long quadrature
    n = np.array([nx, ny, nz]) / np.linalg.norm([nx, ny, nz])
    below = grid_plane(1.0, 1, y=-100.0)
    terms = irradiance_terms(RayScene([below]), np.zeros((1, 3)), n[None])[0]
    w, area = _SPHERE
    cos = np.maximum(w @ n, 0.0)
    assert abs(terms[0] - 1.0) < 1e-12
    for k, axis in enumerate(np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])):
        exact = np.sum(np.exp(4.0 * (w @ axis - 1.0)) * cos * area) / np.pi
        assert abs(terms[1 + k] - exact) < 0.01, (k, terms[1 + k], exact)


@settings(max_examples=50, deadline=None)
@given(st.integers(2, 12), st.floats(-3.0, 3.0), st.floats(-3.0, 3.0), st.floats(-3.0, 3.0))
def test_bilinear_lightmap_reads_texel_centres_and_planes_exactly(size, a, b, c):
    x, y = np.meshgrid(np.arange(size), np.arange(size), indexing="xy")
    grid = (a * x + b * y + c).reshape(-1, 1)
    centres = np.stack([(x.ravel() + 0.5) / size, (y.ravel() + 0.5) / size], 1)
    np.testing.assert_allclose(bilinear_lightmap(grid, size, centres), grid, atol=1e-9)
    rng = np.random.default_rng(size)
    uv = rng.uniform(0.5 / size, 1 - 0.5 / size, (64, 2))  # between texel centres: a plane is exact
    np.testing.assert_allclose(bilinear_lightmap(grid, size, uv)[:, 0], a * (uv[:, 0] * size - 0.5)
                               + b * (uv[:, 1] * size - 0.5) + c, atol=1e-9)


def test_trimmed_error_leaves_out_the_worst_percent_only():
    traced = np.ones((200, 7))
    read = traced * 1.02
    assert trimmed_error(read, traced) == pytest.approx(0.02)
    read[:2] = 0.0  # two contact-like probes, 1 % of 200
    assert trimmed_error(read, traced) == pytest.approx(0.02)
    read[:3] = 0.0  # a third is counted
    assert trimmed_error(read, traced) > 0.05
    assert trimmed_error(np.zeros((10, 7)), np.zeros((10, 7))) == 0.0


def test_sparse_texels_give_the_error_of_the_whole_lightmap(walled):
    # tracing only the texels the probes read (and those the dilation feeds them from) is the
    # same error as tracing every covered texel
    floor, rays = walled
    size = 16
    error, (positions, normals, extras) = interpolation_error(rays, floor, size, probes=128)
    _, _, uv = surface_probes(floor, extras, 128)
    terms = irradiance_terms(rays, *surface_probes(floor, extras, 128)[:2])
    grid = expand_lightmap(irradiance_terms(rays, positions, normals).astype(np.float32), positions, normals, extras)[0]
    assert error == pytest.approx(trimmed_error(bilinear_lightmap(grid, size, uv), terms), rel=1e-6)
    assert texels_read(extras, size, uv).sum() <= len(positions)


def test_error_against_the_closed_form_and_the_choice_on_a_smooth_floor(walled):
    floor, rays = walled
    # the interpolation error of the closed form itself, at the texel centres and the probes
    positions, _, extras = texel_samples(floor, 16)
    p, _, uv = surface_probes(floor, extras, 128)
    grid = expand_lightmap(_open_sky(positions[:, :1] + 1.0).astype(np.float32), positions, positions, extras)[0]
    closed = trimmed_error(bilinear_lightmap(grid, 16, uv), _open_sky(p[:, :1] + 1.0))
    measured, _ = interpolation_error(rays, floor, 16, probes=128)
    # the measure adds its quadrature (coherent between nearby points, measured 0.2 %) and the
    # lobe terms, which vary more than the uniform one
    assert closed < measured < closed + 0.01, (closed, measured)
    # a smooth shadow: the default side is kept
    _, _, ex, report = choose_lightmap(rays, floor)
    assert int(ex["lightmap_size"][0]) == default_lightmap_size(floor.face_count) == 32
    assert report["lightmap_errors"][32] <= ERROR_BOUND and "32^2" in report["lightmap_choice"]


def test_largest_side():
    assert [largest_side(s) for s in (32, 64, 128, 256, 512)] == [128, 256, 256, 256, 512]


def test_the_cornell_box_doubles_until_the_bound(shared_data):
    from sgbake.io.meshes import load_mesh

    obj = shared_data / "meshes" / "CornellBox-Original.obj"
    if not obj.exists():
        pytest.skip("the shared Cornell box is absent")
    mesh = load_mesh(obj)
    rays = RayScene([mesh])
    _, _, ex, report = choose_lightmap(rays, mesh)
    errors = report["lightmap_errors"]
    # 36 triangles: the default is 32^2, whose bilinear reads are 7.8 % off (measured); 64^2 3.3 %
    assert sorted(errors) == [32, 64] and errors[32] > ERROR_BOUND >= errors[64]
    assert int(ex["lightmap_size"][0]) == 64


def test_a_texel_bake_without_a_side_reports_its_measure(walled, tmp_path):
    from sgbake.visibility import bake_visibility
    from sgbake.visibility.params import SsdfParams

    floor, _ = walled
    wall = box_between((-1.2, 0.0, -50.0), (-1.0, WALL, 50.0), name="wall")
    (result,) = bake_visibility([floor, wall], [0], "texel", 8, out_dir=tmp_path)
    assert result.report["lightmap_size"] == 32 and list(result.report["lightmap_errors"]) == [32]
    assert result.report["lightmap_errors"][32] <= ERROR_BOUND and "<= 0.050" in result.report["lightmap_choice"]
    (fixed,) = bake_visibility([floor, wall], [0], "texel", 8, out_dir=tmp_path / "fixed", lightmap_size=16)
    assert fixed.report["lightmap_size"] == 16 and "lightmap_errors" not in fixed.report
    # the stage key names the rule when no side is given, the side when one is
    assert SsdfParams(domain="texel").key_params()["lightmap_size"] == "measured"
    assert SsdfParams(domain="texel", lightmap_size=16).key_params()["lightmap_size"] == 16
    assert "lightmap_size" not in SsdfParams(domain="vertex").key_params()


def test_probes_of_a_mesh_without_area_are_finite():
    import dataclasses

    flat = grid_plane(2.0, 1)
    flat = dataclasses.replace(flat, positions=flat.positions * np.array([1.0, 0.0, 0.0]))  # a segment
    p, n, uv = surface_probes(flat, {"uv_faces": flat.faces, "uv_vertex": np.arange(flat.vertex_count),
                                     "uvs": flat.uvs}, 16)
    assert np.isfinite(p).all() and np.isfinite(n).all() and np.isfinite(uv).all()
