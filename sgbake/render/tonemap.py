"""Tone mapping for previews: exposure, a curve, then the sRGB encoding.

``display = srgb_oetf(curve(radiance * 2^exposure))``, per channel, with

* ``aces`` (default): Narkowicz 2015, "ACES Filmic Tone Mapping Curve" (the fitted rational
  ``x (2.51 x + 0.03) / (x (2.43 x + 0.59) + 0.14)``), clamped to [0, 1];
* ``reinhard``: ``x / (1 + x)`` (Reinhard et al. 2002, eq. 3, applied per channel);
* ``clamp``: ``min(x, 1)`` (no curve; for images already in [0, 1]).

The sRGB encoding is IEC 61966-2-1's piecewise OETF (linear below 0.0031308). Both renderers and
``--compare`` use this one function so their PNGs are comparable; metrics are computed on linear
radiance, not on tone-mapped values, except SSIM/FLIP which are defined on display values.
"""

from __future__ import annotations

import numpy as np

from sgbake.errors import UsageError

OPERATORS = ("aces", "reinhard", "clamp")


def srgb_oetf(x):
    """Linear [0, 1] → sRGB-encoded [0, 1] (IEC 61966-2-1)."""
    x = np.clip(np.asarray(x, np.float64), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)


def tonemap(rgb, exposure: float = 0.0, operator: str = "aces"):
    """Display values in [0, 1] of linear radiance ``(..., 3)``; float64, same shape."""
    if operator not in OPERATORS:
        raise UsageError(f"tone-mapping operator must be one of {', '.join(OPERATORS)}, got {operator!r}")
    x = np.maximum(np.nan_to_num(np.asarray(rgb, np.float64), nan=0.0, posinf=1e30), 0.0)
    x = x * 2.0 ** float(exposure)
    if operator == "aces":
        y = np.clip(x * (2.51 * x + 0.03) / (x * (2.43 * x + 0.59) + 0.14), 0.0, 1.0)
    elif operator == "reinhard":
        y = x / (1.0 + x)
    else:
        y = np.minimum(x, 1.0)
    return srgb_oetf(y)


def to_uint8(display):
    """[0, 1] display values → uint8 with rounding."""
    return np.clip(np.rint(np.asarray(display) * 255.0), 0, 255).astype(np.uint8)


def write_png(path, display):
    """Write display values ``(H, W, C)`` in [0, 1] as an 8-bit PNG, atomically (OpenImageIO)."""
    import OpenImageIO as oiio

    from sgbake.errors import InputError
    from sgbake.io.atomic import atomic_path

    pixels = to_uint8(display)
    if pixels.ndim == 2:
        pixels = pixels[..., None]
    h, w, c = pixels.shape
    spec = oiio.ImageSpec(w, h, c, "uint8")
    with atomic_path(path) as tmp:
        out = oiio.ImageOutput.create(str(tmp))
        if out is None or not out.open(str(tmp), spec) or not out.write_image(np.ascontiguousarray(pixels)):
            message = oiio.geterror() if out is None else out.geterror()
            raise InputError(f"cannot write PNG: {message.strip()}", path)
        out.close()
    return path


def write_image(path, image, exposure: float = 0.0, operator: str = "aces", attributes=None):
    """Write a linear RGBA render: ``.exr`` keeps the float values, ``.png`` is tone mapped."""
    from pathlib import Path

    from sgbake.io.images import write_exr

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".exr":
        return write_exr(path, image, attributes or {}, channel_names=("R", "G", "B", "A")[: image.shape[2]])
    if suffix == ".png":
        display = tonemap(image[..., :3], exposure, operator)
        if image.shape[2] == 4:
            display = np.concatenate([display, np.clip(image[..., 3:4], 0, 1)], axis=2)
        return write_png(path, display)
    raise UsageError(f"output must end in .exr or .png, got {path.name!r}")
