"""Checks every reader makes before a native library sees a file.

A FIFO, a device or a directory handed to OpenImageIO, Assimp or USD hangs the reader or makes
it read without end (``/dev/zero``); a header that declares more data than the file could hold
makes a native reader allocate it. :func:`regular_file` refuses the first kind, and
:func:`check_declared_size` bounds the second by the file's own size.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from sgbake.errors import InputError

_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
          (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
          (stat.S_ISSOCK, "a socket"))


def regular_file(path) -> int:
    """The size in bytes of ``path``, which must be an existing regular file (symbolic links
    followed); :class:`InputError` naming the file otherwise, without opening it."""
    path = Path(path)
    try:
        info = os.stat(path)
    except FileNotFoundError:
        raise InputError("file not found", path) from None
    except OSError as err:
        raise InputError(f"cannot stat: {err.strerror or err}", path) from None
    if not stat.S_ISREG(info.st_mode):
        kind = next((name for test, name in _KINDS if test(info.st_mode)), "not a regular file")
        raise InputError(f"is {kind}, not a regular file", path)
    return int(info.st_size)


def check_declared_size(path, declared_bytes: int, file_bytes: int, *, ratio: float, floor: int,
                        what: str):
    """:class:`InputError` when a header asks for ``declared_bytes`` of decoded data and that is
    more than ``max(floor, ratio * file_bytes)``: no compression a format uses reaches ``ratio``
    on data worth reading, so a larger claim is a damaged or hostile header."""
    limit = max(int(floor), int(ratio * file_bytes))
    if declared_bytes > limit:
        raise InputError(f"{what} declares {declared_bytes} bytes of data from a {file_bytes}-byte file "
                         f"(more than {ratio:g}x its size): damaged or hostile header", path)
