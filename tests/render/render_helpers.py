"""Small procedural scenes for the render tests (built here, no files needed)."""

from __future__ import annotations

import numpy as np

from sgbake.render.reference import Materials, TriangleScene


def uv_sphere(centre=(0.0, 0.0, 0.0), radius=1.0, rings=24, segments=48, inward=False):
    """A UV sphere: vertices, exact normals, faces (outward winding unless ``inward``)."""
    theta = np.linspace(0.0, np.pi, rings + 1)
    phi = np.linspace(0.0, 2.0 * np.pi, segments + 1)[:-1]
    tt, pp = np.meshgrid(theta, phi, indexing="ij")
    n = np.stack([np.sin(tt) * np.sin(pp), np.cos(tt), np.sin(tt) * np.cos(pp)], -1).reshape(-1, 3)
    v = np.asarray(centre, float) + radius * n
    faces = []
    for i in range(rings):
        for j in range(segments):
            a = i * segments + j
            b = i * segments + (j + 1) % segments
            c = (i + 1) * segments + j
            d = (i + 1) * segments + (j + 1) % segments
            faces += [[a, c, b], [b, c, d]]
    f = np.array(faces)
    if inward:
        f = f[:, ::-1]
        n = -n
    return v, n, f


def box(lo=(-1.0, -1.0, -1.0), hi=(1.0, 1.0, 1.0), inward=False):
    """A closed axis-aligned box of 12 triangles with outward face normals (flat, 24 vertices);
    ``inward`` turns it into a room (normals and winding inward)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    verts, norms, faces = [], [], []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            u, w = [(axis + 1) % 3, (axis + 2) % 3]
            corners = []
            for a, b in ((0, 0), (1, 0), (1, 1), (0, 1)):
                p = np.where(sign > 0, hi, lo).astype(float).copy()
                p[u] = (lo[u], hi[u])[a]
                p[w] = (lo[w], hi[w])[b]
                corners.append(p)
            base = len(verts)
            normal = np.zeros(3)
            normal[axis] = sign
            verts += corners
            norms += [normal] * 4
            tri = [[0, 1, 2], [0, 2, 3]] if sign > 0 else [[0, 2, 1], [0, 3, 2]]
            faces += [[base + t for t in f] for f in tri]
    v, n, f = np.array(verts), np.array(norms), np.array(faces)
    return (v, -n, f[:, ::-1].copy()) if inward else (v, n, f)


def quad(size=2.0, y=0.0):
    """A horizontal square facing +Y."""
    s = size / 2
    v = np.array([[-s, y, -s], [s, y, -s], [s, y, s], [-s, y, s]], float)
    return v, np.tile([0.0, 1.0, 0.0], (4, 1)), np.array([[0, 2, 1], [0, 3, 2]])


def scene_of(*meshes, materials):
    """Merge ``(vertices, normals, faces[, material])`` tuples (material 0 by default)."""
    return TriangleScene.from_meshes([m if len(m) == 4 else (*m, 0) for m in meshes], materials)


def sg_environment(height=32, width=64, axis=(0.3, 0.8, 0.5), sharpness=8.0, peak=5.0, ambient=0.2):
    """A lat-long map of ``ambient + peak exp(sharpness (w.axis - 1))`` at texel centres, RGB."""
    from sgbake.sphere import latlong_directions

    d = latlong_directions(width, height)
    a = np.asarray(axis, float)
    a /= np.linalg.norm(a)
    val = ambient + peak * np.exp(sharpness * (d @ a - 1.0))
    return np.stack([val, 0.8 * val, 0.6 * val + 0.1], -1)


def texel_quadrature(env_pixels, integrand, sub=8, to_world=None):
    """``Σ_texel L_texel ∫_texel integrand(w) dw`` for a piecewise-constant lat-long map, with
    ``sub x sub`` midpoint cells per texel weighted by their exact solid angle."""
    from sgbake.sphere import latlong_solid_angles, latlong_to_direction

    h, w, _ = env_pixels.shape
    H, W = h * sub, w * sub
    u = (np.arange(W) + 0.5) / W
    v = (np.arange(H) + 0.5) / H
    uu, vv = np.meshgrid(u, v)
    d = latlong_to_direction(uu, vv).reshape(-1, 3)
    if to_world is not None:
        d = d @ np.asarray(to_world).T
    omega = (latlong_solid_angles(W, H) * np.ones((1, W))).reshape(-1)
    f = np.asarray(integrand(d), float).reshape(H, W, -1) * omega.reshape(H, W, 1)
    per_texel = f.reshape(h, sub, w, sub, -1).sum(axis=(1, 3))
    return np.sum(per_texel * env_pixels, axis=(0, 1))


__all__ = ["uv_sphere", "box", "quad", "scene_of", "sg_environment", "texel_quadrature", "Materials"]


def grid_quad(size=4.0, cells=16, y=0.0):
    """A horizontal square facing +Y, split into ``cells x cells`` quads (vertex-domain SSDFs
    need vertices where the shadow is)."""
    s = np.linspace(-size / 2, size / 2, cells + 1)
    xx, zz = np.meshgrid(s, s)
    v = np.stack([xx.ravel(), np.full(xx.size, y), zz.ravel()], axis=1)
    faces = []
    for i in range(cells):
        for j in range(cells):
            a = i * (cells + 1) + j
            b, c, d = a + 1, a + cells + 1, a + cells + 2
            faces += [[a, c, b], [b, c, d]]
    return v, np.tile([0.0, 1.0, 0.0], (len(v), 1)), np.array(faces)
