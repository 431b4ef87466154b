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
from sgbake.io.files import check_declared_size, regular_file

#: Compression names OpenImageIO's EXR writer knows. It silently writes zip for an unknown name,
#: so names are checked here first.
EXR_COMPRESSIONS = ("none", "rle", "zips", "zip", "piz", "pxr24", "b44", "b44a", "dwaa", "dwab")

#: The largest image read: 2^16 texels a side and 2^29 texels (a 32768 x 16384 lat-long map; as
#: float32 RGB 6 GiB, a quarter of the machine's memory).
MAX_SIDE = 1 << 16
MAX_TEXELS = 1 << 29
#: Decoded float32 bytes per byte of file beyond which a header is not believed. Deflate (EXR zip,
#: PNG) tops out near 1032:1, and a float32 decode of half data doubles it; 4096 leaves room for
#: run-length coding of constant images while refusing a 100-byte file that claims gigabytes.
MAX_DECODE_RATIO = 4096.0
#: Headers of at most this many decoded bytes are believed whatever the file size (16 MiB).
DECODE_FLOOR = 1 << 24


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
    path = Path(path)
    pixels, attributes, _ = _read(path, unassociated=False)
    if channels is not None:
        nchannels = pixels.shape[2]
        if nchannels < channels:
            raise InputError(f"expected {channels} channels, found {nchannels}", path)
        pixels = pixels[..., :channels]
    return pixels, attributes


def check_image(path) -> tuple:
    """``(width, height, channels)`` from the header alone, with every check of
    :func:`read_image` that needs no pixels (a regular, non-empty file OpenImageIO opens, a size
    sgbake reads and the file could hold): for a plan that must fail where the bake would."""
    path = Path(path)
    inp, size = _open(path)
    try:
        spec = inp.spec()
        _check_spec(path, spec, size)
        return int(spec.width), int(spec.height), int(spec.nchannels)
    finally:
        inp.close()


def read_texture(path):
    """A texture as stored: ``(pixels (H, W, C) float32, attributes, format)``, ``format`` the
    file's per-channel data type (``"uint8"``, ``"half"``, ...). Alpha is read unassociated
    (``oiio:UnassociatedAlpha``: colour channels are not multiplied by alpha, so channels that
    pack other data than colour come back as stored); the header and size checks of
    :func:`read_image`."""
    return _read(Path(path), unassociated=True)


def _read(path: Path, *, unassociated: bool):
    """``(pixels (H, W, C) float32, attributes, format)`` after the header and size checks."""
    inp, size = _open(path, unassociated=unassociated)
    try:
        spec = inp.spec()
        _check_spec(path, spec, size)
        pixels = inp.read_image(0, 0, 0, spec.nchannels, "float")
        if pixels is None or inp.has_error:
            raise InputError(f"cannot read pixels (truncated or corrupt?): {_clean(inp.geterror())}", path)
        attributes, fmt = _attributes(path, spec), str(spec.format)
    finally:
        inp.close()
    return np.asarray(pixels, dtype=np.float32).reshape(spec.height, spec.width, spec.nchannels), attributes, fmt


def _open(path: Path, unassociated: bool = False):
    """``(ImageInput, file size)`` for a regular file OpenImageIO can open; :class:`InputError`
    for anything else (a FIFO or device is refused before OpenImageIO would block on it)."""
    oiio = _oiio()
    size = regular_file(path)
    if size == 0:
        raise InputError("the file is empty (0 bytes)", path)
    try:
        if unassociated:
            config = oiio.ImageSpec()
            config.attribute("oiio:UnassociatedAlpha", 1)
            inp = oiio.ImageInput.open(str(path), config)
        else:
            inp = oiio.ImageInput.open(str(path))
    except UnicodeDecodeError:
        inp = None
    if inp is None:
        raise InputError(f"cannot open image: {_clean(oiio.geterror())}", path)
    return inp, size


def _check_spec(path: Path, spec, file_bytes: int):
    """Refuse a header whose size no image sgbake reads has, or that its file cannot hold."""
    w, h, c = int(spec.width), int(spec.height), int(spec.nchannels)
    if w < 1 or h < 1 or c < 1:
        raise InputError(f"image has no pixels ({w} x {h}, {c} channels)", path)
    if w > MAX_SIDE or h > MAX_SIDE or w * h > MAX_TEXELS:
        raise InputError(f"image is {w} x {h}; sgbake reads at most {MAX_SIDE} a side and {MAX_TEXELS} texels", path)
    check_declared_size(path, w * h * c * 4, file_bytes, ratio=MAX_DECODE_RATIO, floor=DECODE_FLOOR,
                        what=f"the {w} x {h} x {c} image header")


def _attributes(path: Path, spec) -> dict:
    """The header's extra attributes (``sgbake:*`` strings decoded from JSON where they are)."""
    out = {}
    try:
        for attr in spec.extra_attribs:
            value = attr.value
            if isinstance(value, str) and attr.name.startswith("sgbake:"):
                try:
                    value = json.loads(value)
                except ValueError:
                    pass
            out[attr.name] = value
    except UnicodeDecodeError:
        raise InputError("the header holds text that is not UTF-8 (damaged file?)", path) from None
    return out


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
            closed = out.close()
        if not closed:
            raise InputError(f"cannot finish writing: {_clean(out.geterror()) or 'is the disk full?'}", path)
        _check_written(tmp, path, spec)
    return path


def _check_written(tmp: Path, path: Path, spec):
    """The file just written reads back with the size written. OpenImageIO's EXR writer can
    report success on a full disk and leave an empty file (seen on a full tmpfs); reading the
    header back before the rename keeps that from replacing a good file or exiting 0."""
    oiio = _oiio()
    inp = oiio.ImageInput.open(str(tmp)) if tmp.stat().st_size > 0 else None
    if inp is None:
        raise InputError("writing failed: the file does not read back (is the disk full?)", path)
    back = inp.spec()
    inp.close()
    if (back.width, back.height, back.nchannels) != (spec.width, spec.height, spec.nchannels):
        raise InputError("writing failed: the file reads back with another size (is the disk full?)", path)


def read_attributes(path) -> dict:
    """Header attributes of an image without reading its pixels (``width``, ``height``,
    ``channels`` and the extra attributes, as :func:`read_image` decodes them)."""
    path = Path(path)
    inp, size = _open(path)
    try:
        spec = inp.spec()
        _check_spec(path, spec, size)
        out = {"width": spec.width, "height": spec.height, "channels": spec.nchannels}
        out.update(_attributes(path, spec))
        return out
    finally:
        inp.close()
