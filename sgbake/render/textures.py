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

They differ in the level: the preview samples a mip chain (trilinear, the level from the pixel's
footprint), the reference reads level 0 at the point its ray hit. Where a texture is magnified
(a texel covers more than a pixel) both read level 0 and agree to float32 rounding; where it is
minified the preview averages texels the reference point-samples, so a pixel's mean over many
samples still agrees but a single sample does not (tests/render/test_textures.py measures both).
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


def point_inputs(surface: dict, st) -> dict:
    """The UsdPreviewSurface inputs of ``surface`` (:meth:`sgbake.scene.read.Material.preview_surface_inputs`)
    at ``N`` points with texture coordinates ``st (N, 2)``: every textured input becomes its
    texels' bilinear look-up, ``(N, 3)`` or ``(N,)``; the constants stay as they are."""
    out = {k: v for k, v in surface.items() if k not in ("textures", "opacityThreshold")}
    for name, texture in (surface.get("textures") or {}).items():
        value = sample_bilinear(texture.values, transformed_st(texture, st), texture.wrap)
        out[name] = value if value.shape[1] == 3 else value[:, 0]
    return out
