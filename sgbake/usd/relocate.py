"""Relocatable output: what a baked folder needs from outside, copying it in (``--localize``), a
map copied beside a composed scene, and the usdz package (docs/relocation.md).

A baked folder names its own assets by paths relative to the layer (``./assets/...``). By default
it names the input scene where it lies (``../scene.usda``), so the scene and the folder move
together; :func:`localize` copies the scene and every file it needs (USD's own dependency walk,
``UsdUtils.LocalizeAsset``, which rewrites each asset path to the copy) into
``DIR/inputs/<scene>-<key16>/``, so the folder moves on its own. The key is a content hash of the
files copied, so a re-bake of unchanged inputs copies nothing and a changed input gets a new folder
published by one rename (a reader never sees a half-copied scene).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
from pathlib import Path

from sgbake.errors import InputError
from sgbake.usd.assets import check_layer_tree, dependencies, outside

#: The folder of a baked folder that holds localized inputs.
INPUTS = "inputs"


def external_inputs(layer_path, folder) -> list:
    """The files ``layer_path`` needs that lie outside ``folder``, relative to ``folder``."""
    folder = os.path.realpath(os.fspath(folder))
    return [os.path.relpath(os.path.realpath(f), folder) for f in outside(layer_path, folder)]


def _content_key(files, base: str) -> str:
    """sha256 over each file's path relative to ``base`` and its bytes' sha256."""
    from sgbake.scene.cache import hash_file

    h = hashlib.sha256()
    for f in sorted(files):
        h.update(os.path.relpath(os.path.realpath(f), base).encode())
        h.update(hash_file(f).encode())
    return h.hexdigest()


def localize(scene_path, out_dir) -> Path:
    """Copy ``scene_path`` and every file it needs into ``out_dir/inputs/<stem>-<key16>/``; returns
    the copy of the scene's root layer (the one to sublayer). Unchanged inputs reuse the folder."""
    from pxr import Sdf, UsdUtils

    scene_path = Path(os.path.abspath(os.fspath(scene_path)))
    files = dependencies(scene_path).files()
    key = _content_key(files, str(scene_path.parent))
    root = Path(out_dir) / INPUTS
    folder = root / f"{scene_path.stem}-{key[:16]}"
    target = folder / scene_path.name
    if target.is_file():
        return target
    root.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".localize-", dir=root))
    try:
        if not UsdUtils.LocalizeAsset(Sdf.AssetPath(str(scene_path)), str(tmp)):
            raise InputError("USD could not localize the scene's files", scene_path)
        if not (tmp / scene_path.name).is_file():
            raise InputError(f"localizing wrote no {scene_path.name}", scene_path)
        try:
            os.rename(tmp, folder)
        except OSError:  # another bake published the same content first
            if not target.is_file():
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return target


def collect_inputs(out_dir):
    """Remove ``inputs/`` folders that no baked layer in ``out_dir`` names (after a new layer is
    in place), and temporaries a killed localize left."""
    root = Path(out_dir) / INPUTS
    if not root.is_dir():
        return
    texts = [p.read_text(errors="replace") for p in Path(out_dir).glob("*.sgbake.usda")]
    for path in root.iterdir():
        if path.is_dir() and not any(f"/{INPUTS}/{path.name}/" in text for text in texts):
            shutil.rmtree(path, ignore_errors=True)


def localize_file(path, folder) -> Path:
    """``path`` itself when it lies inside ``folder``, else a copy in ``folder`` (named as the
    file, or ``name-<sha8>.ext`` when another file of that name is there), written atomically."""
    from sgbake.io.atomic import atomic_path
    from sgbake.scene.cache import hash_file

    path, folder = Path(path), Path(folder)
    real = os.path.realpath(path)
    if real.startswith(os.path.realpath(folder).rstrip(os.sep) + os.sep):
        return path
    target = folder / path.name
    if target.exists() and hash_file(target) != hash_file(path):
        target = folder / f"{path.stem}-{hash_file(path)[:8]}{path.suffix}"
    if not target.exists():
        with atomic_path(target) as tmp:
            shutil.copyfile(real, tmp)
    return target


def package(layer_path, usdz_path) -> list:
    """Write ``layer_path`` and every file it needs into the usdz package ``usdz_path``, atomically.

    Dependencies are USD's own (``UsdUtils.ComputeAllDependencies``) and the package is
    ``UsdUtils.CreateNewUsdzPackage``'s, which rewrites paths that leave the layer's folder (an input
    scene at ``../scene.usda`` becomes ``0/scene.usda`` inside). The layer tree is checked first
    (:func:`check_layer_tree`); an asset path that resolves to nothing is an error, so a package never
    silently lacks a file.

    Returns
    -------
    list of str
        The files packaged (layers first), as absolute paths on disk.
    """
    from pxr import Sdf, UsdUtils

    from sgbake.io.atomic import atomic_path

    layer_path = os.path.abspath(os.fspath(layer_path))
    check_layer_tree(layer_path)
    needed = dependencies(layer_path)
    if needed.unresolved:
        raise InputError(f"asset path {needed.unresolved[0]!r} resolves to no file "
                         f"({len(needed.unresolved)} unresolved)", layer_path)
    with atomic_path(usdz_path) as tmp:
        os.unlink(tmp)  # the packager refuses to replace a file
        if not UsdUtils.CreateNewUsdzPackage(Sdf.AssetPath(layer_path), str(tmp)):
            raise InputError("USD could not write the usdz package", usdz_path)
    return list(needed.files())
