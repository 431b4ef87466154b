"""A bake as GPU-ready arrays, read from its manifest and KTX2 files alone.

:func:`load` reads ``<scene>.sgbake.json`` (docs/engine-output.md) and the KTX2 files it names,
and returns what a host uploads to ``runtime_glsl`` (docs/runtime.md): the std140 bytes of the
``SgbakeLighting`` and ``SgbakeBrdfInfo`` blocks, the chain's cube mips, the BRDF table array, each
mesh's SSDF atlas with its layout constants, and the binding table (name, binding and set of every
resource, ``runtime_glsl/sgbake/bindings.glsl``). It reads nothing of sgbake's own layouts (no
EXR header, no NPZ sidecar, no USD property), so an engine's loader can do the same from the
documents. A light with more lobes than the shader is built for (``max_lobes``, the
``SGBAKE_LIGHTING_MAX_LOBES`` of the build) is a :class:`~sgbake.errors.UsageError`, never a
silent truncation; so are more levels or tables than the blocks hold.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from sgbake.errors import InputError, UsageError


@dataclasses.dataclass
class MeshVisibility:
    """One mesh's SSDF as the example shader binds it.

    Attributes
    ----------
    domain : str
        ``vertex``, ``texel`` or ``volume``.
    atlas : ndarray of shape (H, W), uint8 or uint16
        The KTX2 texel values (codes); a UNORM sampler returns ``atlas / (2^B - 1)``.
    tiles : ndarray of shape (4,), int32
        ``sgSsdfTiles``: (tileSize, gutter, storedResolution, tilesPerRow).
    dequantize : ndarray of shape (2,), float32
        ``sgSsdfDequantize`` for the UNORM value the sampler returns.
    entry : dict
        The manifest's visibility entry (lightmap size, volume grid, space, ...).
    """

    domain: str
    atlas: np.ndarray
    tiles: np.ndarray
    dequantize: np.ndarray
    entry: dict


@dataclasses.dataclass
class RuntimeScene:
    """What :func:`load` returns.

    Attributes
    ----------
    manifest : dict
    lighting_block : bytes
        ``SgbakeLighting``, std140, for ``max_lobes`` / ``max_levels``.
    prefiltered : list of ndarray of shape (6, S_m, S_m, 4) or None
        Mip m of the cube map (float16 or float32), faces ``+X -X +Y -Y +Z -Z``, row 0 first.
    brdf_tables : list of ndarray of shape (layers, H, W, 4), float32
        One per ``manifest["brdf"]["textures"]``.
    brdf_info : bytes
        ``SgbakeBrdfInfo``: one row per table of ``manifest["brdf"]["tables"]``, padded to ``layers``.
    visibility : dict of str to MeshVisibility
        By mesh prim path (meshes of domain ``none`` have none).
    bindings : dict
        Resource -> ``{"name", "binding", "set"}``.
    scene_volumes : dict of str to MeshVisibility
        A moving prim's static-scene probe volume (``sgSceneAtlas``), by mesh prim path.
    """

    manifest: dict
    lighting_block: bytes
    prefiltered: list | None
    brdf_tables: list
    brdf_info: bytes
    visibility: dict
    bindings: dict
    scene_volumes: dict = dataclasses.field(default_factory=dict)


def find_manifest(baked) -> Path:
    """The manifest of a bake folder, a baked layer or the manifest itself, on disk."""
    path = Path(baked)
    if path.is_dir():
        found = sorted(path.glob("*.sgbake.json"))
        if len(found) != 1:
            raise InputError(f"expected one *.sgbake.json in the folder, found {len(found)}", path)
        return found[0]
    if path.name.endswith(".sgbake.usda"):
        path = path.with_name(path.name.removesuffix(".usda") + ".json")
    if not path.is_file():
        raise InputError("no sgbake manifest here (bake the scene with sgbake bake)", path)
    return path


def manifest_asset(baked) -> str | None:
    """The resolved path (through USD's asset resolver) of the manifest of ``baked``: a bake
    folder, a manifest, a baked layer (``DIR/<scene>.sgbake.usda`` -> ``DIR/<scene>.sgbake.json``,
    also inside a package: ``a.usdz[scene.sgbake.json]``) or a usdz whose root layer is a baked
    layer (``sgbake package`` output). None when a layer has no manifest beside it."""
    import os

    from pxr import Ar

    from sgbake.usd import assets

    text = os.fspath(baked)
    if not Ar.IsPackageRelativePath(text) and Path(text).is_dir():
        return str(find_manifest(text).resolve())
    inner = Ar.SplitPackageRelativePathInner(text)[1] if Ar.IsPackageRelativePath(text) else text
    if inner.endswith(".sgbake.json"):
        return text
    if text.endswith(".usdz") and not Ar.IsPackageRelativePath(text):
        from pxr import Sdf

        package = Sdf.ZipFile.Open(text)
        names = list(package.GetFileNames()) if package else []
        if not names:
            raise InputError("not a usdz package (no files in it)", text)
        text = Ar.JoinPackageRelativePath(os.path.abspath(text), names[0])   # the root layer is the first file
    inner = Ar.SplitPackageRelativePathInner(text)[1] if Ar.IsPackageRelativePath(text) else text
    name = os.path.basename(inner)
    if not name.endswith(".sgbake.usda"):
        return None
    found = assets.sibling(text if Ar.IsPackageRelativePath(text) else os.path.abspath(text),
                           name.removesuffix(".usda") + ".json")
    return found if assets.exists(found) else None


def _member(manifest: str, entry: dict) -> str:
    """The resolved path of a file the manifest names, relative to the manifest's folder (inside
    its package for a package member); a name that climbs out of the folder or is absolute is an
    :class:`~sgbake.errors.InputError` (the manifest holds only relative paths)."""
    import posixpath

    from sgbake.usd import assets

    name = str(entry["file"])
    if posixpath.isabs(name) or ".." in name.split("/") or "\\" in name:
        raise InputError(f"the manifest names {name!r}: a path outside its folder", manifest)
    return assets.sibling(manifest, name)


def _read_manifest(path: str) -> dict:
    from sgbake.usd import assets

    try:
        manifest = json.loads(assets.read_bytes(path))
    except ValueError as exc:
        raise InputError(f"cannot read the manifest: {exc}", path) from None
    if not isinstance(manifest, dict) or manifest.get("manifestVersion") != 1:
        version = manifest.get("manifestVersion") if isinstance(manifest, dict) else None
        raise InputError(f"manifest version {version!r}, this reader knows 1", path)
    return manifest


def _texture(root, entry: dict, kind: str):
    """The KTX2 file of a texture entry, read through Ar and checked against the entry."""
    from sgbake.export import ktx2
    from sgbake.usd import assets

    path = _member(root, entry)
    texture = ktx2.decode(assets.read_bytes(path), path)
    if texture.format != entry["vkFormat"] or (texture.faces == 6) != (kind == "cube"):
        raise InputError(f"{texture.format} with {texture.faces} faces, the manifest says "
                         f"{entry['vkFormat']} {kind}", path)
    return texture


def _lighting(manifest, root, max_lobes, max_levels):
    from sgbake.glsl.layout import check_lobe_count
    from sgbake.lighting.runtime import pack_lighting_block

    light = manifest["lighting"]
    if light is None:
        return pack_lighting_block(np.zeros((0, 3)), [], np.zeros((0, 3)), [], max_lobes=max_lobes,
                                   max_levels=max_levels), None
    lobes = light["lobes"]
    check_lobe_count(lobes["count"], max_lobes)
    chain = light["prefiltered"]
    levels = chain["levelSharpness"] if chain else []
    if len(levels) > max_levels:
        raise UsageError(f"the chain has {len(levels)} levels, more than the SGBAKE_LIGHTING_MAX_LEVELS = "
                         f"{max_levels} the shader was compiled with")
    block = pack_lighting_block(np.asarray(lobes["axis"]).reshape(-1, 3), lobes["sharpness"],
                                np.asarray(lobes["amplitude"]).reshape(-1, 3), levels,
                                max_lobes=max_lobes, max_levels=max_levels, scale=light["lightScale"]["rgb"])
    mips = None
    if chain:
        texture = _texture(root, chain["texture"], "cube")
        mips = [lv[0] for lv in texture.levels]
    return block, mips


def load(baked, *, max_lobes: int = 64, max_levels: int = 16, brdf_layers: int = 1) -> RuntimeScene:
    """Read a bake for a GPU (module docstring).

    Parameters
    ----------
    baked : path
        The bake folder (one ``*.sgbake.json`` in it), the baked layer, the manifest, or a usdz
        of ``sgbake package`` (every file is read through USD's asset resolver,
        :mod:`sgbake.usd.assets`, so package members and a custom resolver's assets work).
    max_lobes, max_levels : int
        ``SGBAKE_LIGHTING_MAX_LOBES`` and ``SGBAKE_LIGHTING_MAX_LEVELS`` of the shader build.
    brdf_layers : int
        Rows of ``SgbakeBrdfInfo``: 1 for the default build, ``SGBAKE_BRDF_LUT_LAYERS`` with
        ``SGBAKE_BRDF_LUT_ARRAY``; more tables than that is a :class:`UsageError`.
    """
    from sgbake.glsl.layout import pack_brdf_info

    root = manifest_asset(baked)
    if root is None:
        raise InputError("no sgbake manifest beside the layer (bake the scene with sgbake bake)", baked)
    manifest = _read_manifest(root)
    block, mips = _lighting(manifest, root, max_lobes, max_levels)
    tables = [_texture(root, t, "2d-array").levels[0][:, 0] for t in manifest["brdf"]["textures"]]
    info = pack_brdf_info([tuple(t["info"]) for t in manifest["brdf"]["tables"]], max(brdf_layers, 1))
    visibility, scene_volumes = {}, {}
    for mesh in manifest["meshes"]:
        vis = mesh["visibility"]
        if vis["domain"] != "none":
            visibility[mesh["prim"]] = _mesh_visibility(root, vis)
        if "sceneVolume" in vis:
            scene_volumes[mesh["prim"]] = _mesh_visibility(root, vis["sceneVolume"])
    return RuntimeScene(manifest, block, mips, tables, info, visibility, dict(manifest["bindings"]), scene_volumes)


def _mesh_visibility(root, vis) -> MeshVisibility:
    atlas = _texture(root, vis["atlas"], "2d").levels[0][0, 0, :, :, 0]
    tiles = np.array([vis["tileSize"], vis["gutter"], vis["storedResolution"], vis["tilesPerRow"]], np.int32)
    return MeshVisibility(vis["domain"], atlas, tiles, np.asarray(vis["encoding"]["dequantize"], np.float32), vis)


__all__ = ["load", "find_manifest", "manifest_asset", "RuntimeScene", "MeshVisibility"]
