"""Visibility samples carry the normals the renderers shade with.

A room written as separate quads whose corner points coincide (the Cornell box's walls, most
architectural exports) must not get the normals of a position-merged mesh: merging averages the
floor's and the walls' normals at every corner, and on a quad every vertex is a corner, so the
SSDF's horizon would be tilted everywhere (measured on the Cornell box, default bake, 64 x 64,
interior pixels against two 512-spp references: 10.1 % from the reference before, 7.6 % after).
"""

from __future__ import annotations

import numpy as np
import pytest

from sgbake.io.meshes import Mesh, face_normals, vertex_normals
from sgbake.visibility import bake_visibility, load
from sgbake.visibility.rays import RayScene
from sgbake.visibility.reference import reference_visible_fraction


def _quad(corners):
    return np.asarray(corners, np.float64), np.array([[0, 1, 2], [0, 2, 3]], np.int64)


def _corner_room():
    """Floor, back wall and left wall of a 2 m room, each its own four points (coincident at the
    corners, as an OBJ export writes them), as one mesh with computed normals."""
    quads = [_quad([(-1, 0, 1), (1, 0, 1), (1, 0, -1), (-1, 0, -1)]),      # floor, +Y
             _quad([(-1, 0, -1), (1, 0, -1), (1, 2, -1), (-1, 2, -1)]),    # back wall, +Z
             _quad([(-1, 0, 1), (-1, 0, -1), (-1, 2, -1), (-1, 2, 1)])]    # left wall, +X
    positions = np.concatenate([q[0] for q in quads])
    faces = np.concatenate([q[1] + 4 * k for k, q in enumerate(quads)])
    return Mesh(positions, faces, vertex_normals(positions, faces), None, name="room", source="test:room")


@pytest.fixture(scope="module")
def room(tmp_path_factory):
    mesh = _corner_room()
    out = tmp_path_factory.mktemp("room")
    texel = load(bake_visibility([mesh], [0], "texel", 32, out_dir=out / "t", lightmap_size=32)[0].path)
    vertex = load(bake_visibility([mesh], [0], "vertex", 32, out_dir=out / "v")[0].path)
    return mesh, texel, vertex


def test_vertex_samples_keep_the_faces_normals(room):
    mesh, _, vertex = room
    # every vertex lies on one quad: its normal is that quad's, not the corner's average
    expected = np.repeat(face_normals(mesh.positions, mesh.faces)[::2], 4, axis=0)
    expected /= np.linalg.norm(expected, axis=1, keepdims=True)
    assert np.min(np.sum(vertex.normals * expected, axis=1)) > 0.9999


def test_texel_samples_keep_the_faces_normals(room):
    _, texel, _ = room
    covered = np.asarray(texel.extras["covered"]).astype(bool)
    n = texel.normals[covered]
    # each covered texel's normal is one of the three walls' axes
    assert np.min(np.max(np.abs(n), axis=1)) > 0.9999


def test_texel_visibility_near_the_corner_against_rays(room):
    """The stored SSDF against rays from each sample at its wall's true normal (an accuracy check;
    the two tests above are the ones the merged normals fail)."""
    mesh, texel, _ = room
    covered = np.nonzero(np.asarray(texel.extras["covered"]).astype(bool))[0]
    rng = np.random.default_rng(4)
    idx = rng.choice(covered, 200, replace=False)
    p = texel.positions[idx].astype(np.float64)
    # the true normal of each sample's wall: the plane it lies on (floor y = 0, back z = -1,
    # left x = -1), independent of what the bake stored
    planes = np.abs(np.stack([p[:, 1], p[:, 2] + 1.0, p[:, 0] + 1.0], axis=1))
    n = np.eye(3)[[1, 2, 0]][np.argmin(planes, axis=1)]
    # broad and narrow lobes toward the open side of the room, where the walls cut them
    axis = n + rng.normal(scale=0.6, size=n.shape) + np.array([0.5, 0.5, 0.5])
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    eta = np.exp(rng.uniform(np.log(2.0), np.log(200.0), len(idx)))
    ref = reference_visible_fraction(RayScene([mesh]), p, n, axis, eta, n=2048)
    err = np.abs(texel.visible_fraction(idx, axis, eta) - ref)
    assert np.isfinite(err).all()
    assert err.mean() < 0.03
