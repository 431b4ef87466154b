"""Procedural meshes for tests, examples and benchmarks (no data files needed).

All are :class:`sgbake.io.meshes.Mesh` objects, counter-clockwise about outward normals, +Y up.
"""

from __future__ import annotations

import numpy as np

from sgbake.io.meshes import Mesh, vertex_normals


def grid_plane(size: float = 2.0, divisions: int = 8, y: float = 0.0, name: str = "plane") -> Mesh:
    """A square in the XZ plane at height ``y``, normal +Y, ``2 divisions^2`` triangles, with UVs."""
    n = divisions + 1
    t = np.linspace(-0.5 * size, 0.5 * size, n)
    xx, zz = np.meshgrid(t, t, indexing="xy")
    positions = np.stack([xx.ravel(), np.full(n * n, y), zz.ravel()], axis=1)
    i, j = np.meshgrid(np.arange(divisions), np.arange(divisions), indexing="xy")
    a = (j * n + i).ravel()
    b, c, d = a + 1, a + n, a + n + 1
    # counter-clockwise seen from +Y: (a, c, b) and (b, c, d)
    faces = np.concatenate([np.stack([a, c, b], 1), np.stack([b, c, d], 1)])
    uvs = np.stack([(xx.ravel() / size + 0.5), (zz.ravel() / size + 0.5)], axis=1)
    normals = np.tile([0.0, 1.0, 0.0], (n * n, 1))
    return Mesh(positions, faces.astype(np.int64), normals, uvs, name=name, source=name)


def box(lower=(-0.5, 0.0, -0.5), upper=(0.5, 1.0, 0.5), divisions: int = 1, name: str = "box") -> Mesh:
    """A closed axis-aligned box, each face split into ``divisions^2`` quads; flat-face vertices
    (24+ vertices, not shared between faces, so normals are the face normals)."""
    lo, hi = np.asarray(lower, float), np.asarray(upper, float)
    positions, faces, normals = [], [], []
    n = divisions + 1
    t = np.linspace(0.0, 1.0, n)
    uu, vv = np.meshgrid(t, t, indexing="xy")
    uu, vv = uu.ravel(), vv.ravel()
    i, j = np.meshgrid(np.arange(divisions), np.arange(divisions), indexing="xy")
    a = (j * n + i).ravel()
    quad = np.concatenate([np.stack([a, a + 1, a + n + 1], 1), np.stack([a, a + n + 1, a + n], 1)])
    offset = 0
    for axis in range(3):
        for sign in (-1.0, 1.0):
            u_ax, v_ax = (axis + 1) % 3, (axis + 2) % 3
            if sign < 0:
                u_ax, v_ax = v_ax, u_ax  # keep (u, v, normal) right-handed
            p = np.empty((n * n, 3))
            p[:, axis] = hi[axis] if sign > 0 else lo[axis]
            p[:, u_ax] = lo[u_ax] + uu * (hi[u_ax] - lo[u_ax])
            p[:, v_ax] = lo[v_ax] + vv * (hi[v_ax] - lo[v_ax])
            nrm = np.zeros(3)
            nrm[axis] = sign
            positions.append(p)
            normals.append(np.tile(nrm, (n * n, 1)))
            faces.append(quad + offset)
            offset += n * n
    return Mesh(np.concatenate(positions), np.concatenate(faces).astype(np.int64), np.concatenate(normals),
                None, name=name, source=name)


def icosphere(subdivisions: int = 2, radius: float = 1.0, center=(0.0, 0.0, 0.0), name: str = "sphere") -> Mesh:
    """A geodesic sphere: ``20 * 4^subdivisions`` triangles, shared vertices, radial normals."""
    g = (1.0 + 5.0 ** 0.5) / 2.0
    v = np.array([[-1, g, 0], [1, g, 0], [-1, -g, 0], [1, -g, 0], [0, -1, g], [0, 1, g], [0, -1, -g],
                  [0, 1, -g], [g, 0, -1], [g, 0, 1], [-g, 0, -1], [-g, 0, 1]], float)
    f = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
                  [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8],
                  [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]], np.int64)
    v = v / np.linalg.norm(v, axis=1, keepdims=True)
    for _ in range(subdivisions):
        edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
        uniq, inv = np.unique(edges, axis=0, return_inverse=True)
        inv = inv.reshape(-1)
        mid = v[uniq[:, 0]] + v[uniq[:, 1]]
        mid /= np.linalg.norm(mid, axis=1, keepdims=True)
        m = inv.reshape(3, -1).T + len(v)  # midpoints of edges (01, 12, 20) per face
        v = np.concatenate([v, mid])
        a, b, c = f[:, 0], f[:, 1], f[:, 2]
        ab, bc, ca = m[:, 0], m[:, 1], m[:, 2]
        f = np.concatenate([np.stack([a, ab, ca], 1), np.stack([b, bc, ab], 1),
                            np.stack([c, ca, bc], 1), np.stack([ab, bc, ca], 1)])
    positions = v * radius + np.asarray(center, float)
    return Mesh(positions, f, v.copy(), None, name=name, source=name)


def plane_with_box(divisions: int = 12) -> list:
    """The classic occlusion test: a 4 x 4 ground plane with a unit box standing on it."""
    return [grid_plane(4.0, divisions, name="ground"), box(divisions=2, name="block")]


def displaced_sphere(subdivisions: int, amplitude: float = 0.15, frequency: int = 5, name="bumpy") -> Mesh:
    """An icosphere with radial bumps: self-occluding, any size (benchmarks: 20 * 4^k triangles)."""
    m = icosphere(subdivisions, name=name)
    d = m.positions
    r = 1.0 + amplitude * np.sin(frequency * d[:, 0]) * np.sin(frequency * d[:, 1]) * np.sin(frequency * d[:, 2])
    p = d * r[:, None]
    return Mesh(p, m.faces, vertex_normals(p, m.faces), None, name=name, source=name)
