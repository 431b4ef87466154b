"""The packet tracer (``rtcOccluded16`` through ctypes) against ``embreex``'s one-ray ``run``."""

from __future__ import annotations

import numpy as np
import pytest

from sgbake.visibility import bake_visibility, load
from sgbake.visibility.packets import packet_scene, trace_maps
from sgbake.visibility.rays import RayScene
from sgbake.scene.procedural import displaced_sphere, grid_plane, plane_with_box
from sgbake.visibility.ssdf import map_directions
from sgbake.visibility.trace import make_rays, touching, trace_hits


def _scene():
    ball = displaced_sphere(3, amplitude=0.25, frequency=4, name="ball")
    ball.positions[:, 1] += 1.0
    return [ball, grid_plane(6.0, 16, y=-0.1, name="floor")]


@pytest.fixture(scope="module")
def scene():
    s = RayScene(_scene())
    if s.packets is None:
        pytest.skip("Embree 4 packets unavailable (embreex without libembree4)")
    return s


def _embreex_maps(scene, positions, normals, resolution):
    """The maps the one-ray path gives: :func:`make_rays`, ``EmbreeScene.run``, scatter."""
    o, d, flat = make_rays(positions, normals, resolution, scene.epsilon)
    hit = np.zeros(len(positions) * resolution * resolution, bool)
    hit[flat[np.asarray(scene.scene.run(o, d, query="OCCLUDED")) == 0]] = True
    return hit.reshape(len(positions), -1), len(o)


@pytest.mark.parametrize("resolution", [8, 32])
def test_maps_equal_embreex_surface_samples(scene, resolution):
    # every vertex of the bumpy ball (concave pits, the floor below): the same rays traced both
    # ways must give the same hits, ray for ray (no tolerance: the same float32 rays, the same
    # watertight triangle test in Embree's one-ray and 16-wide kernels)
    mesh = scene._meshes[0]
    ref, rays = _embreex_maps(scene, mesh.positions, mesh.normals, resolution)
    hit, traced = trace_hits(scene, mesh.positions, mesh.normals, resolution)
    assert traced == rays
    assert ref.sum() > 0.05 * rays  # the scene does occlude
    np.testing.assert_array_equal(hit, ref)


def test_maps_equal_embreex_probes(scene):
    # samples without a normal (probes): every direction, origins pushed along the ray
    rng = np.random.default_rng(3)
    probes = rng.uniform([-2, 0.0, -2], [2, 2.5, 2], size=(300, 3))
    ref, rays = _embreex_maps(scene, probes, None, 16)
    hit, traced = trace_hits(scene, probes, None, 16)
    assert traced == rays == 300 * 256
    np.testing.assert_array_equal(hit, ref)


def test_incoherent_rays_equal_embreex(scene):
    # random origins and directions (no coherence inside a packet, rays from inside the ball)
    rng = np.random.default_rng(4)
    o = rng.uniform([-3, -1, -3], [3, 3, 3], size=(20_000, 3)).astype(np.float32)
    d = rng.normal(size=(20_000, 3)).astype(np.float32)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    ref = np.asarray(scene.scene.run(o, d, query="OCCLUDED")) == 0
    assert 0.2 < ref.mean() < 0.9
    np.testing.assert_array_equal(scene.packets.occluded(o, d), ref)


def test_partial_packet_and_offsets(scene):
    # 3 samples at R 4: 16 directions each, about half above the horizon, so packets straddle
    # samples and the last is partial; hits land at base + s R^2 + t of a larger array
    mesh = scene._meshes[1]
    idx = np.array([5, 100, 200])
    ref, _ = _embreex_maps(scene, mesh.positions[idx], mesh.normals[idx], 4)
    hit = np.zeros(10 * 16, bool)
    traced = trace_maps(scene.packets.fn, scene.packets.scene, np.ascontiguousarray(mesh.positions[idx], np.float64),
                        np.ascontiguousarray(mesh.normals[idx], np.float64), True, map_directions(4),
                        float(scene.epsilon), np.zeros(3, np.bool_), hit, 2 * 16)
    assert traced == int((mesh.normals[idx] @ map_directions(4).T > 0).sum())
    assert not hit[:32].any() and not hit[32 + 48:].any()
    np.testing.assert_array_equal(hit[32:80].reshape(3, 16), ref)


def test_disabled_by_environment_gives_the_same_asset(tmp_path, monkeypatch):
    # plane_with_box(8): 8 plane vertices lie exactly on the box's side faces (touches at t = 0,
    # traced through embreex by trace_hits), the rest in packets; the asset must equal the
    # one-ray bake's to the bit
    meshes = plane_with_box(8)
    with_packets = bake_visibility(meshes, [0], "vertex", 16, out_dir=tmp_path / "a")[0]
    monkeypatch.setenv("SGBAKE_EMBREE_PACKETS", "0")
    assert packet_scene(meshes) is None
    assert RayScene(meshes).tracer.startswith("embreex")
    without = bake_visibility(meshes, [0], "vertex", 16, out_dir=tmp_path / "b")[0]
    assert without.counts["rays"] == with_packets.counts["rays"]
    np.testing.assert_array_equal(load(without.path).tiles, load(with_packets.path).tiles)


def test_touch_at_t0_is_a_hit_as_in_embreex():
    # samples whose origin lies exactly on a floor (a box's side-face vertex standing on it:
    # normal along the floor): Embree's one-ray kernel counts the touch at t = 0 as a hit in
    # every direction, the 16-wide kernel in none; trace_hits must find these samples and give
    # embreex's maps (a floor that let rays under a box through would leak light), while a
    # sample 1e-4 above the floor (beyond the probes' reach, eps / 16 = 3.5e-5 here) is no touch:
    # rays down hit, rays up do not, in both kernels
    floor = RayScene([grid_plane(4.0, 4, y=0.0)])
    if floor.packets is None:
        pytest.skip("Embree 4 packets unavailable")
    p = np.array([[0.3, 0.0, 0.2], [-0.7, 0.0, 0.1], [0.3, 1e-4, 0.2], [0.3, 0.5, 0.2]])
    n = np.array([[1.0, 0, 0], [0, 0, 1.0], [1.0, 0, 0], [0, 1.0, 0]])
    o, d, _ = make_rays(p[:1], n[:1], 8, floor.epsilon)
    assert (np.asarray(floor.scene.run(o, d, query="OCCLUDED")) == 0).all()
    assert not floor.packets.occluded(o, d).any()
    assert touching(floor, p, n, floor.epsilon).tolist() == [True, True, False, False]
    ref, _ = _embreex_maps(floor, p, n, 8)
    hit, _ = trace_hits(floor, p, n, 8)
    np.testing.assert_array_equal(hit, ref)
    dirs = map_directions(8)
    above = dirs @ n[2] > 0
    assert hit[0][dirs @ n[0] > 0].all()
    assert hit[2][above & (dirs[:, 1] < 0)].all() and not hit[2][above & (dirs[:, 1] > 0)].any()


def test_missing_or_foreign_library_falls_back(monkeypatch, tmp_path):
    # a wheel without libembree4 (path None) or with a file that is no Embree 4 library: no
    # packets, and the bake's tracer is embreex's run
    import sgbake.visibility.packets as packets

    meshes = plane_with_box(4)
    for path in (None, str(tmp_path / "libembree4.so.4")):
        if path is not None:
            (tmp_path / "libembree4.so.4").write_bytes(b"not a shared library")
        monkeypatch.setattr(packets, "_LIB", None)
        monkeypatch.setattr(packets, "_library_path", lambda path=path: path)
        assert packets.packet_scene(meshes) is None
        assert RayScene(meshes).tracer.startswith("embreex")
