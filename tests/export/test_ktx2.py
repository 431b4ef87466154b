"""The KTX2 writer against the KTX 2.0 specification: its own reader round-trips every texture
(hypothesis), the independent reader ktx-parse reads the same containers, and the fields the
specification fixes are checked byte by byte."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sgbake.errors import AssetError, UsageError
from sgbake.export import ktx2

from .conftest import spec_levels

VK = {"VK_FORMAT_R8_UNORM": 9, "VK_FORMAT_R16_UNORM": 70, "VK_FORMAT_R16G16B16A16_SFLOAT": 97,
      "VK_FORMAT_R32G32B32A32_SFLOAT": 109}


def _texture(fmt, size, levels, layers=1, faces=1, seed=0):
    rng = np.random.default_rng(seed)
    f = ktx2.FORMATS[fmt]
    out = []
    for m in range(levels):
        shape = (layers, faces, max(1, size[1] >> m), max(1, size[0] >> m), len(f.channels))
        if f.float_:
            out.append((rng.normal(0, 100, shape)).astype(f.dtype))
        else:
            out.append(rng.integers(0, 1 << (8 * f.type_size), shape).astype(f.dtype))
    return ktx2.Texture(fmt, out, array=layers > 1, key_values={"sgbake:test": "[1, 2]"})


@settings(max_examples=40, deadline=None)
@given(fmt=st.sampled_from(sorted(ktx2.FORMATS)), w=st.integers(1, 40), h=st.integers(1, 40),
       layers=st.integers(1, 3), cube=st.booleans(), seed=st.integers(0, 1000))
def test_round_trip_through_own_reader(fmt, w, h, layers, cube, seed):
    if cube:
        h = w
    levels = 1 + int(math.log2(max(w, h))) if seed % 2 else 1
    tex = _texture(fmt, (w, h), levels, layers, 6 if cube else 1, seed)
    data = ktx2.encode(tex)
    back = ktx2.decode(data)
    assert back.format == fmt and back.array == (layers > 1) and len(back.levels) == levels
    for a, b in zip(tex.levels, back.levels):
        assert a.tobytes() == b.tobytes()   # bit-exact, NaN payloads included
    assert back.key_values == {"KTXorientation": "rd", "KTXwriter": "sgbake", "sgbake:test": "[1, 2]"}
    _check_layout(data, tex)


def _check_layout(data, tex):
    """What the specification fixes, read with struct from the bytes (sections 3.1-3.11)."""
    assert data[:12] == b"\xabKTX 20\xbb\r\n\x1a\n"
    (vk, type_size, w, h, depth, layers, faces, count, scheme, dfd_off, dfd_len, kvd_off, kvd_len,
     sgd_off, sgd_len) = struct.unpack_from("<9I4I2Q", data, 12)
    fmt = ktx2.FORMATS[tex.format]
    assert (vk, type_size, w, h, depth, faces, count, scheme) == (
        VK[tex.format], fmt.type_size, tex.width, tex.height, 0, tex.faces, len(tex.levels), 0)
    assert layers == (tex.layers if tex.array else 0)
    assert (sgd_off, sgd_len) == (0, 0)
    assert dfd_off == 12 + 68 + 24 * count and struct.unpack_from("<I", data, dfd_off)[0] == dfd_len
    assert kvd_off == dfd_off + dfd_len and kvd_len % 4 == 0
    align = math.lcm(fmt.block_bytes, 4)
    offsets = [struct.unpack_from("<3Q", data, 80 + 24 * m) for m in range(count)]
    assert offsets[-1][0] >= kvd_off + kvd_len       # levels after the key/value data
    for m, (offset, length, raw) in enumerate(offsets):
        assert offset % align == 0 and length == raw == tex.levels[m].nbytes
        if m + 1 < count:
            assert offsets[m + 1][0] < offset         # the smaller level is stored first
    assert offsets[0][0] + offsets[0][1] == len(data)


CASES = [  # (format, (w, h), levels, layers, faces)
    ("VK_FORMAT_R16G16B16A16_SFLOAT", (16, 16), 5, 1, 6),   # the prefiltered chain
    ("VK_FORMAT_R32G32B32A32_SFLOAT", (12, 5), 1, 3, 1),    # BRDF tables as an array
    ("VK_FORMAT_R8_UNORM", (37, 19), 1, 1, 1),              # an SSDF atlas, odd size
    ("VK_FORMAT_R16_UNORM", (9, 30), 1, 1, 1),
]


@pytest.mark.parametrize("fmt,size,levels,layers,faces", CASES)
def test_ktx_parse_reads_what_is_written(ktx_parse, tmp_path, fmt, size, levels, layers, faces):
    tex = _texture(fmt, size, levels, layers, faces, seed=7)
    path = ktx2.write(tmp_path / "t.ktx2", tex)
    info, raw = ktx_parse.read(path, tmp_path / "levels")
    assert info["problems"] == []
    f = ktx2.FORMATS[fmt]
    assert info["vkFormat"] == VK[fmt] and info["typeSize"] == f.type_size
    assert (info["pixelWidth"], info["pixelHeight"], info["faceCount"]) == (size[0], size[1], faces)
    assert info["layerCount"] == (layers if layers > 1 else 0) and info["supercompressionScheme"] == 0
    dfd = info["dfd"]
    assert (dfd["colorModel"], dfd["transferFunction"], dfd["bytesPlane0"]) == (1, 1, f.block_bytes)
    assert [s["channelType"] & 15 for s in dfd["samples"]] == [{"R": 0, "G": 1, "B": 2, "A": 15}[c] for c in f.channels]
    assert [s["bitOffset"] for s in dfd["samples"]] == [8 * f.type_size * k for k in range(len(f.channels))]
    assert all(bool(s["channelType"] & 0x80) == f.float_ for s in dfd["samples"])
    assert info["keyValue"]["KTXorientation"] == "rd" and info["keyValue"]["sgbake:test"] == "[1, 2]"
    for want, got in zip(tex.levels, spec_levels(info, raw, f.dtype, len(f.channels))):
        assert want.tobytes() == got.tobytes()


def test_bad_textures_are_refused(tmp_path):
    good = _texture("VK_FORMAT_R8_UNORM", (4, 4), 1)
    with pytest.raises(UsageError, match="not one of"):
        ktx2.encode(ktx2.Texture("VK_FORMAT_BC7_UNORM_BLOCK", good.levels))
    with pytest.raises(UsageError, match="level 0 is float64"):
        ktx2.encode(ktx2.Texture("VK_FORMAT_R8_UNORM", [good.levels[0].astype(np.float64)]))
    with pytest.raises(UsageError, match="square faces"):
        ktx2.encode(ktx2.Texture("VK_FORMAT_R8_UNORM", [np.zeros((1, 6, 4, 8, 1), np.uint8)]))
    with pytest.raises(UsageError, match="level 1 has shape"):
        ktx2.encode(ktx2.Texture("VK_FORMAT_R8_UNORM", [np.zeros((1, 1, 4, 4, 1), np.uint8)] * 2))
    with pytest.raises(UsageError, match="array=True"):
        ktx2.encode(ktx2.Texture("VK_FORMAT_R8_UNORM", [np.zeros((2, 1, 4, 4, 1), np.uint8)]))
    data = ktx2.encode(good)
    with pytest.raises(AssetError, match="identifier"):
        ktx2.decode(b"not a ktx2 file at all" + data)
    with pytest.raises(AssetError, match="level 0"):
        ktx2.decode(data[:-3])
    assert not list(tmp_path.iterdir())  # nothing written on the way
