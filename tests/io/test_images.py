"""Image reading refuses what would hang, exhaust memory or crash a native reader, with a
one-line InputError naming the file (issue #23, "crash-proof readers")."""

from __future__ import annotations

import os
import struct

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from sgbake.errors import InputError
from sgbake.io.images import read_attributes, read_image, write_exr

EXR_MAGIC = bytes([0x76, 0x2F, 0x31, 0x01])


@pytest.fixture(params=["read_image", "read_attributes"])
def reader(request):
    return read_image if request.param == "read_image" else read_attributes


def _refused(reader, path, words):
    with pytest.raises(InputError) as err:
        reader(path)
    message = str(err.value)
    assert str(path) in message and "\n" not in message
    for w in words:
        assert w in message
    return message


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs on this system")
def test_a_fifo_is_refused_without_being_opened(tmp_path, reader):
    fifo = tmp_path / "sky.hdr"
    os.mkfifo(fifo)
    _refused(reader, fifo, ["FIFO"])  # opening it would block until a writer came


def test_a_directory_and_a_device_are_refused(tmp_path, reader):
    folder = tmp_path / "sky.exr"
    folder.mkdir()
    _refused(reader, folder, ["directory"])
    if os.path.exists("/dev/zero"):
        _refused(reader, "/dev/zero", ["character device"])


def test_missing_and_empty_files(tmp_path, reader):
    _refused(reader, tmp_path / "none.exr", ["not found"])
    empty = tmp_path / "empty.hdr"
    empty.write_bytes(b"")
    _refused(reader, empty, ["empty"])


def test_a_header_claiming_more_than_the_file_holds_is_refused(tmp_path, reader):
    ppm = tmp_path / "huge.ppm"  # 8000 x 8000 RGB declared, 3 bytes of data
    ppm.write_bytes(b"P6\n8000 8000\n255\nabc")
    _refused(reader, ppm, ["declares", "hostile"])
    hdr = tmp_path / "huge.hdr"
    hdr.write_bytes(b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y 20000 +X 40000\nabc")
    _refused(reader, hdr, [])


def test_a_real_image_still_reads_and_a_constant_one_is_believed(tmp_path):
    """A varied map reads exactly; a constant 1024 x 512 map, which zip compresses well, is still
    read (its header is within the decode bound)."""
    rng = np.random.default_rng(3)
    pixels = rng.uniform(0.0, 50.0, (64, 128, 3)).astype(np.float32)
    path = write_exr(tmp_path / "sky.exr", pixels, {"kind": "test"})
    back, attrs = read_image(path)
    np.testing.assert_array_equal(back, pixels)
    assert read_attributes(path)["width"] == 128 and attrs["kind"] == "test"
    flat = write_exr(tmp_path / "flat.exr", np.full((512, 1024, 3), 2.0, np.float32))
    size = os.path.getsize(flat)
    assert 512 * 1024 * 3 * 4 / size > 10  # it compresses, yet is read
    assert float(read_image(flat)[0].mean()) == 2.0


@settings(max_examples=60, deadline=None)
@given(st.binary(min_size=0, max_size=4096), st.integers(1, 2))
def test_exr_magic_followed_by_random_bytes_is_a_clean_error(tmp_path_factory, tail, version):
    path = tmp_path_factory.mktemp("fuzz") / "sky.exr"
    path.write_bytes(EXR_MAGIC + struct.pack("<I", version) + b"channels\0chlist\0" + tail)
    try:
        pixels, _ = read_image(path)
    except InputError as err:
        assert str(path) in str(err) and "\n" not in str(err)
    else:  # random bytes that happen to decode must still be a finite-size float image
        assert pixels.dtype == np.float32 and pixels.ndim == 3
