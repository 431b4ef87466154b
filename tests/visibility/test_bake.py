"""End-to-end bakes on procedural scenes, checked against ray-traced ∫ G V (real Embree rays)."""

from __future__ import annotations

import numpy as np
import pytest

from sgbake.errors import AssetError, UsageError
from sgbake.io.images import read_attributes
from sgbake.sg import halfspace_fraction
from sgbake.visibility import bake_visibility, is_occluded_anywhere, load
from sgbake.visibility.rays import RayScene
from sgbake.visibility.reference import reference_visible_fraction
from sgbake.scene.procedural import box_between, grid_plane, icosphere, plane_with_box


def _lobes(rng, normals, k):
    """Random lobes of sharpness 2..2000 (log-uniform), axes on the normal's side."""
    axis = rng.normal(size=(k, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    axis = np.where((np.sum(axis * normals, axis=1) < 0)[:, None], -axis, axis)
    return axis, np.exp(rng.uniform(np.log(2.0), np.log(2000.0), k))


@pytest.fixture(scope="module")
def plane_box(tmp_path_factory):
    meshes = plane_with_box(12)
    out = tmp_path_factory.mktemp("pb")
    results = bake_visibility(meshes, [0, 1], "vertex", 32, out_dir=out)
    return meshes, results, RayScene(meshes)


def test_plane_with_box_accuracy_at_vertices(plane_box):
    meshes, results, scene = plane_box
    asset = load(results[0].path)
    rng = np.random.default_rng(0)
    k = 300
    idx = rng.integers(0, asset.sample_count, k)
    axis, eta = _lobes(rng, asset.normals[idx], k)
    ref = reference_visible_fraction(scene, asset.positions[idx], asset.normals[idx], axis, eta)
    err = np.abs(asset.visible_fraction(idx, axis, eta) - ref)
    # done-when bound of issue #5: mean <= 0.03 at samples (measured 0.017 here; the tail comes
    # from the great-circle model at the box's corners, see docs/visibility.md)
    assert err.mean() < 0.03
    assert np.isfinite(err).all()


def test_bent_lookup_direction_against_ray_traced_visible_part(plane_box):
    # The runtime's bent lookup direction (VisibilityAsset.visible_part, the twin of
    # sgSsdf*VisiblePart) at ground vertices, for lobes aimed at the box and partly blocked by it,
    # against the mean direction of the visible part of 4096 vMF rays per lobe traced with
    # Embree. Measured (115 partly visible lobes): median angle to the traced mean 0.039 rad for the
    # bent direction, 0.32 rad for the axis.
    from sgbake.visibility.reference import vmf_directions

    meshes, results, scene = plane_box
    asset = load(results[0].path)
    rng = np.random.default_rng(5)
    near = np.flatnonzero(np.linalg.norm(asset.positions[:, [0, 2]], axis=1) < 1.6)
    idx = rng.choice(near, 300)
    target = np.array([0.0, 0.5, 0.0]) + rng.uniform(-0.6, 0.6, (300, 3))
    axis = target - asset.positions[idx]
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    eta = np.exp(rng.uniform(np.log(2.0), np.log(2000.0), 300))
    dirs = vmf_directions(axis, eta, 4096)
    normals = asset.normals[idx]
    above = np.einsum("knj,kj->kn", dirs, normals) > 0
    origins = np.repeat(asset.positions[idx] + scene.epsilon * normals, 4096, axis=0)
    visible = above & ~scene.occluded(origins, dirs.reshape(-1, 3)).reshape(300, 4096)
    frac = visible.mean(axis=1)
    total = np.sum(dirs * visible[..., None], axis=1)
    truth = total / np.maximum(np.linalg.norm(total, axis=1, keepdims=True), 1e-300)
    bent, fraction = asset.visible_part(idx, axis, eta)
    np.testing.assert_array_equal(fraction, asset.visible_fraction(idx, axis, eta))
    sel = (frac > 0.1) & (frac < 0.9)
    angle = lambda a: np.arccos(np.clip(np.sum(a * truth, axis=1), -1.0, 1.0))[sel]  # noqa: E731
    assert sel.sum() > 50
    assert np.median(angle(bent)) < 0.3 * np.median(angle(axis))
    assert np.isfinite(bent).all()


def test_sample_positions_and_normals_round_trip(plane_box):
    meshes, results, _ = plane_box
    asset = load(results[0].path)
    np.testing.assert_allclose(asset.positions, meshes[0].positions, atol=1e-6)  # float32 storage
    np.testing.assert_allclose(asset.normals, meshes[0].normals, atol=1e-6)
    attrs = read_attributes(results[0].path)
    assert attrs["sgbake:content"] == "ssdf" and attrs["sgbake:domain"] == "vertex"
    assert attrs["sgbake:sampleCount"] == meshes[0].vertex_count
    assert attrs["sgbake:tileSize"] == attrs["sgbake:storedResolution"] + 2 * attrs["sgbake:gutter"]


def test_open_plane_is_the_analytic_hemisphere(tmp_path):
    # a plane under a box: far from the box, visibility is the horizon alone and the SSDF
    # must give halfspace_fraction(eta, asin(n . axis)) (up to 8-bit quantization: 0.35 deg)
    meshes = [grid_plane(40.0, 20, name="wide"), box_between((-0.1, 0, -0.1), (0.1, 0.2, 0.1), name="tiny")]
    res = bake_visibility(meshes, [0], "vertex", 32, out_dir=tmp_path)
    asset = load(res[0].path)
    far = np.flatnonzero(np.linalg.norm(asset.positions[:, [0, 2]], axis=1) > 15)
    rng = np.random.default_rng(1)
    axis, eta = _lobes(rng, asset.normals[far], far.size)
    expected = halfspace_fraction(eta, np.arcsin(np.clip(np.sum(axis * asset.normals[far], 1), -1, 1)))
    # the box subtends under 2e-4 sr from there. What remains is quantization (half a step,
    # 0.0062 rad) times T's slope (up to sqrt(eta / 2 pi) = 18 at eta = 2000) and the bilinear
    # blend of asin(n.w) across a texel: measured mean 0.0023, p95 0.010, max 0.085
    err = np.abs(asset.visible_fraction(far, axis, eta) - expected)
    assert np.percentile(err, 95) < 0.03 and err.mean() < 0.01


def test_convex_sphere_alone_is_domain_none(tmp_path):
    sphere = icosphere(2)
    assert not is_occluded_anywhere([sphere], 0)
    res = bake_visibility([sphere], [0], "vertex", 16, out_dir=tmp_path)
    assert res[0].domain == "none" and res[0].path is None
    assert list(tmp_path.iterdir()) == []


def test_two_spheres_occlude_each_other(tmp_path):
    a = icosphere(2, 1.0, (-1.5, 0, 0), name="left")
    b = icosphere(2, 1.0, (1.5, 0, 0), name="right")
    assert is_occluded_anywhere([a, b], 0) and not is_occluded_anywhere([a], 0)
    res = bake_visibility([a, b], [0], "vertex", 32, out_dir=tmp_path)
    asset = load(res[0].path)
    # the point of 'left' nearest 'right', looking at it: the other sphere covers a cone of
    # half-angle asin(1 / 2) = 30 deg about +X from there, exactly occluded
    near = int(np.argmax(asset.positions[:, 0]))
    f = asset.visible_fraction([near], [[1.0, 0, 0]], [200.0])[0]
    scene = RayScene([a, b])
    ref = reference_visible_fraction(scene, asset.positions[[near]], asset.normals[[near]],
                                     np.array([[1.0, 0, 0]]), np.array([200.0]))[0]
    assert ref < 0.01 and f < 0.02
    # and the far side sees no occluder: the horizon only
    far = int(np.argmin(asset.positions[:, 0]))
    f = asset.visible_fraction([far], [[-1.0, 0, 0]], [20.0])[0]
    assert abs(f - halfspace_fraction(20.0, np.arcsin(asset.normals[far] @ [-1.0, 0, 0]))) < 0.01


def test_ssdf_interpolates_better_than_binary_between_vertices(plane_box):
    # mid-edge points of the ground: SSDF interpolation vs interpolating binary visibility
    meshes, results, scene = plane_box
    asset = load(results[0].path)
    ground = meshes[0]
    edges = ground.faces[:, [0, 1]]
    rng = np.random.default_rng(2)
    pick = edges[rng.integers(0, len(edges), 200)]
    mid = 0.5 * (ground.positions[pick[:, 0]] + ground.positions[pick[:, 1]])
    normal = np.tile([0.0, 1.0, 0.0], (len(mid), 1))
    axis, eta = _lobes(rng, normal, len(mid))
    ref = reference_visible_fraction(scene, mid, normal, axis, eta)
    d = 0.5 * (asset.signed_distance(pick[:, 0], axis) + asset.signed_distance(pick[:, 1], axis))
    ssdf_err = np.abs(halfspace_fraction(eta, d) - ref)
    # binary: each vertex's exact ray-traced fraction, averaged (what a per-vertex visibility
    # bake interpolates), the ghosting the SSDF avoids
    v0 = reference_visible_fraction(scene, ground.positions[pick[:, 0]], normal, axis, eta)
    v1 = reference_visible_fraction(scene, ground.positions[pick[:, 1]], normal, axis, eta)
    binary_err = np.abs(0.5 * (v0 + v1) - ref)
    assert ssdf_err.mean() < binary_err.mean()


def test_volume_probes_inside_a_sealed_box_are_moved_or_flagged(tmp_path):
    sealed = box_between((-1, -1, -1), (1, 1, 1), divisions=2, name="sealed")
    floor = grid_plane(6.0, 6, y=-1.5, name="floor")
    res = bake_visibility([sealed, floor], [0], "volume", 16, out_dir=tmp_path,
                          volume_box=[[-2, -1.4, -2], [2, 2, 2]], volume_dims=[5, 5, 5])
    asset = load(res[0].path)
    flags = asset.extras["flags"]
    inside_grid = np.all(np.abs(asset.positions) < 0.999, axis=1) & (flags == 0)
    # no probe left inside the box unflagged
    assert not inside_grid.any()
    assert res[0].counts["probes_moved"] + res[0].counts["probes_inside"] > 0
    assert res[0].counts["samples"] == 125


def test_volume_visible_fraction_at_points(tmp_path):
    meshes = plane_with_box(8)
    res = bake_visibility(meshes, [0], "volume", 32, out_dir=tmp_path,
                          volume_box=[[-1.5, 0.05, -1.5], [1.5, 1.6, 1.5]], volume_dims=[7, 5, 7])
    asset = load(res[0].path)
    scene = RayScene(meshes)
    rng = np.random.default_rng(4)
    k = 150
    # free points in the box, outside the block, lobes anywhere (no horizon)
    p = rng.uniform([-1.5, 0.05, -1.5], [1.5, 1.6, 1.5], size=(k, 3))
    p = p[~np.all(np.abs(p[:, [0, 2]]) < 0.7, axis=1) | (p[:, 1] > 1.2)]
    axis = rng.normal(size=(len(p), 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    eta = np.exp(rng.uniform(np.log(2.0), np.log(200.0), len(p)))
    est = asset.visible_fraction_at(p, None, axis, eta)
    ref = reference_visible_fraction(scene, p, None, axis, eta)
    # between probes (spacing 0.4-0.5) parallax moves the boundary: measured mean 0.034 (0.015
    # at the probes themselves), p95 0.12
    assert np.abs(est - ref).mean() < 0.08
    # the horizon joins in with a normal
    n = np.tile([0.0, 1.0, 0.0], (len(p), 1))
    with_h = asset.visible_fraction_at(p, n, axis, eta)
    # ... and nothing is more visible than the horizon alone lets it be
    assert (with_h <= halfspace_fraction(eta, np.arcsin(np.clip(axis[:, 1], -1, 1))) + 1e-12).all()


def test_volume_probes_on_a_floor_read_the_floor_under_them(tmp_path):
    """A grid whose bottom layer lies on the floor (the scene bounds' box, as the bake's probe
    volume of a floor is): just above the floor every downward lobe is blocked, and the
    interpolated probes must say so. Before the bottom probes were moved in front of the floor,
    their rays crossed it and read it open: for downward lobes 0.02-0.3 m above the floor the mean
    visible fraction was 0.91 against the ray-traced 0.02 (mean error 0.89; now 0.004)."""
    floor = grid_plane(6.0, 6, name="floor")
    res = bake_visibility([floor], [0], "volume", 32, out_dir=tmp_path,
                          volume_box=[[-2, 0.0, -2], [2, 1.6, 2]], volume_dims=[5, 5, 5])
    asset = load(res[0].path)
    flags = asset.extras["flags"]
    bottom = np.isclose(asset.positions[:, 1], 0.0, atol=1e-2)
    assert bottom.sum() == 25 and (flags[bottom] == 3).all() and (asset.positions[bottom, 1] > 0).all()
    assert (flags[~bottom] == 0).all()
    rng = np.random.default_rng(5)
    p = rng.uniform([-1.5, 0.02, -1.5], [1.5, 0.3, 1.5], size=(120, 3))
    axis = rng.normal(size=(len(p), 3))
    axis[:, 1] = -np.abs(axis[:, 1]) - 0.5  # every lobe below the horizontal
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    eta = np.exp(rng.uniform(np.log(4.0), np.log(200.0), len(p)))
    est = asset.visible_fraction_at(p, None, axis, eta)
    ref = reference_visible_fraction(RayScene([floor]), p, None, axis, eta)
    assert np.median(ref) < 0.01  # the floor blocks them (but for the tails of broad lobes)
    assert np.abs(est - ref).mean() < 0.05, np.abs(est - ref).mean()


def test_bad_parameters_are_usage_errors(tmp_path):
    meshes = plane_with_box(4)
    with pytest.raises(UsageError):
        bake_visibility(meshes, [0], "surface", out_dir=tmp_path)
    with pytest.raises(UsageError):
        bake_visibility(meshes, [0], "vertex", resolution=2, out_dir=tmp_path)
    with pytest.raises(UsageError):
        bake_visibility(meshes, [0], "vertex", resolution=16, stored_resolution=32, out_dir=tmp_path)
    with pytest.raises(UsageError):
        bake_visibility(meshes, [5], "vertex", out_dir=tmp_path)
    with pytest.raises(UsageError):
        bake_visibility(meshes, [0], "vertex", quantization=12, out_dir=tmp_path)


def test_reader_refuses_other_exr(tmp_path):
    from sgbake.io.images import write_exr

    path = write_exr(tmp_path / "x.exr", np.zeros((4, 4, 1)), {"sgbake:content": "prefiltered"})
    with pytest.raises(AssetError):
        load(path)


def test_16_bit_matches_float_more_closely(tmp_path):
    meshes = plane_with_box(6)
    r8 = load(bake_visibility(meshes, [0], "vertex", 16, 16, 8, out_dir=tmp_path / "a")[0].path)
    r16 = load(bake_visibility(meshes, [0], "vertex", 16, 16, 16, out_dir=tmp_path / "b")[0].path)
    # same maps, different rounding: the difference is within one 8-bit step (pi / 255)
    assert np.abs(r8.tiles - r16.tiles).max() <= np.pi / 255 + 1e-6


def test_bunny_vertex_domain(shared_data, tmp_path):
    from sgbake.io.meshes import load_mesh

    path = shared_data / "meshes" / "bun_zipper.ply"
    if not path.exists():
        pytest.skip("bunny absent")
    mesh = load_mesh(path)
    # R = 8 keeps the test short (9 M rays at the default R = 32 are in benchmarks/visibility.py)
    res = bake_visibility([mesh], [0], "vertex", 8, 8, out_dir=tmp_path)[0]
    assert res.domain == "vertex" and res.counts["samples"] == 35947
    asset = load(res.path)
    rng = np.random.default_rng(7)
    idx = rng.integers(0, asset.sample_count, 200)
    axis, eta = _lobes(rng, asset.normals[idx], 200)
    from sgbake.visibility import _clean_all

    scene = RayScene(_clean_all([mesh])[0])
    ref = reference_visible_fraction(scene, asset.positions[idx], asset.normals[idx], axis, eta, n=2048)
    err = np.abs(asset.visible_fraction(idx, axis, eta) - ref)
    # coarse settings (R = 8, texels of 25 degrees): measured mean 0.063; the default R = 32,
    # Rs = 16 is measured in benchmarks/visibility.py
    assert err.mean() < 0.08


def test_meshes_with_the_same_name_get_distinct_files(tmp_path):
    a = grid_plane(4.0, 4, name="part")
    b = grid_plane(4.0, 4, y=1.0, name="part")  # facing up under nothing, but b's underside...
    b.faces = b.faces[:, ::-1].copy()            # ... faces down onto a: both occluded
    b.normals = -b.normals
    res = bake_visibility([a, b], None, "vertex", 8, out_dir=tmp_path)
    paths = [r.path for r in res]
    assert all(p is not None for p in paths) and len(set(paths)) == 2
