"""One bake per output folder at a time: an advisory ``flock`` on ``DIR/.sgbake.lock``.

The kernel releases an ``flock`` when its process dies, even by SIGKILL, so a killed bake never
leaves a stale lock behind; the file itself stays (deleting it would race with a bake that has
just opened it) and records the holder's PID, host and start time for the error message. ``flock``
is local to one machine on some network file systems: bakes into one NFS folder from two hosts are
not protected.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import socket
import time
from pathlib import Path

from sgbake.errors import InputError

LOCK_NAME = ".sgbake.lock"


@contextlib.contextmanager
def bake_lock(folder):
    """Hold the lock of ``folder`` for the block; :class:`InputError` if another bake holds it."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_NAME
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 512, 0).decode(errors="replace").strip() or "another process"
            raise InputError(f"another sgbake bake is writing this folder ({holder}); wait for it to "
                             f"finish", folder) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()} on {socket.gethostname()} since "
                      f"{time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime())}\n".encode(), 0)
        try:
            yield path
        finally:
            os.ftruncate(fd, 0)
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)
