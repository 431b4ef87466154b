"""sgbake's baked EXRs as KTX2 textures an engine uploads as they are (:mod:`sgbake.export.ktx2`).

* prefiltered chain (EXR layout ``cube-mip-strip``) -> a cube map with one mip level per chain
  level, ``VK_FORMAT_R16G16B16A16_SFLOAT`` (alpha 1). float32 -> half rounds to nearest: relative
  error at most 2^-11 (4.9e-4) for values in half's normal range [6.1e-5, 65504], absolute error
  at most 2^-25 below it (IEEE 754-2008 binary16). A chain with a value above 65504 (a sun at a
  sharp level) is written ``VK_FORMAT_R32G32B32A32_SFLOAT`` instead: bit-exact, never Inf.
* BRDF lobe tables (EXR layout ``lobes-side-by-side``, RGBA float32) -> one 2D array texture per
  table size, one layer per table, ``VK_FORMAT_R32G32B32A32_SFLOAT``: bit-exact.
* SSDF atlases (EXR of integer codes ``k`` in ``[0, 2^bits - 1]``) -> a 2D texture
  ``VK_FORMAT_R8_UNORM`` (bits <= 8) or ``VK_FORMAT_R16_UNORM`` (bits <= 16) holding ``k`` itself,
  so the codes are bit-exact. A UNORM sampler returns ``v = k / (2^B - 1)`` (B = 8 or 16; Vulkan
  1.3 specification, "Conversion from Normalized Fixed-Point to Floating-Point"), and the distance
  is ``d = v * dequantize[0] + dequantize[1]`` radians with the constants of :func:`ssdf_encoding`;
  the codes quantize the distance to within half a code step, ``scale / (2^bits - 1) / 2``.
"""

from __future__ import annotations

import json

import numpy as np

from sgbake.errors import AssetError
from sgbake.export.ktx2 import Texture

HALF_MAX = 65504.0
FACE_ORDER = ["+X", "-X", "+Y", "-Y", "+Z", "-Z"]


def _read(path):
    from sgbake.io.images import read_image

    return read_image(path)


def chain_texture(path):
    """``(Texture, info)`` of a prefiltered chain EXR: a cube map, mip m = chain level m."""
    from sgbake.lighting.chain import CONTENT, LAYOUT, unpack_levels

    image, attrs = _read(path)
    if attrs.get("sgbake:content") != CONTENT or attrs.get("sgbake:layout") != LAYOUT:
        raise AssetError("not an sgbake prefiltered chain", path)
    sizes = [int(s) for s in attrs["sgbake:levelSizes"]]
    sharpness = [float(e) for e in attrs["sgbake:levelSharpness"]]
    levels = unpack_levels(image[..., :3], sizes, [int(o) for o in attrs["sgbake:levelOffsets"]])
    peak = max(float(np.max(lv)) for lv in levels)
    if not all(np.isfinite(lv).all() for lv in levels):
        raise AssetError("prefiltered chain holds NaN or infinite values", path)
    name, dtype = (("VK_FORMAT_R16G16B16A16_SFLOAT", "<f2") if peak <= HALF_MAX
                   else ("VK_FORMAT_R32G32B32A32_SFLOAT", "<f4"))
    out = []
    for lv in levels:
        rgba = np.ones(lv.shape[:3] + (4,), dtype)
        rgba[..., :3] = lv
        out.append(rgba[None])
    kv = {"sgbake:content": CONTENT, "sgbake:levelSharpness": json.dumps(sharpness),
          "sgbake:faceOrder": " ".join(FACE_ORDER)}
    info = {"levelSharpness": sharpness, "levelSizes": sizes}
    return Texture(name, out, key_values=kv), info


def lut_array(paths):
    """``[(Texture, [(path, header), ...])]``: the BRDF tables at ``paths`` grouped by size, each
    group one 2D array texture (layer l = the group's l-th table), RGBA float32 as stored."""
    groups = {}
    for path in paths:
        image, attrs = _read(path)
        if attrs.get("sgbake:content") != "brdf-lut" or image.shape[2] != 4:
            raise AssetError("not an sgbake BRDF lobe table", path)
        if not np.isfinite(image).all():
            raise AssetError("BRDF lobe table holds NaN or infinite values", path)
        groups.setdefault(image.shape, []).append((path, image, attrs))
    out = []
    for members in groups.values():
        layers = np.stack([np.asarray(img, "<f4") for _, img, _ in members])[:, None]
        kv = {"sgbake:content": "brdf-lut", "sgbake:layers": json.dumps(
            [{"model": a["sgbake:model"], "lobes": int(a["sgbake:lobes"])} for _, _, a in members])}
        out.append((Texture("VK_FORMAT_R32G32B32A32_SFLOAT", [layers], array=True, key_values=kv),
                    [(p, a) for p, _, a in members]))
    return out


def ssdf_encoding(bits: int, dequantize) -> dict:
    """What an R8 / R16 UNORM sampler of the exported atlas returns and how it maps to radians."""
    stored = 8 if bits <= 8 else 16
    factor = ((1 << stored) - 1) / ((1 << bits) - 1)
    scale, bias = (float(v) for v in dequantize)
    return {"format": "VK_FORMAT_R8_UNORM" if stored == 8 else "VK_FORMAT_R16_UNORM",
            "bits": int(bits), "storedBits": stored,
            "sampled": f"v = code / {(1 << stored) - 1}",
            "dequantize": [scale * factor, bias],
            "distance": "d = v * dequantize[0] + dequantize[1] radians, positive where visible",
            "maxError": abs(scale) / ((1 << bits) - 1) / 2}


def ssdf_texture(path):
    """``(Texture, attributes, encoding)`` of an SSDF atlas EXR: the codes as R8 / R16 UNORM."""
    image, attrs = _read(path)
    if attrs.get("sgbake:content") != "ssdf":
        raise AssetError("not an SSDF asset", path)
    bits = int(attrs["sgbake:quantization"])
    if not 1 <= bits <= 16:
        raise AssetError(f"SSDF codes of {bits} bits do not fit R16", path)
    codes = image[..., 0]
    if not (np.isfinite(codes).all() and (codes == np.round(codes)).all()
            and codes.min() >= 0 and codes.max() <= (1 << bits) - 1):
        raise AssetError(f"SSDF atlas holds values that are not {bits}-bit codes", path)
    encoding = ssdf_encoding(bits, attrs["sgbake:dequantize"])
    dtype = "<u1" if encoding["storedBits"] == 8 else "<u2"
    level = codes.astype(dtype)[None, None, :, :, None]
    kv = {"sgbake:content": "ssdf", "sgbake:encoding": json.dumps(encoding, sort_keys=True)}
    return Texture(encoding["format"], [level], key_values=kv), attrs, encoding


__all__ = ["chain_texture", "lut_array", "ssdf_texture", "ssdf_encoding", "HALF_MAX", "FACE_ORDER"]
