"""Texel domain: lightmap samples from the mesh's UVs or xatlas, against ray-traced references."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sgbake.visibility import bake_visibility, load
from sgbake.visibility.rays import RayScene
from sgbake.visibility.reference import reference_visible_fraction
from sgbake.scene.procedural import box_between, displaced_sphere, plane_with_box
from sgbake.visibility.texel import _chunks, rasterize, uvs_suitable


def _lobes(rng, normals, k, top=2000.0):
    axis = rng.normal(size=(k, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    axis = np.where((np.sum(axis * normals, axis=1) < 0)[:, None], -axis, axis)
    return axis, np.exp(rng.uniform(np.log(2.0), np.log(top), k))


@pytest.fixture(scope="module")
def ground(tmp_path_factory):
    meshes = plane_with_box(8)
    res = bake_visibility(meshes, [0], "texel", 32, out_dir=tmp_path_factory.mktemp("tx"), lightmap_size=24)
    return meshes, res[0], load(res[0].path), RayScene(meshes)


def test_uses_the_mesh_uvs_and_covers_the_plane(ground):
    meshes, res, asset, _ = ground
    assert res.report["uv_source"] == "mesh"
    assert asset.extras["covered"].all()  # the plane's UVs fill the unit square
    # a texel's sample is the point of the plane under its centre: uv = x / 4 + 0.5 (grid_plane)
    size = 24
    idx = np.arange(size * size)
    x, y = idx % size, idx // size
    np.testing.assert_allclose(asset.positions[:, 0], ((x + 0.5) / size - 0.5) * 4.0, atol=1e-5)
    np.testing.assert_allclose(asset.positions[:, 2], ((y + 0.5) / size - 0.5) * 4.0, atol=1e-5)


def test_accuracy_at_texels_and_between_them(ground):
    meshes, res, asset, scene = ground
    rng = np.random.default_rng(5)
    k = 200
    size = 24
    idx = rng.integers(0, size * size, k)
    normal = np.tile([0.0, 1.0, 0.0], (k, 1))
    axis, eta = _lobes(rng, normal, k)
    ref = reference_visible_fraction(scene, asset.positions[idx], normal, axis, eta)
    err = np.abs(asset.visible_fraction(idx, axis, eta) - ref)
    assert err.mean() < 0.03  # issue #5's bound at samples
    # mid-texel: halfway between two horizontal neighbours
    x, y = rng.integers(0, size - 1, k), rng.integers(0, size, k)
    uv = np.stack([(x + 1.0) / size, (y + 0.5) / size], 1)
    p = np.stack([(uv[:, 0] - 0.5) * 4.0, np.zeros(k), (uv[:, 1] - 0.5) * 4.0], 1)
    ref_mid = reference_visible_fraction(scene, p, normal, axis, eta)
    ssdf_err = np.abs(asset.visible_fraction_uv(uv, axis, eta) - ref_mid)
    # Between texels the bound holds too (measured 0.018). At this density (texels 0.17 apart,
    # the block 0.5+ away) interpolating exact binary visibility is better still (0.002): the
    # SSDF's own great-circle model error dominates; the ghosting comparison needs sparse
    # samples (tests/visibility/test_bake.py, docs/visibility.md).
    assert ssdf_err.mean() < 0.03


def test_xatlas_when_the_mesh_has_no_uvs(tmp_path):
    meshes = [dataclasses.replace(m, uvs=None) for m in plane_with_box(4)]
    res = bake_visibility(meshes, [1], "texel", 16, out_dir=tmp_path, lightmap_size=32)
    asset = load(res[0].path)
    assert res[0].report["uv_source"] == "xatlas"
    covered = asset.extras["covered"]
    assert covered.sum() > 0.3 * covered.size
    # every covered sample lies on the block's surface: distance to the box boundary ~ 0
    p = asset.positions[covered]
    lo, hi = np.array([-0.5, 0.0, -0.5]), np.array([0.5, 1.0, 0.5])
    on_face = np.min(np.minimum(np.abs(p - lo), np.abs(p - hi)), axis=1)
    assert on_face.max() < 1e-5 and ((p >= lo - 1e-6) & (p <= hi + 1e-6)).all()
    # normals are the box's face normals (smoothed only at the edges)
    assert (np.linalg.norm(asset.normals[covered], axis=1) > 0.99).all()


def test_overlapping_uvs_are_not_suitable():
    m = box_between(divisions=1)
    # every face mapped onto the same square: overlapping charts
    uv = np.tile(np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float), (6, 1))
    assert not uvs_suitable(uv, m.faces, 16)
    # the plane's grid UVs are fine
    from sgbake.scene.procedural import grid_plane

    g = grid_plane(1.0, 4)
    assert uvs_suitable(g.uvs, g.faces, 16)
    owner, _, _ = rasterize(g.uvs, g.faces, 16)
    assert (owner >= 0).all()


def test_chunks_bound_the_xatlas_input():
    m = displaced_sphere(4)  # 5120 triangles
    groups = _chunks(m.positions, m.faces, 1000)
    assert all(len(g) <= 1000 for g in groups)
    assert np.array_equal(np.sort(np.concatenate(groups)), np.arange(m.face_count))


def test_xatlas_atlases_are_destroyed_some_unwraps_later():
    """Each unwrap's xatlas atlas lives until HOLD_ATLASES later unwraps have run (destroyed at
    once, its scheduler's teardown can miss a worker's wake-up and hang: decision 191): at most
    HOLD_ATLASES stay alive, the oldest go first, and holding them changes no UV."""
    from sgbake.visibility import texel

    box = box_between(divisions=1)
    first = texel.xatlas_unwrap(box.positions, box.faces, 10)
    held = list(texel._held)
    for _ in range(texel.HOLD_ATLASES + 2):
        again = texel.xatlas_unwrap(box.positions, box.faces, 10)
    assert len(texel._held) == texel.HOLD_ATLASES
    assert not any(a is b for a in held[-1:] for b in texel._held)  # the first one's atlas is gone
    for a, b in zip(first[:3], again[:3]):
        np.testing.assert_array_equal(a, b)
    assert first[3] == again[3] == "xatlas"
