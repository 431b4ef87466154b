"""Images through OpenImageIO: HDR/EXR in, EXR with sgbake header attributes out.

Every EXR sgbake writes records ``sgbake:formatVersion`` and the attributes its caller gives
(what it holds, layout, parameters), written atomically. Reading checks OpenImageIO's error state,
so a truncated or unreadable file is an :class:`~sgbake.errors.InputError` naming the file.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from sgbake import FORMAT_VERSION
from sgbake.errors import InputError, UsageError
from sgbake.io.atomic import atomic_path

#: Compression names OpenImageIO's EXR writer knows. It silently writes zip for an unknown name,
#: so names are checked here first.
EXR_COMPRESSIONS = ("none", "rle", "zips", "zip", "piz", "pxr24", "b44", "b44a", "dwaa", "dwab")


def _oiio():
    import OpenImageIO as oiio

    return oiio


def read_image(path, *, channels: int | None = None):
    """Read a whole image as float32 ``(height, width, channels)`` and its header attributes.

    Parameters
    ----------
    path : str or Path
    channels : int, optional
        Required channel count; a file with fewer is an error, extra channels (alpha) are dropped.

    Returns
    -------
    pixels : ndarray of shape (H, W, C), float32
    attributes : dict
        The header's extra attributes (``sgbake:*`` values decoded from JSON where they are JSON).
    """
    oiio = _oiio()
    path = Path(path)
    if not path.exists():
        raise InputError("file not found", path)
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise InputError(f"cannot open image: {_clean(oiio.geterror())}", path)
    try:
        spec = inp.spec()
        pixels = inp.read_image(0, 0, 0, spec.nchannels, "float")
        if pixels is None or inp.has_error:
            raise InputError(f"cannot read pixels (truncated or corrupt?): {_clean(inp.geterror())}", path)
        attributes = {}
        for attr in spec.extra_attribs:
            value = attr.value
            if isinstance(value, str) and attr.name.startswith("sgbake:"):
                try:
                    value = json.loads(value)
                except ValueError:
                    pass
            attributes[attr.name] = value
    finally:
        inp.close()
    pixels = np.asarray(pixels, dtype=np.float32).reshape(spec.height, spec.width, spec.nchannels)
    if channels is not None:
        if spec.nchannels < channels:
            raise InputError(f"expected {channels} channels, found {spec.nchannels}", path)
        pixels = pixels[..., :channels]
    return pixels, attributes


def _clean(message: str) -> str:
    """First line of an OpenImageIO error, without the file name it repeats; one line, short."""
    lines = [line.strip() for line in str(message).splitlines() if line.strip()]
    if not lines:
        return "unknown error"
    first = lines[0]
    if "): " in first:
        first = first.split("): ", 1)[1]
    return first[:200]


def write_exr(path, pixels, attributes: dict | None = None, *, compression: str = "zip",
              half: bool = False, channel_names=None) -> Path:
    """Write ``pixels`` ``(H, W, C)`` as an EXR with sgbake attributes, atomically.

    Attribute values that are not str/int/float are stored as JSON strings. ``half`` stores
    16-bit floats (about 3 significant digits), else 32-bit floats; float16 ``pixels`` with
    ``half`` are written without a conversion.
    """
    oiio = _oiio()
    if compression not in EXR_COMPRESSIONS:
        raise UsageError(f"unknown EXR compression {compression!r}; expected one of {', '.join(EXR_COMPRESSIONS)}")
    # float16 pixels for a half file go through as they are (no float32 round trip)
    keep = half and np.asarray(pixels).dtype == np.float16
    pixels = np.ascontiguousarray(pixels, dtype=np.float16 if keep else np.float32)
    if pixels.ndim == 2:
        pixels = pixels[..., None]
    height, width, nch = pixels.shape
    spec = oiio.ImageSpec(width, height, nch, "half" if half else "float")
    if channel_names is not None:
        spec.channelnames = tuple(channel_names)
    spec.attribute("compression", compression)
    spec.attribute("sgbake:formatVersion", int(FORMAT_VERSION))
    # OpenImageIO stamps the wall-clock time otherwise: the same inputs must give the same bytes.
    spec.attribute("DateTime", "")
    for key, value in (attributes or {}).items():
        if isinstance(value, bool) or not isinstance(value, (str, int, float)):
            value = json.dumps(value)
        spec.attribute(key, value)
    path = Path(path)
    with atomic_path(path) as tmp:
        out = oiio.ImageOutput.create(str(tmp))
        if out is None:
            raise InputError(f"cannot create image writer: {_clean(oiio.geterror())}", path)
        try:
            if not out.open(str(tmp), spec):
                raise InputError(f"cannot write: {_clean(out.geterror())}", path)
            if not out.write_image(pixels):
                raise InputError(f"cannot write pixels: {_clean(out.geterror())}", path)
        finally:
            out.close()
    return path


def read_attributes(path) -> dict:
    """Header attributes of an image without reading its pixels."""
    oiio = _oiio()
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise InputError(f"cannot open image: {_clean(oiio.geterror())}", path)
    try:
        spec = inp.spec()
        out = {"width": spec.width, "height": spec.height, "channels": spec.nchannels}
        for attr in spec.extra_attribs:
            value = attr.value
            if isinstance(value, str) and attr.name.startswith("sgbake:"):
                try:
                    value = json.loads(value)
                except ValueError:
                    pass
            out[attr.name] = value
        return out
    finally:
        inp.close()
