"""Content-addressed stage cache: every stage output lives under the hash of what made it.

A key is ``sha256`` over a canonical JSON document of the stage kind, its inputs (file bytes or
USD prim data, hashed), its parameters, ``sgbake.FORMAT_VERSION`` and the stage's own code version
(:data:`STAGE_VERSIONS`, bumped when a stage's algorithm changes its output). An entry is a folder
``<cache>/<key>/`` holding the stage's files and ``result.json``; it is written under a temporary
folder name and renamed into place when complete, so a bake killed mid-stage leaves at most a
``.tmp-*`` folder that the next bake ignores and clears.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import time
import uuid
from pathlib import Path

import numpy as np

from sgbake import FORMAT_VERSION, __version__
from sgbake.errors import InputError
from sgbake.io.atomic import write_text

#: Bumped when a stage's algorithm changes its output for the same inputs and parameters
#: (with sgbake's own version, which every key includes too). lighting 2: the sharpness-32 blur
#: term and the start guard of the lobe fit; visibility 2: probe rays start along their own
#: direction (both changed output without a bump when they came in); visibility 3: texel and
#: vertex samples take the mesh's own normals, not the position-merged mesh's (that change came in
#: without a bump), and probes lying on a surface move in front of it.
STAGE_VERSIONS = {"lighting": 2, "prefiltered": 1, "brdf": 1, "visibility": 3, "occluders": 1}

#: Bytes read at a time when hashing files.
_BLOCK = 1 << 20


def hash_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def hash_file(path) -> str:
    """sha256 of a file's bytes; :class:`InputError` naming the file when it cannot be read."""
    from sgbake.usd import assets

    if assets.is_package_path(path):  # a usdz member: its bytes through USD's asset resolver
        return hash_bytes(assets.read_bytes(path))
    h = hashlib.sha256()
    try:
        with open(path, "rb") as fh:
            for block in iter(lambda: fh.read(_BLOCK), b""):
                h.update(block)
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror}", path) from None
    return h.hexdigest()


def hash_arrays(*arrays) -> str:
    """sha256 over arrays' dtype, shape and bytes (C order), so equal data gives equal keys."""
    h = hashlib.sha256()
    for a in arrays:
        if a is None:
            h.update(b"none")
            continue
        a = np.ascontiguousarray(a)
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def hash_mesh(mesh) -> str:
    """Hash of a world-space mesh's geometry (positions, faces, normals, uvs), float64."""
    return hash_arrays(np.asarray(mesh.positions, np.float64), np.asarray(mesh.faces, np.int64),
                       np.asarray(mesh.normals, np.float64),
                       None if mesh.uvs is None else np.asarray(mesh.uvs, np.float64))


def _canonical(value):
    if isinstance(value, dict):
        return {str(k): _canonical(v) for k, v in sorted(value.items())}
    if isinstance(value, (list, tuple)):
        return [_canonical(v) for v in value]
    if isinstance(value, np.ndarray):
        return _canonical(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float):
        return float(repr(value)) if np.isfinite(value) else str(value)
    if isinstance(value, Path):
        return str(value)
    return value


#: The source a stage's output depends on, beyond its own package: the EXR writer shapes the bytes.
_CODE = {"lighting": ("lighting", "io/images.py", "sg.py", "sphere.py"),
         "prefiltered": ("lighting", "io/images.py", "sg.py", "sphere.py"),
         "brdf": ("brdf", "io/images.py", "sg.py"),
         "visibility": ("visibility", "io/images.py", "io/meshes.py", "sphere.py"),
         "occluders": ("occluders", "visibility/rays.py", "io/meshes.py")}


def code_version(kind: str) -> str:
    """sha256 of the Python source a stage runs (its package, the EXR writer, shared math).

    Used in keys only with ``SGBAKE_CACHE_CODE_HASH=1`` (see :func:`stage_key`). Not cached
    per process (a long-lived process would otherwise keep the hash of code edited since); it reads
    a few dozen small files, about a millisecond each time.
    """
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for part in _CODE.get(kind, ()):
        path = root / part
        files = sorted(path.rglob("*.py")) if path.is_dir() else [path]
        for f in files:
            if f.is_file():
                h.update(str(f.relative_to(root)).encode())
                h.update(f.read_bytes())
    return h.hexdigest()


def combine_keys(*keys) -> str:
    """One hash standing for several stage keys (the DomeLight's ``sgbake:inputHash`` covers its
    lobes and its chain)."""
    return hash_bytes("|".join(k or "" for k in keys).encode())


def atlas_key(members) -> str:
    """The cache key of a lightmap atlas shared by several texel stages
    (:func:`sgbake.scene.tasks.run_visibility_atlas`): its members' keys in region order."""
    return combine_keys("visibility-atlas", *members)


def stage_key(kind: str, inputs: dict, params: dict) -> str:
    """The cache key of a stage: sha256 of kind, input hashes, parameters and versions (the
    format version, sgbake's version and the stage's manual version).

    With ``SGBAKE_CACHE_CODE_HASH=1`` the key also covers :func:`code_version`, for developers
    who edit a stage's code between bakes (off by default: a tree being edited would make every
    key, and every test comparing keys across processes, move with each save).
    """
    doc = {"kind": kind, "inputs": inputs, "params": params, "format": FORMAT_VERSION,
           "version": __version__, "stage": STAGE_VERSIONS[kind]}
    if os.environ.get("SGBAKE_CACHE_CODE_HASH", "") not in ("", "0"):
        doc["code"] = code_version(kind)
    return hash_bytes(json.dumps(_canonical(doc), sort_keys=True, separators=(",", ":")).encode())


class Cache:
    """The stage cache folder (``DIR/.sgbake-cache`` unless ``--cache`` says otherwise)."""

    def __init__(self, root):
        self.root = Path(root)
        self._verified = {}  # shared atlases verified by this object: {key: whole}

    def entry(self, key: str) -> Path:
        return self.root / key

    def lookup(self, key: str):
        """The stored ``result.json`` of ``key`` (a dict), or None when absent or incomplete."""
        path = self.entry(key) / "result.json"
        try:
            result = json.loads(path.read_text())
        except (OSError, ValueError):
            return None
        # An entry whose files went missing (deleted by hand) or changed size is not a hit.
        sizes = result.get("sizes", {})
        for name in result.get("files", []):
            path = self.entry(key) / name
            if not path.is_file() or (name in sizes and path.stat().st_size != sizes[name]):
                return None
        # A stage whose SSDF is a region of a shared atlas holds no file: its atlas must be whole.
        if result.get("atlas") and self.lookup(result["atlas"]) is None:
            return None
        return result

    def verify(self, key: str) -> bool:
        """Whether the entry ``key`` is complete and every file still holds the bytes it was
        committed with (``result.json``'s ``digests``; an entry written before they were
        recorded is checked by its files' presence only). A published asset is a hard link to
        its cache file (:func:`publish_file`), so writing into the asset in place writes into
        the entry: the planner verifies every entry it would reuse, and a damaged one is
        discarded and baked again (one sha256 pass over the entry's files, ~2 ms per MB)."""
        result = self.lookup(key)
        if result is None:
            return False
        if result.get("atlas"):  # its files are the shared atlas's, checked once for all its members
            if result["atlas"] not in self._verified:
                self._verified[result["atlas"]] = self.verify(result["atlas"])
            if not self._verified[result["atlas"]]:
                return False
        digests = result.get("digests", {})
        return all(hash_file(self.entry(key) / name) == digests[name]
                   for name in result.get("files", []) if name in digests)

    @contextlib.contextmanager
    def writing(self, key: str):
        """Yield a fresh temporary folder; on success it becomes the entry ``key``.

        The caller writes its files and finally ``result.json`` (via :meth:`commit`). If another
        worker committed the same key first, this one's folder is discarded: both computed the
        same bytes from the same inputs.
        """
        self.root.mkdir(parents=True, exist_ok=True)
        tmp = self.root / f".tmp-{key[:16]}-{os.getpid()}-{uuid.uuid4().hex[:8]}"
        tmp.mkdir()
        try:
            yield tmp
            if not (tmp / "result.json").is_file():
                raise RuntimeError(f"stage {key[:16]} wrote no result.json")
            target = self.entry(key)
            try:
                os.rename(tmp, target)
            except OSError:
                if self.verify(key):
                    return  # another worker committed the same bytes first
                # An entry in the way that is incomplete or damaged: replace it.
                self.discard(key)
                os.rename(tmp, target)
        finally:
            if tmp.exists():
                shutil.rmtree(tmp, ignore_errors=True)

    def discard(self, key: str):
        """Remove the entry ``key`` (``--no-cache``: the stage runs again and writes it anew). The
        folder is renamed away first, so a reader sees the whole entry or none."""
        target = self.entry(key)
        if not target.exists():
            return
        doomed = self.root / f".tmp-discard-{key[:16]}-{os.getpid()}-{uuid.uuid4().hex[:8]}"
        try:
            os.rename(target, doomed)
        except OSError:
            return
        shutil.rmtree(doomed, ignore_errors=True)

    @staticmethod
    def commit(folder: Path, result: dict):
        """Write ``result.json`` into an entry folder being written (last, atomically), with the
        size and sha256 of each of its files (what :meth:`lookup` and :meth:`verify` check)."""
        files = result.get("files", [])
        if files:
            result = dict(result, sizes={n: (folder / n).stat().st_size for n in files},
                          digests={n: hash_file(folder / n) for n in files})
        write_text(folder / "result.json", json.dumps(_canonical(result), indent=1, sort_keys=True))

    def clear_stale_temporaries(self, older_than_s: float = 3600.0):
        """Remove ``.tmp-*`` folders left by killed bakes.

        A folder is stale when the process named in it is gone (this host), or when it is older
        than ``older_than_s`` (a worker on another host sharing the cache: assume no stage runs
        for an hour without finishing).
        """
        if not self.root.is_dir():
            return 0
        now, removed = time.time(), 0
        for path in self.root.glob(".tmp-*"):
            parts = path.name.split("-")
            try:
                pid = int(parts[2])
            except (IndexError, ValueError):
                pid = None
            with contextlib.suppress(OSError):
                if (pid is not None and not _alive(pid)) or now - path.stat().st_mtime >= older_than_s:
                    shutil.rmtree(path, ignore_errors=True)
                    removed += 1
        return removed


def publish_file(source: Path, target: Path) -> bool:
    """Make ``target`` hold the cache file ``source``'s bytes, as a hard link to it (no second
    copy on disk), through a temporary name and a rename, so a reader sees the old file or the
    new one. Nothing is done when ``target`` is already that file (the same inode). A target
    that is another file (an older copy, or a file replaced by hand) is replaced, never written
    into: writing into it would write into the inode it shares. Where the cache is on another
    file system (``--cache``), or the file system has no hard links, the file is copied.
    Returns True when ``target`` was (re)written."""
    from sgbake.io.atomic import atomic_path

    with contextlib.suppress(OSError):
        if os.path.samefile(source, target):
            return False
    with atomic_path(target) as tmp:
        tmp.unlink()
        try:
            os.link(source, tmp)
        except OSError:
            shutil.copyfile(source, tmp)
    return True


def _alive(pid: int) -> bool:
    """Whether a process with this id exists on this host."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
