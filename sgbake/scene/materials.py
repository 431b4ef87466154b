"""UsdPreviewSurface materials as authored: constant inputs, inputs read from ``UsdUVTexture``
nodes, and per-face materials through ``UsdGeomSubset`` (family ``materialBind``).

This is the one reader of material networks: :func:`sgbake.scene.read.read_scene` calls it, so
the planner (the chain's roughness range), the GL preview and the Monte Carlo reference see the
same textures, decoded the same way.

Network nodes read (UsdPreviewSurface specification, openusd.org, "UsdUVTexture",
"UsdPrimvarReader", "UsdTransform2d"):

* ``UsdUVTexture``: ``file`` (resolved by USD relative to the layer that authored it), ``st``,
  ``wrapS``/``wrapT`` (``repeat``, ``clamp``, ``black``, ``mirror``; ``useMetadata`` reads the
  file's ``wrapmodes`` attribute and is ``black`` without one), ``scale``/``bias`` (float4,
  ``value = texel * scale + bias``), ``fallback``, ``sourceColorSpace`` (``raw``, ``sRGB``,
  ``auto``), outputs ``r``, ``g``, ``b``, ``a``, ``rgb``;
* ``UsdPrimvarReader_float2`` (``varname``): the st primvar;
* ``normal``: a tangent-space normal map (``texel * scale + bias``, the specification's
  ``scale = (2, 2, 2, 1)``, ``bias = (-1, -1, -1, 0)`` authored on the node; ``auto`` reads it raw);
* ``UsdTransform2d`` (``in``, ``scale``, ``rotation`` degrees, ``translation``):
  ``st' = R(rotation) (st * scale) + translation``, an affine map, exact when applied to the
  vertices' st before interpolation.

Colour: ``sRGB`` decodes the RGB channels by the IEC 61966-2-1 transfer function, never alpha
(alpha is linear, as in OpenGL's ``SRGB8_ALPHA8``); ``auto`` is sRGB for an 8-bit image with three
or more channels unless the file's ``oiio:ColorSpace`` says linear, raw otherwise (the rule of
Hydra's texture system). Alpha is read unassociated (``oiio:UnassociatedAlpha``), so a roughness
packed in the R channel of an RGBA PNG is not multiplied by its alpha.

Bad input is an :class:`~sgbake.errors.InputError` naming the layer and prim: a texture file that
does not resolve or is missing (not a fallback: the planner picks the chain's levels from the
texels, so a silent fallback would bake for another material than the asset holds; docs/usd-input.md),
a ``<UDIM>`` pattern (not supported), an image OpenImageIO cannot read (0 x 0, truncated: the
checks of :func:`sgbake.io.images.read_image`).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from sgbake.errors import InputError

#: The UsdPreviewSurface inputs a texture may drive, with the channels each reads.
TEXTURED_INPUTS = {"diffuseColor": 3, "specularColor": 3, "roughness": 1, "metallic": 1, "opacity": 1, "normal": 3}
#: UsdUVTexture output name -> channel indices.
OUTPUT_CHANNELS = {"r": (0,), "g": (1,), "b": (2,), "a": (3,), "rgb": (0, 1, 2)}
WRAP_MODES = ("repeat", "clamp", "black", "mirror")


@dataclasses.dataclass(frozen=True, eq=False)
class Texture:
    """One UsdPreviewSurface input read from a texture.

    Attributes
    ----------
    file : str
        The resolved image file.
    values : ndarray of shape (H, W, C), float32
        What the input takes at each texel: the decoded (linear) channels the connection reads,
        times ``scale`` plus ``bias``; row 0 is the image's top row (st ``t = 1``).
    wrap : tuple of (str, str)
        ``wrapS``, ``wrapT``: one of :data:`WRAP_MODES`.
    st : str
        The st primvar's name.
    transform : ndarray of shape (2, 3), float64
        ``st' = transform[:, :2] @ st + transform[:, 2]`` (UsdTransform2d; identity without one).
    colorspace : str
        ``sRGB`` or ``raw``: how the RGB channels were decoded.
    """

    file: str
    values: np.ndarray
    wrap: tuple = ("black", "black")
    st: str = "st"
    transform: np.ndarray = dataclasses.field(default_factory=lambda: np.array([[1.0, 0, 0], [0, 1.0, 0]]))
    colorspace: str = "raw"

    @property
    def range(self) -> tuple:
        """``(min, max)`` over texels and channels, float64: the values the input takes (with
        ``black`` wrap, 0 too, outside [0, 1]^2)."""
        lo, hi = float(np.min(self.values)), float(np.max(self.values))
        if "black" in self.wrap:
            lo, hi = min(lo, 0.0), max(hi, 0.0)
        return lo, hi


def srgb_to_linear(c):
    """IEC 61966-2-1 sRGB decoding (exact, float64 in, float64 out)."""
    c = np.asarray(c, np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((np.maximum(c, 0.04045) + 0.055) / 1.055) ** 2.4)


def _where(prim) -> str:
    layer = prim.GetStage().GetRootLayer()
    return f"{layer.realPath or layer.identifier}:{prim.GetPath()}"


def _source(inp):
    """``(attribute, is_output)`` producing the value of shader input ``inp`` through
    connections (NodeGraph interfaces included), or ``(None, False)`` when unauthored."""
    from pxr import UsdShade

    attrs = inp.GetValueProducingAttributes()
    if not attrs:
        return None, False
    attr = attrs[0]
    return attr, UsdShade.Utils.GetBaseNameAndType(attr.GetName())[1] == UsdShade.AttributeType.Output


def _value(shader, name, default):
    inp = shader.GetInput(name)
    if not inp:
        return default
    attr, is_output = _source(inp)
    if attr is None or is_output:
        return default
    value = attr.Get()
    return default if value is None else value


def _st(shader, where: str):
    """``(primvar name, transform (2, 3))`` of a UsdUVTexture's ``st`` input."""
    from pxr import UsdShade

    transform = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    inp = shader.GetInput("st")
    attr, is_output = _source(inp) if inp else (None, False)
    for _ in range(16):  # a chain of UsdTransform2d nodes ends at the primvar reader
        if attr is None or not is_output:
            return "st", transform
        node = UsdShade.Shader(attr.GetPrim())
        kind = str(node.GetIdAttr().Get() or "")
        if kind == "UsdTransform2d":
            transform = _compose(transform, node)
            nxt = node.GetInput("in")
            attr, is_output = _source(nxt) if nxt else (None, False)
        elif kind.startswith("UsdPrimvarReader_float2"):
            return str(_value(node, "varname", "st")), transform
        else:
            raise InputError(f"the texture's st comes from {kind or 'an unknown node'}, not a "
                             f"UsdPrimvarReader_float2 or UsdTransform2d", where)
    raise InputError("the texture's st passes through more than 16 UsdTransform2d nodes", where)


def _compose(outer, node) -> np.ndarray:
    """``outer`` after the UsdTransform2d ``node`` (``st' = R (st * s) + t``)."""
    s = np.asarray(_value(node, "scale", (1.0, 1.0)), np.float64)
    angle = math.radians(float(_value(node, "rotation", 0.0)))
    t = np.asarray(_value(node, "translation", (0.0, 0.0)), np.float64)
    c, si = math.cos(angle), math.sin(angle)
    inner = np.array([[c * s[0], -si * s[1], t[0]], [si * s[0], c * s[1], t[1]], [0, 0, 1.0]])
    return (np.vstack([outer, [0, 0, 1.0]]) @ inner)[:2]


def _wrap(token: str, attributes: dict, where: str) -> str:
    token = str(token)
    if token == "useMetadata":
        modes = str(attributes.get("wrapmodes", "")).split(",")
        token = {"periodic": "repeat", "clamp": "clamp", "mirror": "mirror"}.get(modes[0], "black")
    if token not in WRAP_MODES:
        raise InputError(f"wrap mode {token!r} is not one of {', '.join(WRAP_MODES)}, useMetadata", where)
    return token


def _colorspace(token: str, pixels, attributes: dict) -> str:
    token = str(token or "auto")
    if token in ("raw", "sRGB"):
        return token
    declared = str(attributes.get("oiio:ColorSpace", "")).lower()
    if "linear" in declared or declared in ("raw", "scene_linear"):
        return "raw"
    eight_bit = int(attributes.get("oiio:BitsPerSample", 8 if "srgb" in declared else 32)) <= 8
    return "sRGB" if eight_bit and pixels.shape[2] >= 3 else "raw"


def _image(file: str, where: str, memo: dict):
    """``(pixels, attributes, format)`` of a texture file, read once per read (``memo``)."""
    from sgbake.io.images import read_texture
    from sgbake.usd import assets

    if file not in memo:
        try:
            with assets.local_file(file) as local:  # through Ar: a usdz member reads as a file does
                memo[file] = read_texture(local)
        except InputError as err:
            raise InputError(f"texture {file}: {err.message}", where) from None
    return memo[file]


def _file(shader, where: str) -> str:
    """The resolved image file of a UsdUVTexture's ``file`` input (USD resolves it through Ar,
    anchored to the layer that authored it; :func:`sgbake.usd.assets.local_file` refuses a
    FIFO or device when it is read)."""
    asset = _value(shader, "file", None)
    authored = getattr(asset, "path", "") if asset is not None else ""
    if not authored:
        raise InputError("a UsdUVTexture has no inputs:file", where)
    if "<UDIM>" in authored.upper():
        raise InputError(f"texture {authored}: UDIM tiles are not supported (one image per texture)", where)
    resolved = getattr(asset, "resolvedPath", "")
    if not resolved:
        raise InputError(f"texture {authored} not found (resolved relative to the layer that authors it)", where)
    return resolved


def read_texture_input(surface, name: str, memo: dict):
    """The :class:`Texture` driving UsdPreviewSurface input ``name`` of ``surface`` (a
    ``UsdShade.Shader``), or None when the input is a constant or unauthored. ``memo`` holds the
    images read so far (one read per file)."""
    from pxr import UsdShade

    inp = surface.GetInput(name)
    attr, is_output = _source(inp) if inp else (None, False)
    if attr is None or not is_output:
        return None
    node = UsdShade.Shader(attr.GetPrim())
    where = _where(attr.GetPrim())
    if str(node.GetIdAttr().Get() or "") != "UsdUVTexture":
        raise InputError(f"input {name} is connected to {node.GetIdAttr().Get() or 'a node'}; sgbake reads "
                         f"UsdUVTexture outputs and constants", where)
    output = UsdShade.Utils.GetBaseNameAndType(attr.GetName())[0]
    channels = OUTPUT_CHANNELS.get(str(output))
    if channels is None or len(channels) != TEXTURED_INPUTS[name]:
        raise InputError(f"input {name} reads output {output}, which gives {len(channels or ())} channels, "
                         f"not {TEXTURED_INPUTS[name]}", where)
    file = _file(node, where)
    pixels, attributes, fmt = _image(file, where, memo)
    token = _value(node, "sourceColorSpace", "auto")
    if name == "normal" and str(token) == "auto":
        token = "raw"  # a normal map holds vectors, not colours (the specification authors it raw)
    space = _colorspace(token, pixels, {**attributes, "oiio:BitsPerSample": 8 if fmt in ("uint8", "int8") else 32})
    values = _decoded(pixels, space, channels, node)
    wrap = tuple(_wrap(_value(node, w, "useMetadata"), attributes, where) for w in ("wrapS", "wrapT"))
    st, transform = _st(node, where)
    return Texture(file, values, wrap, st, transform, space)


def _decoded(pixels, space: str, channels: tuple, node) -> np.ndarray:
    """The channels an input reads, decoded and scaled: ``texel * scale + bias`` (float32). A
    missing channel reads the UsdUVTexture's ``fallback`` (alpha of an RGB image: 1)."""
    scale = np.asarray(_value(node, "scale", (1.0, 1.0, 1.0, 1.0)), np.float64)
    bias = np.asarray(_value(node, "bias", (0.0, 0.0, 0.0, 0.0)), np.float64)
    fallback = np.asarray(_value(node, "fallback", (0.0, 0.0, 0.0, 1.0)), np.float64)
    c = pixels.shape[2]
    out = []
    for k in channels:
        if k < c and not (k == 3 and c < 4):
            v = pixels[..., k].astype(np.float64)
        elif c == 1 and k < 3:  # a one-channel image is grey: r = g = b
            v = pixels[..., 0].astype(np.float64)
        elif k == 3:
            v = np.ones(pixels.shape[:2])
        else:
            v = np.full(pixels.shape[:2], fallback[k])
        if space == "sRGB" and k < 3:
            v = srgb_to_linear(v)
        out.append(v * scale[k] + bias[k])
    values = np.stack(out, axis=-1)
    if not np.all(np.isfinite(values)):
        raise InputError("the texture holds NaN or infinite texels", str(node.GetPath()))
    return values.astype(np.float32)


def subset_materials(prim, face_count: int, bound):
    """Per-face materials of a mesh from its ``UsdGeomSubset`` children of family
    ``materialBind``: ``(paths, index (F,) int64)`` over the triangulated faces (``paths[i]`` the
    material prim path, None for faces in no bound subset: they take the mesh's own), or None
    when the mesh has no such subset. ``bound(prim) -> path or None`` is the binding
    rule (the material prim path or None, by :meth:`UsdShade.MaterialBindingAPI.ComputeBoundMaterial`)."""
    from pxr import UsdGeom, UsdShade

    subsets = UsdShade.MaterialBindingAPI(prim).GetMaterialBindSubsets()
    if not subsets:
        return None
    counts = np.asarray(UsdGeom.Mesh(prim).GetFaceVertexCountsAttr().Get() or [], np.int64)
    polygon = np.repeat(np.arange(counts.size), np.where(counts >= 3, counts - 2, 0))
    if polygon.size != face_count:
        raise InputError(f"the mesh's {counts.size} polygons give {polygon.size} triangles, not the "
                         f"{face_count} read", _where(prim))
    owner = np.full(counts.size, -1, np.int64)
    paths = []
    for subset in subsets:
        material = bound(subset.GetPrim())
        indices = np.asarray(subset.GetIndicesAttr().Get() or [], np.int64)
        if indices.size and (indices.min() < 0 or indices.max() >= counts.size):
            raise InputError(f"GeomSubset {subset.GetPrim().GetName()} indexes face {int(indices.max())} of "
                             f"{counts.size}", _where(prim))
        if material is None:
            continue
        paths.append(material)
        owner[indices] = len(paths) - 1
    if not paths:
        return None
    paths.append(None)
    owner[owner < 0] = len(paths) - 1
    return tuple(paths), owner[polygon]
