"""The one resolver of asset paths a layer names: containment, composition checks and opening
through USD's asset resolver (Ar).

Every file a scene or a baked layer names (sgbake asset properties, DomeLight and material
textures, sublayers, references, payloads) is resolved here, anchored to the layer that authored
it, checked to lie inside the allowed roots, and opened through ``Ar.GetResolver().OpenAsset``, so
a usdz package (``scene.usdz[assets/x.exr]``) or a studio's own resolver works wherever a plain
file does. ::

    from sgbake.usd import assets

    with assets.allowed(["/library/hdri"]):      # what --allow-path adds
        assets.check_layer_tree("scene.usda")   # before Usd.Stage.Open composes anything
    with assets.local_file(resolved) as path:   # a real file OpenImageIO can open
        pixels, attrs = read_image(path)
    samples = assets.load_npz(resolved)         # NPZ straight from the asset's bytes

Containment (docs/relocation.md): by default an asset must resolve inside the folder of the root
layer; when the root layer is a baked layer (its ``customLayerData`` holds ``sgbake``) the folders
of its own sublayers (the input scene it was baked from) count too. Paths are compared after
``os.path.realpath`` (symbolic links followed), so a link out of the folder is outside. A
package-relative path counts as inside when its package file does. Asset paths with a URL
scheme (``http://``, ``ftp:`` ...) are refused: sgbake resolves files only. A sublayer cycle
(also a layer that sublayers itself) is an error, as are the cycles USD's composition reports
(``Pcp.ErrorSublayerCycle``, ``Pcp.ErrorArcCycle``), which USD itself only warns about and drops.

Opening: OpenImageIO's Python binding (3.x) has no IOProxy, so an asset that is not a regular file
on disk (a package member, a custom resolver's asset) is copied to a temporary file whose size is
checked against ``ArAsset.GetSize()`` and which is removed when the block ends. An asset that
resolves to a regular file is read in place (the bytes ``ArFilesystemAsset`` would give); FIFOs
and devices are refused before anything reads them.
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import io
import os
import re
import tempfile
from pathlib import Path

from sgbake.errors import InputError, SgbakeError

#: The largest asset copied out of a package or a custom resolver (8 GiB: more than the largest
#: image :mod:`sgbake.io.images` reads, 2^29 float32 RGBA texels).
MAX_ASSET_BYTES = 1 << 33
#: Bytes copied per read of an ``ArAsset``.
CHUNK_BYTES = 1 << 24

#: ``scheme:`` at the start of an asset path (RFC 3986, section 3.1).
_URL = re.compile(r"^[A-Za-z][A-Za-z0-9+.\-]*:")

_EXTRA_ROOTS: contextvars.ContextVar[tuple] = contextvars.ContextVar("sgbake_allowed_roots", default=())


@contextlib.contextmanager
def allowed(dirs):
    """Allow assets under ``dirs`` (folders; what ``--allow-path`` names) while the block runs,
    besides the default roots of each layer opened."""
    extra = tuple(os.path.realpath(os.fspath(d)) for d in dirs or ())
    token = _EXTRA_ROOTS.set(_EXTRA_ROOTS.get() + extra)
    try:
        yield extra
    finally:
        _EXTRA_ROOTS.reset(token)


def allowed_roots() -> tuple:
    """The folders :func:`allowed` adds now (real paths)."""
    return _EXTRA_ROOTS.get()


def is_url(asset_path: str) -> bool:
    """Whether an authored asset path carries a URL scheme (``http://host/x.usda``)."""
    return bool(_URL.match(str(asset_path)))


def _inside(real: str, roots) -> bool:
    return any(real == r or real.startswith(r.rstrip(os.sep) + os.sep) for r in roots)


def is_package_path(path) -> bool:
    """Whether ``path`` names a member of a package (``scene.usdz[assets/x.exr]``)."""
    from pxr import Ar

    return bool(Ar.IsPackageRelativePath(os.fspath(path)))


def _outer(resolved: str) -> str:
    """The outermost package file of a package-relative path (the path itself otherwise)."""
    from pxr import Ar

    resolved = str(resolved)
    if Ar.IsPackageRelativePath(resolved):
        return Ar.SplitPackageRelativePathOuter(resolved)[0]
    return resolved


@dataclasses.dataclass(frozen=True)
class Containment:
    """The folders assets must resolve inside (real paths)."""

    roots: tuple

    def contains(self, path: str) -> bool:
        """Whether ``path`` (absolute, possibly package-relative) lies inside a root."""
        return _inside(os.path.realpath(_outer(path)), self.roots)

    def check(self, path: str, authored: str, layer: str):
        """:class:`InputError` naming the authored path unless ``path`` is inside."""
        if not self.contains(path):
            listed = ", ".join(self.roots)
            raise InputError(f"asset path {authored!r} resolves to {_outer(path)}, outside the allowed "
                             f"folders ({listed}); allow it with --allow-path DIR", layer)


def anchor(asset_path: str, layer) -> str:
    """``asset_path`` anchored to the layer that authored it (``layer.ComputeAbsolutePath``)."""
    return str(layer.ComputeAbsolutePath(str(asset_path)))


def resolve(asset_path: str, layer) -> str:
    """The resolved path of an asset path authored in ``layer`` (``""`` when it resolves to nothing)."""
    from pxr import Ar

    return str(Ar.GetResolver().Resolve(anchor(asset_path, layer)))


#: Who names the root layer, in messages (its open errors read as stage errors).
_ROOT = "the command line"


def _open_layer(identifier: str, named_by: str):
    from pxr import Sdf, Tf

    what = "USD stage" if named_by == _ROOT else "layer"
    try:
        layer = Sdf.Layer.FindOrOpen(identifier)
    except Tf.ErrorException as exc:
        message = " ".join(str(exc).split())
        raise InputError(f"cannot open {what}: {message[-200:]}", identifier) from None
    if layer is None:
        raise InputError(f"cannot open {what} (named by {named_by})", identifier)
    return layer


def _check_file(resolved: str, authored: str, layer_id: str):
    """A resolved asset on the file system must be a regular file (no FIFO, device, folder)."""
    from sgbake.io.files import regular_file

    if not resolved or _outer(resolved) != resolved or not os.path.lexists(resolved):
        return
    try:
        regular_file(resolved)
    except InputError as err:
        raise InputError(f"asset path {authored!r} {err.message}", layer_id) from None


def default_roots(root_path) -> tuple:
    """The default allowed folders of a root layer: its folder, and for a baked layer the folders
    of its sublayers (the scene it was baked from)."""
    root_path = os.path.realpath(_outer(os.fspath(root_path)))
    roots = [os.path.dirname(root_path)]
    layer = _open_layer(root_path, _ROOT)
    if "sgbake" in dict(layer.customLayerData):
        for sub in layer.subLayerPaths:
            if not is_url(sub):
                roots.append(os.path.dirname(os.path.realpath(_outer(anchor(sub, layer)))))
    return tuple(dict.fromkeys(roots))


def check_layer_tree(root_path, roots=None) -> Containment:
    """Walk the layers ``root_path`` composes, before USD composes them: every asset path any layer
    authors (sublayers, references, payloads, asset-valued attributes) must not be a URL, must be
    a regular file when it exists, and must resolve inside the allowed roots; sublayers must not
    form a cycle. Layers are opened only after their path passed.

    Parameters
    ----------
    root_path : str or Path
        The root layer (a package such as ``scene.usdz`` too).
    roots : sequence of str, optional
        The allowed folders; default :func:`default_roots` plus :func:`allowed_roots`.

    Returns
    -------
    Containment
        The roots used (for the readers of the stage).

    Raises
    ------
    InputError
        Naming the layer that authors the offending path.
    """
    if roots is None:
        roots = default_roots(root_path) + allowed_roots()
    policy = Containment(tuple(os.path.realpath(r) for r in roots))
    root = _open_layer(os.path.abspath(os.fspath(root_path)), _ROOT)
    _walk(root, policy, (root.identifier,), set())
    return policy


def _walk(layer, policy: Containment, chain: tuple, seen: set):
    """Depth-first walk over the layers ``layer`` names (``chain``: the sublayer ancestors)."""
    from pxr import UsdUtils

    seen.add(layer.identifier)
    sublayers, references, payloads = UsdUtils.ExtractExternalReferences(layer.identifier)
    composition = set(layer.GetCompositionAssetDependencies())
    for authored in list(sublayers) + list(references) + list(payloads):
        if is_url(authored):
            raise InputError(f"asset path {authored!r} is a URL; sgbake reads local files only", layer.identifier)
        resolved = resolve(authored, layer)
        policy.check(resolved or anchor(authored, layer), authored, layer.identifier)
        _check_file(resolved, authored, layer.identifier)
        if authored not in composition or not resolved:
            continue
        child = _open_layer(resolved, layer.identifier)
        if authored in sublayers and child.identifier in chain:
            names = " -> ".join(list(chain[chain.index(child.identifier):]) + [child.identifier])
            raise InputError(f"sublayer cycle: {names}", layer.identifier)
        if child.identifier not in seen:
            _walk(child, policy, chain + (child.identifier,) if authored in sublayers else (child.identifier,), seen)


#: Composition errors that are errors here (USD warns and drops the arc).
_FATAL = ("ErrorSublayerCycle", "ErrorArcCycle", "ErrorInvalidSublayerPath", "ErrorInvalidAssetPath")


def check_composition(stage, path):
    """:class:`InputError` for the first cycle or unloadable sublayer/reference USD's composition
    reported on ``stage`` (``Usd.Stage.GetCompositionErrors``)."""
    for error in stage.GetCompositionErrors():
        if type(error).__name__ in _FATAL:
            message = " ".join(str(error).split())
            raise InputError(f"composition error: {message[:300]}", path)


def exists(resolved) -> bool:
    """Whether an asset can be opened through Ar (a package member too)."""
    from pxr import Ar

    if not resolved:
        return False
    return Ar.GetResolver().OpenAsset(Ar.ResolvedPath(str(resolved))) is not None


def _asset(resolved: str):
    from pxr import Ar

    if not resolved:
        raise InputError("asset does not resolve", resolved or "(empty)")
    asset = Ar.GetResolver().OpenAsset(Ar.ResolvedPath(str(resolved)))
    if asset is None:
        raise InputError("file not found (cannot open the asset through USD's resolver)", resolved)
    size = int(asset.GetSize())
    if size > MAX_ASSET_BYTES:
        raise InputError(f"asset is {size} bytes; sgbake reads at most {MAX_ASSET_BYTES}", resolved)
    return asset, size


def _on_disk(resolved: str) -> bool:
    """A resolved path that names a file on disk itself (not a package member)."""
    return _outer(resolved) == resolved and os.path.lexists(resolved)


def read_bytes(resolved) -> bytes:
    """The whole asset's bytes through Ar (a FIFO or device refused first)."""
    resolved = os.fspath(resolved)
    if _on_disk(resolved):
        from sgbake.io.files import regular_file

        regular_file(resolved)
    asset, size = _asset(resolved)
    data = bytes(asset.GetBuffer()) if size else b""
    if len(data) != size:
        raise InputError(f"read {len(data)} of {size} bytes (truncated asset?)", resolved)
    return data


def _suffix(resolved: str) -> str:
    from pxr import Ar

    inner = Ar.SplitPackageRelativePathInner(resolved)[1] if Ar.IsPackageRelativePath(resolved) else resolved
    return Path(inner).suffix


@contextlib.contextmanager
def local_file(resolved):
    """A local file with the asset's bytes while the block runs: the file itself when it is one
    on disk (refused when not regular), else a temporary copy of ``ArAsset``'s bytes, checked
    against its size and removed afterwards. Yields a :class:`pathlib.Path`."""
    resolved = os.fspath(resolved)
    if _on_disk(resolved):
        from sgbake.io.files import regular_file

        regular_file(resolved)
        yield Path(resolved)
        return
    asset, size = _asset(resolved)
    fd, tmp = tempfile.mkstemp(prefix="sgbake-asset-", suffix=_suffix(resolved))
    renamed = None
    try:
        with os.fdopen(fd, "wb") as out:
            for offset in range(0, size, CHUNK_BYTES):
                out.write(asset.Read(min(CHUNK_BYTES, size - offset), offset))
        if os.path.getsize(tmp) != size:
            raise InputError(f"copied {os.path.getsize(tmp)} of {size} bytes (truncated asset?)", resolved)
        yield Path(tmp)
    except SgbakeError as err:
        if err.path != tmp:
            raise
        # A reader's error names the asset, not the temporary copy; raised outside the handler
        # so it carries no __context__ (errors are pickled across processes, sgbake.scene.tasks).
        renamed = type(err)(err.message, resolved)
    finally:
        os.unlink(tmp)
    if renamed is not None:
        raise renamed


def read_image(resolved, **kwargs):
    """:func:`sgbake.io.images.read_image` of an asset opened through Ar (its header checks apply
    to the bytes as to any file)."""
    from sgbake.io import images

    with local_file(resolved) as path:
        return images.read_image(path, **kwargs)


def check_image(resolved):
    """:func:`sgbake.io.images.check_image` (the header checks, no pixels) of an asset opened
    through Ar."""
    from sgbake.io import images

    with local_file(resolved) as path:
        return images.check_image(path)


def sibling(resolved, name: str) -> str:
    """The asset ``name`` in the folder of ``resolved`` (inside the same package for a package
    member: ``a.usdz[d/x.exr]`` -> ``a.usdz[d/name]``)."""
    from pxr import Ar

    resolved = os.fspath(resolved)
    if Ar.IsPackageRelativePath(resolved):
        package, inner = Ar.SplitPackageRelativePathInner(resolved)
        return Ar.JoinPackageRelativePath(package, sibling(inner, name))
    parent = os.path.dirname(resolved)
    return os.path.join(parent, name) if parent else name


def load_npz(resolved) -> dict:
    """An NPZ asset's arrays (``np.load`` of its bytes, ``allow_pickle=False``), read whole."""
    import zipfile

    import numpy as np

    data = read_bytes(resolved)
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            return {name: npz[name] for name in npz.files}
    except (ValueError, OSError, EOFError, KeyError, zipfile.BadZipFile) as err:
        raise InputError(f"cannot read NPZ: {str(err)[:200]}", resolved) from None


@dataclasses.dataclass(frozen=True)
class Dependencies:
    """What a layer needs (``UsdUtils.ComputeAllDependencies``): layer identifiers, other asset
    paths (resolved), and asset paths that resolved to nothing."""

    layers: tuple
    assets: tuple
    unresolved: tuple

    def files(self) -> tuple:
        """Every file needed, layers first, without repeats."""
        return tuple(dict.fromkeys(list(self.layers) + list(self.assets)))


def dependencies(layer_path) -> Dependencies:
    """Every layer and asset ``layer_path`` needs, as USD computes them."""
    from pxr import UsdUtils

    layers, assets, unresolved = UsdUtils.ComputeAllDependencies(os.fspath(layer_path))
    real = [layer.realPath or layer.identifier for layer in layers]
    return Dependencies(tuple(dict.fromkeys(real)), tuple(dict.fromkeys(map(str, assets))),
                        tuple(dict.fromkeys(map(str, unresolved))))


def outside(layer_path, folder) -> list:
    """The files ``layer_path`` needs that lie outside ``folder`` (what moving the folder alone
    would lose), as absolute paths."""
    folder = os.path.realpath(os.fspath(folder))
    return [f for f in dependencies(layer_path).files() if not _inside(os.path.realpath(_outer(f)), (folder,))]

