"""Supersampling the GL preview: render ``k`` times wider and taller, average each ``k x k`` block.

Why: the preview samples a material texture through GL's trilinear mip filter, whose kernel
(a box of ``2^L`` aligned texels, blended between two levels) is 2-4 times wider than the pixel
it stands for, while the Monte Carlo reference averages the texels over the pixel's own footprint
(decision 170). At ``k`` = 2 each sub-pixel's filter is half as wide and the block mean is a
closer estimate of the pixel's box. Measured on llvmpipe (decision 211, interior pixels,
noise-corrected, ``python -m benchmarks.minified_textures --full``): the minified checker at 96^2
3.3 % -> 2.3 % (k 2), 2.5 % (3), 2.0 % (4); the shared cow at 96^2 after a TINY bake 8.8 % ->
6.6 / 6.2 / 6.0 % (its untextured render is 5.7 % off, the TINY bake's visibility).

Every sub-pixel is shaded as a pixel is (the geometry too), so the block mean is the average of
the shading over the pixel; on interior pixels that differs from the reference's pixel-centre
geometry to second order in the pixel's size. Silhouette pixels get fractional coverage (the
mean of the blocks' alpha).
"""

from __future__ import annotations

import numpy as np

#: ``--supersample auto``: this factor when a material of the scene is textured (the mip filter
#: is what it helps), else 1 (an untextured preview keeps one sample per pixel centre, as the
#: viewer and the engines draw it).
AUTO_TEXTURED = 2
#: The largest factor the command accepts (16 x the fragments).
MAX_FACTOR = 4


def auto_factor(materials) -> int:
    """:data:`AUTO_TEXTURED` when any of ``materials`` (preview-surface dicts) carries a texture
    and none is a cut-out, else 1.

    A cut-out (``opacityThreshold > 0``) keeps one sample a pixel: the reference decides a
    cut-out at the pixel centre (decision 170), so a supersampled preview's partial coverage
    along the cut edges would be measured against a hard edge (the cut-out test's checker,
    magnified: 8.3 % after noise supersampled, within 5 % at one sample a pixel).
    """
    if any(m.get("opacityThreshold", 0.0) > 0.0 for m in materials):
        return 1
    return AUTO_TEXTURED if any(m.get("textures") for m in materials) else 1


def box_downsample(image, factor: int) -> np.ndarray:
    """Mean of each ``factor x factor`` block of ``image (factor H, factor W, C)``:
    ``(H, W, C)``, float32 (the sum in float64). ``factor`` 1 returns the image unchanged."""
    image = np.asarray(image)
    k = int(factor)
    if k == 1:
        return image
    h, w = image.shape[0] // k, image.shape[1] // k
    if (h * k, w * k) != image.shape[:2]:
        raise ValueError(f"image {image.shape[1]}x{image.shape[0]} is not a multiple of {k}")
    blocks = image.reshape(h, k, w, k, image.shape[2]).astype(np.float64)
    return blocks.mean(axis=(1, 3)).astype(np.float32)
