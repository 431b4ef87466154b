"""Texel look-ups of material textures, float64: the Monte Carlo reference's, and the statement of
what the GL preview's sampler does.

A :class:`sgbake.scene.materials.Texture` holds what an input takes per texel (decoded, scaled
and biased), row 0 the image's top (st ``t = 1``). Both renderers look it up the OpenGL way
(OpenGL 4.5 core specification, 8.14 "Texture Minification" and 8.14.2 "Coordinate Wrapping and
Texel Selection"): texel centres at ``(i + 0.5) / W``, bilinear between the four nearest centres,
the wrap applied to the texel indices:

* ``repeat``: ``i mod W``; ``clamp``: ``clamp(i, 0, W - 1)`` (CLAMP_TO_EDGE);
* ``mirror``: GL's MIRRORED_REPEAT, period ``2W``;
* ``black``: a texel outside the image is 0 (CLAMP_TO_BORDER with a zero border).

They differ in how a pixel's texels are averaged: the preview samples a mip chain (trilinear,
the level from the pixel's st derivatives), the reference reads level
0 at one point of the pixel's st footprint per sample (``sgbake.render.reference.st_footprint``),
so its ``spp`` samples average the texels over the pixel's box. Where a texture is magnified
both read level 0 and agree to float32 rounding; where it is minified they differ by the mip
filter's kernel against the box: measured 3-6 % per pixel on a 64-cell checker at 3-5 texels a
pixel and 7 % on the shared cow's albedo at 16 (decision 170).
"""

from __future__ import annotations

import numpy as np

from sgbake.errors import UsageError

#: Wrap mode -> the code the preview's shader takes (``sgTextureWrap``).
WRAP_CODES = {"repeat": 0, "clamp": 1, "black": 2, "mirror": 3}


def transformed_st(texture, st) -> np.ndarray:
    """``st (N, 2)`` through the texture's UsdTransform2d: ``(N, 2)`` float64."""
    st = np.asarray(st, np.float64).reshape(-1, 2)
    m = np.asarray(texture.transform, np.float64)
    return st @ m[:, :2].T + m[:, 2]


def _wrapped(index, size: int, mode: str):
    """``(index into [0, size), inside mask)`` of integer texel indices under ``mode``."""
    if mode == "repeat":
        return np.mod(index, size), np.ones(index.shape, bool)
    if mode == "clamp":
        return np.clip(index, 0, size - 1), np.ones(index.shape, bool)
    if mode == "mirror":
        k = np.mod(index, 2 * size)
        return np.where(k >= size, 2 * size - 1 - k, k), np.ones(index.shape, bool)
    if mode == "black":
        inside = (index >= 0) & (index < size)
        return np.clip(index, 0, size - 1), inside
    raise UsageError(f"wrap mode must be one of {', '.join(WRAP_CODES)}, got {mode!r}")


def sample_bilinear(values, st, wrap=("repeat", "repeat")) -> np.ndarray:
    """Bilinear look-up of ``values (H, W, C)`` (row 0 at ``t = 1``) at ``st (N, 2)`` under the
    wrap modes ``(wrapS, wrapT)``: ``(N, C)`` float64, exact in float64 (the GL sampler's level-0
    result up to its 8-bit filter weights: GL allows sub-texel precision of 8 bits, so the two
    agree to 1/256 of a texel step)."""
    values = np.asarray(values, np.float64)
    h, w = values.shape[:2]
    st = np.asarray(st, np.float64).reshape(-1, 2)
    # image rows top to bottom; GL's t runs bottom to top: row = H - 1 - j
    x = st[:, 0] * w - 0.5
    y = st[:, 1] * h - 0.5
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = (x - x0)[:, None], (y - y0)[:, None]
    x0, y0 = x0.astype(np.int64), y0.astype(np.int64)
    out = np.zeros((len(st), values.shape[2]))
    for dx, wx in ((0, 1.0 - fx), (1, fx)):
        i, inside_i = _wrapped(x0 + dx, w, wrap[0])
        for dy, wy in ((0, 1.0 - fy), (1, fy)):
            j, inside_j = _wrapped(y0 + dy, h, wrap[1])
            texel = values[h - 1 - j, i] * (inside_i & inside_j)[:, None]
            out += wx * wy * texel
    return out


def vertex_tangents(positions, normals, uvs, faces) -> np.ndarray:
    """Per-vertex tangent frames ``(V, 4)`` float64 of a mesh with texture coordinates: xyz the
    unit tangent along increasing s, orthogonal to the vertex normal, w = +1 or -1 the handedness
    (bitangent = w * cross(n, t), along increasing t). Each triangle's tangent is solved from its
    st gradients and summed area-weighted into its vertices (Lengyel 2001, "Computing Tangent
    Space Basis Vectors for an Arbitrary Mesh"); a vertex whose triangles have no st gradient
    gets any tangent orthogonal to its normal."""
    from sgbake.sphere import orthonormal_basis

    p, n = np.asarray(positions, np.float64), np.asarray(normals, np.float64)
    st, f = np.asarray(uvs, np.float64), np.asarray(faces, np.int64)
    e1, e2 = p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]]
    d1, d2 = st[f[:, 1]] - st[f[:, 0]], st[f[:, 2]] - st[f[:, 0]]
    det = d1[:, 0] * d2[:, 1] - d2[:, 0] * d1[:, 1]
    r = np.where(np.abs(det) > 1e-20, 1.0 / np.where(np.abs(det) > 1e-20, det, 1.0), 0.0)[:, None]
    sdir = (e1 * d2[:, 1:2] - e2 * d1[:, 1:2]) * r
    tdir = (e2 * d1[:, 0:1] - e1 * d2[:, 0:1]) * r
    tan, bit = np.zeros_like(p), np.zeros_like(p)
    for k in range(3):
        np.add.at(tan, f[:, k], sdir)
        np.add.at(bit, f[:, k], tdir)
    t = tan - n * np.sum(n * tan, axis=1, keepdims=True)
    length = np.linalg.norm(t, axis=1, keepdims=True)
    fallback = np.stack([orthonormal_basis(v)[0] for v in n]) if np.any(length < 1e-12) else t
    t = np.where(length > 1e-12, t / np.maximum(length, 1e-300), fallback)
    w = np.where(np.sum(np.cross(n, t) * bit, axis=1) < 0.0, -1.0, 1.0)
    return np.concatenate([t, w[:, None]], axis=1)


def perturbed_normals(normals, tangents, tangent_space) -> np.ndarray:
    """Shading normals ``(N, 3)`` from a normal map: ``normalize(x T + y B + z n)`` with ``T`` the
    tangent made orthogonal to ``n`` and ``B = w cross(n, T)`` (the example shader's rule; the
    interpolated frame is re-orthogonalized per point, as MikkTSpace-style shaders do)."""
    n = np.asarray(normals, np.float64)
    n = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    t4 = np.asarray(tangents, np.float64)
    t = t4[:, :3] - n * np.sum(n * t4[:, :3], axis=1, keepdims=True)
    t = t / np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-300)
    b = np.cross(n, t) * np.where(t4[:, 3:4] < 0.0, -1.0, 1.0)
    m = np.asarray(tangent_space, np.float64)
    out = m[:, :1] * t + m[:, 1:2] * b + m[:, 2:3] * n
    length = np.linalg.norm(out, axis=1, keepdims=True)
    return np.where(length > 1e-12, out / np.maximum(length, 1e-300), n)


def point_inputs(surface: dict, st) -> dict:
    """The UsdPreviewSurface inputs of ``surface`` (:meth:`sgbake.scene.read.Material.preview_surface_inputs`)
    at ``N`` points with texture coordinates ``st (N, 2)``: every textured input becomes its
    texels' bilinear look-up, ``(N, 3)`` or ``(N,)``; the constants stay as they are."""
    out = {k: v for k, v in surface.items() if k not in ("textures", "opacityThreshold")}
    for name, texture in (surface.get("textures") or {}).items():
        value = sample_bilinear(texture.values, transformed_st(texture, st), texture.wrap)
        out[name] = value if value.shape[1] == 3 else value[:, 0]
    return out
