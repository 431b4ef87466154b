"""Procedural parts of the example scenes (lat-long skies and studios, simple meshes) and the
occlusion test meshes of the tests and benchmarks (a plane with a box, geodesic and bumpy spheres):
sgbake's one home for procedural shapes.

Written by sgbake's own code so the examples work on a fresh machine with no downloaded data.
All maps follow the lat-long convention of docs/conventions.md (``u = 0.5`` is +Z, top row +Y; see
:mod:`sgbake.sphere`), radiance in linear RGB, computed in float64 and stored as float32 EXR.
"""

from __future__ import annotations

import numpy as np

from sgbake import sphere
from sgbake.io.meshes import Mesh, vertex_normals

#: Sub-samples per texel side when rasterizing small bright shapes (sun disk, softbox edges):
#: measured for a 1.5 degree sun at 256x128 against the analytic solid angle 2 pi (1 - cos r):
#: 4x4 samples are 2.2 % off, 8x8 within 0.03 %, 16x16 0.12 % (tests/scene/test_procedural.py
#: holds 8x8 to 0.5 %).
SUPERSAMPLE = 8


def _supersampled_directions(width: int, height: int, n: int = SUPERSAMPLE):
    """Directions of ``n x n`` sub-samples of every texel: ``(height, width, n*n, 3)``."""
    off = (np.arange(n) + 0.5) / n
    u = (np.arange(width)[:, None] + off[None, :]).reshape(-1) / width
    v = (np.arange(height)[:, None] + off[None, :]).reshape(-1) / height
    d = sphere.latlong_to_direction(*np.meshgrid(u, v))  # (H*n, W*n, 3)
    d = d.reshape(height, n, width, n, 3).transpose(0, 2, 1, 3, 4)
    return d.reshape(height, width, n * n, 3)


def sky_map(width: int = 256, height: int = 128, *, sun_direction=(0.5, 0.6, 0.35),
            sun_radiance: float = 3000.0, sun_radius_degrees: float = 1.5,
            zenith=(0.25, 0.45, 0.95), horizon=(0.9, 0.95, 1.0), ground=(0.25, 0.22, 0.2)):
    """A clear sky with a sun: a zenith-to-horizon gradient, a dark ground, a bright disk.

    The sky ramps from ``horizon`` at the horizon to ``zenith`` as ``(1 - y)^3`` falls (a
    qualitative stand-in for Rayleigh scattering, not a physical model). The sun is a disk of
    ``sun_radiance`` (about 3000 times the sky: a clear sun's irradiance is a few times the sky's
    at these sizes, the ratio sharp SG lobes must capture). The disk is wider than the real 0.27
    degrees so a 256-wide map resolves it.

    Returns
    -------
    ndarray of shape (height, width, 3), float64
    """
    d = sphere.latlong_directions(width, height)
    y = d[..., 1:2]
    t = np.clip(1.0 - y, 0.0, 1.0) ** 3
    sky = np.asarray(zenith) * (1.0 - t) + np.asarray(horizon) * t
    # A soft 3-degree blend from sky to ground at the horizon avoids a one-texel discontinuity.
    blend = np.clip(y / np.sin(np.radians(3.0)) * 0.5 + 0.5, 0.0, 1.0)
    pixels = sky * blend + np.asarray(ground) * (1.0 - blend)
    sun = np.asarray(sun_direction, np.float64)
    sun /= np.linalg.norm(sun)
    sub = _supersampled_directions(width, height)
    inside = (sub @ sun) >= np.cos(np.radians(sun_radius_degrees))
    coverage = inside.mean(axis=-1)[..., None]
    sun_colour = np.array([1.0, 0.95, 0.88])
    return pixels * (1.0 - coverage) + coverage * sun_radiance * sun_colour


def sun_sky_map(width: int = 1024, *, sun_direction=(0.5, 0.6, 0.35), sun_peak: float = 1e5,
                sun_diameter_degrees: float = 0.5, block_rows: int = 256, **sky):
    """:func:`sky_map`'s sky with a small sun, in bounded memory: ``(width/2, width, 3)`` float32.

    The sun is a disk of ``sun_diameter_degrees`` (the real sun's is about 0.53) and radiance
    ``sun_peak``; its coverage of each texel is supersampled (:data:`SUPERSAMPLE` squared
    sub-samples) only in the rows and columns its disk can reach, and the sky is made in blocks
    of ``block_rows`` rows, so a 16384 x 8192 map needs little more than its own 1.6 GB.
    """
    height = int(width) // 2
    out = np.empty((height, int(width), 3), np.float32)
    for lo in range(0, height, block_rows):
        hi = min(height, lo + block_rows)
        out[lo:hi] = _sky_pixels(_latlong_rows(width, height, lo, hi), sky)
    sun = np.asarray(sun_direction, np.float64)
    sun /= np.linalg.norm(sun)
    radius = np.radians(0.5 * float(sun_diameter_degrees))
    u, v = sphere.direction_to_latlong(sun[None])
    r0 = max(0, int(np.floor((v[0] - radius / np.pi) * height)) - 1)
    r1 = min(height, int(np.ceil((v[0] + radius / np.pi) * height)) + 2)
    span = radius / max(np.sin(np.pi * (r0 + 0.5) / height), np.sin(np.pi * (r1 - 0.5) / height), 1e-6)
    c0 = int(np.floor((u[0] - span / (2 * np.pi)) * width)) - 1
    c1 = int(np.ceil((u[0] + span / (2 * np.pi)) * width)) + 2
    cols = np.arange(c0, c1) % int(width)
    off = (np.arange(SUPERSAMPLE) + 0.5) / SUPERSAMPLE
    uu = ((np.arange(c0, c1)[:, None] + off[None]).reshape(-1)) / width
    vv = ((np.arange(r0, r1)[:, None] + off[None]).reshape(-1)) / height
    sub = sphere.latlong_to_direction(*np.meshgrid(np.mod(uu, 1.0), vv))
    inside = (sub @ sun) >= np.cos(radius)
    cover = inside.reshape(r1 - r0, SUPERSAMPLE, c1 - c0, SUPERSAMPLE).mean(axis=(1, 3))[..., None]
    patch = out[r0:r1][:, cols].astype(np.float64)
    colour = np.array([1.0, 0.95, 0.88])
    out[r0:r1, cols] = patch * (1.0 - cover) + cover * float(sun_peak) * colour
    return out


def _latlong_rows(width, height, lo, hi):
    u = (np.arange(width) + 0.5) / width
    v = (np.arange(lo, hi) + 0.5) / height
    return sphere.latlong_to_direction(*np.meshgrid(u, v))


def _sky_pixels(d, sky):
    """:func:`sky_map`'s gradient and ground at directions ``d (..., 3)``."""
    zenith = np.asarray(sky.get("zenith", (0.25, 0.45, 0.95)))
    horizon = np.asarray(sky.get("horizon", (0.9, 0.95, 1.0)))
    ground = np.asarray(sky.get("ground", (0.25, 0.22, 0.2)))
    y = d[..., 1:2]
    t = np.clip(1.0 - y, 0.0, 1.0) ** 3
    grad = zenith * (1.0 - t) + horizon * t
    blend = np.clip(y / np.sin(np.radians(3.0)) * 0.5 + 0.5, 0.0, 1.0)
    return grad * blend + ground * (1.0 - blend)


def studio_map(width: int = 256, height: int = 128, *, background: float = 0.03, boxes=None):
    """A dark studio with rectangular softboxes.

    Each softbox is ``(direction, half_width_deg, half_height_deg, radiance)``: a rectangle in the
    tangent frame of ``direction`` (its height along the projection of +Y), edges anti-aliased by
    sub-sampling. The default is a key, a fill and a rim light plus a faint floor bounce.

    Returns
    -------
    ndarray of shape (height, width, 3), float64
    """
    if boxes is None:
        boxes = [((0.8, 0.55, 0.6), 18.0, 12.0, 40.0),    # key
                 ((-0.9, 0.3, 0.5), 25.0, 15.0, 8.0),     # fill
                 ((0.0, 0.5, -1.0), 8.0, 30.0, 25.0),     # rim, a tall strip behind
                 ((0.0, 1.0, 0.0001), 30.0, 30.0, 4.0)]   # overhead
    d = sphere.latlong_directions(width, height)
    y = d[..., 1:2]
    pixels = np.full(d.shape, background) * np.where(y < 0, 0.5, 1.0)
    sub = _supersampled_directions(width, height)
    for direction, hw, hh, radiance in boxes:
        a = np.asarray(direction, np.float64)
        a /= np.linalg.norm(a)
        up = np.array([0.0, 1.0, 0.0]) - a[1] * a
        if np.linalg.norm(up) < 1e-6:
            up = np.array([0.0, 0.0, 1.0]) - a[2] * a
        up /= np.linalg.norm(up)
        right = np.cross(up, a)
        facing = sub @ a
        # Gnomonic projection onto the box's plane: a flat rectangle seen from the centre.
        safe = np.where(facing > 1e-6, facing, 1.0)
        x, z = (sub @ right) / safe, (sub @ up) / safe
        inside = (facing > 1e-6) & (np.abs(x) <= np.tan(np.radians(hw))) & (np.abs(z) <= np.tan(np.radians(hh)))
        coverage = inside.mean(axis=-1)[..., None]
        pixels = pixels * (1.0 - coverage) + coverage * radiance
    return pixels


# --------------------------------------------------------------------------------------------
# meshes (counter-clockwise about the outward normal, per-vertex unit normals and UVs)
# --------------------------------------------------------------------------------------------

def _grid_faces(rows: int, cols: int, wrap_cols: bool = False):
    """Two triangles per cell of a ``(rows+1) x (cols+1)`` vertex grid, counter-clockwise when
    ``u`` runs along columns and ``v`` along rows in a right-handed (u, v, n) frame."""
    r, c = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
    stride = cols + 1
    a = r * stride + c
    b = a + 1
    cc = a + stride
    dd = cc + 1
    tri = np.concatenate([np.stack([a, cc, b], -1).reshape(-1, 3), np.stack([b, cc, dd], -1).reshape(-1, 3)])
    return tri.astype(np.int64)


def uv_sphere(radius: float = 1.0, rings: int = 24, segments: int = 48, name: str = "sphere") -> Mesh:
    """A UV sphere about the origin: a seam column doubled for the UVs; at each pole one vertex per
    segment (each with its own UV), the degenerate triangles dropped."""
    theta = np.linspace(0.0, np.pi, rings + 1)
    phi = np.linspace(0.0, 2.0 * np.pi, segments + 1)
    tt, pp = np.meshgrid(theta, phi, indexing="ij")
    n = np.stack([np.sin(tt) * np.sin(pp), np.cos(tt), np.sin(tt) * np.cos(pp)], -1).reshape(-1, 3)
    uv = np.stack([pp / (2 * np.pi), 1.0 - tt / np.pi], -1).reshape(-1, 2)
    faces = _grid_faces(rings, segments)
    p = radius * n
    area = np.linalg.norm(np.cross(p[faces[:, 1]] - p[faces[:, 0]], p[faces[:, 2]] - p[faces[:, 0]]), axis=1)
    faces = faces[area > 1e-12 * radius * radius]
    # Drop the pole vertices no triangle uses, so the USD points are exactly the mesh's vertices
    # (a vertex-domain SSDF has one sample per point).
    used = np.unique(faces)
    remap = np.full(p.shape[0], -1, np.int64)
    remap[used] = np.arange(used.size)
    return Mesh(p[used], remap[faces], n[used], uv[used], name=name, source="procedural:uv_sphere",
                normals_from_source=True)


def plane(size: float = 10.0, divisions: int = 1, name: str = "ground") -> Mesh:
    """A square in the XZ plane at y = 0, normal +Y, side ``size``."""
    s = np.linspace(-0.5 * size, 0.5 * size, divisions + 1)
    xx, zz = np.meshgrid(s, s, indexing="ij")
    p = np.stack([xx, np.zeros_like(xx), zz], -1).reshape(-1, 3)
    n = np.tile([0.0, 1.0, 0.0], (p.shape[0], 1))
    uv = (p[:, [0, 2]] / size) + 0.5
    faces = _grid_faces(divisions, divisions)
    # rows run along +X, columns along +Z: (x, z, y) is left-handed, so flip for +Y outward.
    faces = faces[:, [0, 2, 1]]
    return Mesh(p, faces, n, uv, name=name, source="procedural:plane", normals_from_source=True)


def torus(major: float = 1.0, minor: float = 0.4, rings: int = 48, sides: int = 24,
          name: str = "torus") -> Mesh:
    """A torus about +Y: self-occluding (its inner wall sees itself), so it needs an SSDF."""
    u = np.linspace(0.0, 2.0 * np.pi, rings + 1)
    v = np.linspace(0.0, 2.0 * np.pi, sides + 1)
    uu, vv = np.meshgrid(u, v, indexing="ij")
    centre = np.stack([np.sin(uu), np.zeros_like(uu), np.cos(uu)], -1)
    n = np.cos(vv)[..., None] * centre + np.sin(vv)[..., None] * np.array([0.0, 1.0, 0.0])
    p = major * centre + minor * n
    uv = np.stack([uu / (2 * np.pi), vv / (2 * np.pi)], -1).reshape(-1, 2)
    faces = _grid_faces(rings, sides)
    p, n = p.reshape(-1, 3), n.reshape(-1, 3)
    # orient by the normal: flip every face whose geometric normal disagrees with the vertex normal
    fn = np.cross(p[faces[:, 1]] - p[faces[:, 0]], p[faces[:, 2]] - p[faces[:, 0]])
    if np.mean(np.sum(fn * n[faces[:, 0]], axis=1)) < 0:
        faces = faces[:, [0, 2, 1]]
    return Mesh(p, faces, n, uv, name=name, source="procedural:torus", normals_from_source=True)


def box(size=(1.0, 1.0, 1.0), name: str = "box") -> Mesh:
    """An axis-aligned box about the origin, 24 vertices (flat normals), counter-clockwise outward."""
    half = 0.5 * np.asarray(size, np.float64)
    positions, normals, uvs, faces = [], [], [], []
    for axis in range(3):
        for sign in (1.0, -1.0):
            n = np.zeros(3)
            n[axis] = sign
            t = np.zeros(3)
            t[(axis + 1) % 3] = 1.0
            b = np.cross(n, t)
            base = len(positions)
            for su, sv in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                positions.append((n + su * t + sv * b) * half)
                normals.append(n)
                uvs.append(((su + 1) / 2, (sv + 1) / 2))
            faces += [(base, base + 1, base + 2), (base, base + 2, base + 3)]
    return Mesh(np.array(positions), np.array(faces, np.int64), np.array(normals), np.array(uvs, np.float64),
                name=name, source="procedural:box", normals_from_source=True)


# --------------------------------------------------------------------------------------------
# occlusion test meshes (tests and benchmarks): shared vertices where the surface is smooth
# --------------------------------------------------------------------------------------------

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


def box_between(lower=(-0.5, 0.0, -0.5), upper=(0.5, 1.0, 0.5), divisions: int = 1, name: str = "box") -> Mesh:
    """A closed axis-aligned box from ``lower`` to ``upper``, each face split into ``divisions^2``
    quads; flat-face vertices (``6 (divisions + 1)^2``, not shared between faces, so normals are
    the face normals), no UVs. (:func:`box` is the examples' box about the origin, with UVs.)"""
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
    return [grid_plane(4.0, divisions, name="ground"), box_between(divisions=2, name="block")]


def displaced_sphere(subdivisions: int, amplitude: float = 0.15, frequency: int = 5, name="bumpy") -> Mesh:
    """An icosphere with radial bumps: self-occluding, any size (benchmarks: 20 * 4^k triangles)."""
    m = icosphere(subdivisions, name=name)
    d = m.positions
    r = 1.0 + amplitude * np.sin(frequency * d[:, 0]) * np.sin(frequency * d[:, 1]) * np.sin(frequency * d[:, 2])
    p = d * r[:, None]
    return Mesh(p, m.faces, vertex_normals(p, m.faces), None, name=name, source=name)
