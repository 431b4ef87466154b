"""KTX 2.0 containers without supercompression: the writer sgbake's engine output uses, and a
reader for its own files (tests read them back with an independent reader as well).

Khronos, "KTX File Format Specification, version 2.0" (2020, rev. 3). What is written:

* the 12-byte identifier ``«KTX 20»\\r\\n\\x1A\\n`` (section 3.1);
* the header (section 3.2): ``vkFormat``, ``typeSize`` (bytes of one component), ``pixelWidth``,
  ``pixelHeight``, ``pixelDepth = 0`` (2D), ``layerCount`` (0: not an array), ``faceCount`` (1 or
  6), ``levelCount``, ``supercompressionScheme = 0``, then the index of the data format
  descriptor, the key/value data and the (absent) supercompression global data;
* the level index (section 3.4): ``byteOffset``, ``byteLength``, ``uncompressedByteLength`` of
  each mip level, level 0 (the largest) first;
* one Data Format Descriptor block of the Khronos Basic type (Khronos Data Format Specification
  1.3, section 5; version number 2), colour model RGBSDA, BT.709 primaries, linear transfer, one
  sample per channel (float samples: signed float, bounds -1.0 / 1.0 as float32 bits; UNORM
  samples: bounds 0 and 2^bits - 1), as KTX-Software's ``createDFDUnpacked`` writes them;
* key/value pairs sorted by key (section 3.11): ``KTXorientation`` (``"rd"``: x to the right, y
  down, row 0 first), ``KTXwriter``, and the caller's ``sgbake:*`` keys, values UTF-8 with a
  terminating NUL, each pair padded to 4 bytes;
* the mip levels from the smallest to the largest (section 3.9, ``levelImages``), each starting at
  a multiple of ``lcm(texel block size, 4)`` (``mipPadding`` zero bytes before it); inside a level
  layer by layer, face by face (cube faces ``+X -X +Y -Y +Z -Z``), rows from y = 0, no row padding.

Only the formats sgbake writes are known (:data:`FORMATS`); everything is little-endian.
"""

from __future__ import annotations

import dataclasses
import math
import struct

import numpy as np

from sgbake.errors import AssetError, UsageError

IDENTIFIER = bytes([0xAB, 0x4B, 0x54, 0x58, 0x20, 0x32, 0x30, 0xBB, 0x0D, 0x0A, 0x1A, 0x0A])
_HEADER = struct.Struct("<9I4I2Q")   # 9 header words, dfd/kvd offsets and lengths, sgd offset/length
_LEVEL = struct.Struct("<3Q")

# Khronos Data Format Specification 1.3: RGBSDA channel ids and sample qualifiers
_CHANNEL = {"R": 0, "G": 1, "B": 2, "A": 15}
_FLOAT, _SIGNED = 0x80, 0x40
_FLOAT_LOWER, _FLOAT_UPPER = 0xBF800000, 0x3F800000   # -1.0f, 1.0f


@dataclasses.dataclass(frozen=True)
class Format:
    """One Vulkan format: its enum value, numpy component type and channels."""

    name: str
    vk: int
    dtype: str           # little-endian numpy type of one component
    channels: str        # "R" or "RGBA"
    float_: bool

    @property
    def type_size(self) -> int:
        return np.dtype(self.dtype).itemsize

    @property
    def block_bytes(self) -> int:
        return self.type_size * len(self.channels)


#: vkFormat values from the Vulkan specification (VkFormat enum).
FORMATS = {f.name: f for f in (
    Format("VK_FORMAT_R8_UNORM", 9, "<u1", "R", False),
    Format("VK_FORMAT_R16_UNORM", 70, "<u2", "R", False),
    Format("VK_FORMAT_R16G16B16A16_SFLOAT", 97, "<f2", "RGBA", True),
    Format("VK_FORMAT_R32G32B32A32_SFLOAT", 109, "<f4", "RGBA", True),
)}
_BY_VK = {f.vk: f for f in FORMATS.values()}


@dataclasses.dataclass
class Texture:
    """A KTX2 texture in memory.

    Attributes
    ----------
    format : str
        A key of :data:`FORMATS`.
    levels : list of ndarray
        Level m of shape ``(layers, faces, height_m, width_m, channels)`` in the format's
        component type, ``width_m = max(1, width >> m)``.
    array : bool
        Written with ``layerCount = layers`` (a 2D array texture) rather than 0.
    key_values : dict of str to str
        Every key/value pair (the reader returns ``KTXorientation`` and ``KTXwriter`` too).
    """

    format: str
    levels: list
    array: bool = False
    key_values: dict = dataclasses.field(default_factory=dict)

    @property
    def layers(self) -> int:
        return int(self.levels[0].shape[0])

    @property
    def faces(self) -> int:
        return int(self.levels[0].shape[1])

    @property
    def height(self) -> int:
        return int(self.levels[0].shape[2])

    @property
    def width(self) -> int:
        return int(self.levels[0].shape[3])


def _check(texture: Texture) -> Format:
    """The texture's :class:`Format`, after checking every level's shape and type."""
    fmt = FORMATS.get(texture.format)
    if fmt is None:
        raise UsageError(f"KTX2 format {texture.format!r} is not one of {', '.join(FORMATS)}")
    if not texture.levels:
        raise UsageError("a KTX2 texture needs at least one level")
    layers, faces, height, width = texture.levels[0].shape[:4]
    if faces not in (1, 6) or (faces == 6 and width != height) or min(layers, width, height) < 1:
        raise UsageError(f"KTX2 level 0 has shape {texture.levels[0].shape}: expected (layers, 1 or 6 "
                         "faces, height, width, channels), square faces for a cube")
    if not texture.array and layers != 1:
        raise UsageError(f"{layers} layers need array=True")
    for m, level in enumerate(texture.levels):
        want = (layers, faces, max(1, height >> m), max(1, width >> m), len(fmt.channels))
        if level.shape != want:
            raise UsageError(f"KTX2 level {m} has shape {level.shape}, expected {want}")
        if level.dtype != np.dtype(fmt.dtype):
            raise UsageError(f"KTX2 level {m} is {level.dtype}, {fmt.name} takes {np.dtype(fmt.dtype)}")
    return fmt


def _dfd(fmt: Format) -> bytes:
    """The Data Format Descriptor: ``dfdTotalSize`` and one Basic descriptor block."""
    samples = b""
    bits = 8 * fmt.type_size
    for k, channel in enumerate(fmt.channels):
        if fmt.float_:
            kind, lower, upper = _CHANNEL[channel] | _FLOAT | _SIGNED, _FLOAT_LOWER, _FLOAT_UPPER
        else:
            kind, lower, upper = _CHANNEL[channel], 0, (1 << bits) - 1
        samples += struct.pack("<HBB4BII", k * bits, bits - 1, kind, 0, 0, 0, 0, lower, upper)
    block_size = 24 + len(samples)
    block = struct.pack("<IHH", 0, 2, block_size)           # vendor 0 | type 0, version 2, size
    block += struct.pack("<4B", 1, 1, 1, 0)                  # RGBSDA, BT.709, linear, straight alpha
    block += struct.pack("<4B", 0, 0, 0, 0)                  # texel block 1 x 1 x 1 x 1
    block += struct.pack("<8B", fmt.block_bytes, 0, 0, 0, 0, 0, 0, 0)
    block += samples
    return struct.pack("<I", 4 + len(block)) + block


def _key_values(pairs: dict) -> bytes:
    """Key/value data: pairs sorted by the UTF-8 bytes of the key, each padded to 4 bytes."""
    out = b""
    for key in sorted(pairs, key=lambda k: k.encode()):
        value = pairs[key]
        raw = key.encode() + b"\0" + (value if isinstance(value, bytes) else str(value).encode() + b"\0")
        out += struct.pack("<I", len(raw)) + raw + b"\0" * (-len(raw) % 4)
    return out


def encode(texture: Texture, writer: str = "sgbake") -> bytes:
    """The bytes of a KTX2 file holding ``texture`` (module docstring: what is written where)."""
    fmt = _check(texture)
    pairs = {"KTXorientation": "rd", "KTXwriter": writer, **texture.key_values}
    for key in pairs:
        if not key or "\0" in key:
            raise UsageError(f"KTX2 key {key!r} is empty or holds a NUL")
    dfd, kvd = _dfd(fmt), _key_values(pairs)
    count = len(texture.levels)
    dfd_offset = len(IDENTIFIER) + _HEADER.size + count * _LEVEL.size
    kvd_offset = dfd_offset + len(dfd)
    align = math.lcm(fmt.block_bytes, 4)
    body = bytearray(IDENTIFIER + bytes(_HEADER.size + count * _LEVEL.size) + dfd + kvd)
    index = [None] * count
    for m in reversed(range(count)):         # smallest level first in the file
        body += b"\0" * (-len(body) % align)
        data = np.ascontiguousarray(texture.levels[m]).tobytes()
        index[m] = (len(body), len(data), len(data))
        body += data
    header = _HEADER.pack(fmt.vk, fmt.type_size, texture.width, texture.height, 0,
                          texture.layers if texture.array else 0, texture.faces, count, 0,
                          dfd_offset, len(dfd), kvd_offset if kvd else 0, len(kvd), 0, 0)
    start = len(IDENTIFIER)
    body[start:start + _HEADER.size] = header
    for m, entry in enumerate(index):
        at = start + _HEADER.size + m * _LEVEL.size
        body[at:at + _LEVEL.size] = _LEVEL.pack(*entry)
    return bytes(body)


def write(path, texture: Texture, writer: str = "sgbake"):
    """Write ``texture`` as a KTX2 file (atomically: :mod:`sgbake.io.atomic`); returns the path."""
    from sgbake.io.atomic import write_bytes

    return write_bytes(path, encode(texture, writer))


def _parse_key_values(raw: bytes, path) -> dict:
    out, at = {}, 0
    while at + 4 <= len(raw):
        (length,) = struct.unpack_from("<I", raw, at)
        pair = raw[at + 4:at + 4 + length]
        if len(pair) != length or b"\0" not in pair:
            raise AssetError("KTX2 key/value data is truncated", path)
        key, value = pair.split(b"\0", 1)
        out[key.decode()] = value[:-1].decode() if value.endswith(b"\0") else value
        at += 4 + length + (-length % 4)
    return out


def decode(data: bytes, path="<bytes>") -> Texture:
    """Read the KTX2 bytes of a file :func:`encode` could have written (the formats of
    :data:`FORMATS`, 2D or cube, no supercompression); :class:`AssetError` otherwise."""
    if data[:len(IDENTIFIER)] != IDENTIFIER or len(data) < len(IDENTIFIER) + _HEADER.size:
        raise AssetError("not a KTX2 file (identifier missing)", path)
    (vk, type_size, width, height, depth, layers, faces, count, scheme,
     _dfd_off, _dfd_len, kvd_off, kvd_len, _sgd_off, _sgd_len) = _HEADER.unpack_from(data, len(IDENTIFIER))
    fmt = _BY_VK.get(vk)
    if fmt is None or scheme != 0 or depth != 0 or faces not in (1, 6) or count < 1:
        raise AssetError(f"unsupported KTX2 file (vkFormat {vk}, supercompression {scheme}, depth "
                         f"{depth}, faces {faces}, levels {count})", path)
    if type_size != fmt.type_size:
        raise AssetError(f"KTX2 typeSize {type_size} does not match {fmt.name}", path)
    levels = []
    for m in range(count):
        offset, length, _ = _LEVEL.unpack_from(data, len(IDENTIFIER) + _HEADER.size + m * _LEVEL.size)
        shape = (max(layers, 1), faces, max(1, height >> m), max(1, width >> m), len(fmt.channels))
        if length != math.prod(shape) * fmt.type_size or offset + length > len(data):
            raise AssetError(f"KTX2 level {m}: {length} bytes at {offset} do not hold {shape}", path)
        levels.append(np.frombuffer(data, fmt.dtype, math.prod(shape), offset).reshape(shape).copy())
    pairs = _parse_key_values(data[kvd_off:kvd_off + kvd_len], path)
    return Texture(fmt.name, levels, array=layers > 0, key_values=pairs)


def read(path) -> Texture:
    """Read a KTX2 file written by :func:`write`."""
    from pathlib import Path

    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        from sgbake.errors import InputError

        raise InputError(f"cannot read: {exc.strerror}", path) from None
    return decode(data, path)


__all__ = ["FORMATS", "Format", "Texture", "encode", "decode", "write", "read", "IDENTIFIER"]
