"""``<scene>.sgbake.json``: everything an engine needs from a bake, in one JSON file beside the
baked layer, with the textures as KTX2 (docs/engine-output.md; schema
``schemas/sgbake-manifest.schema.json``).

:func:`export_layer` reads a baked layer (:func:`sgbake.usd.layer.read_baked`) and writes, each
file atomically and the manifest last:

* ``prefiltered.ktx2`` beside the chain's EXR and ``<mesh>.ssdf.ktx2`` beside each SSDF EXR (in
  their asset folders, which the layer names, so a bake's clean-up keeps them);
* ``<scene>.sgbake.brdf.ktx2`` beside the layer: every BRDF table of the layer as one 2D array
  texture (``.brdf-<g>.ktx2`` for a further group when tables differ in size);
* ``primvars:sgbake:st`` on each texel-domain mesh, in the baked layer (:mod:`sgbake.export.primvar`);
* the manifest. Every path in it is relative to the manifest's folder, with ``/`` separators.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from pathlib import Path

import numpy as np

from sgbake.usd import _spec

MANIFEST_VERSION = 1
GL_FORMATS = {"VK_FORMAT_R8_UNORM": "GL_R8", "VK_FORMAT_R16_UNORM": "GL_R16",
              "VK_FORMAT_R16G16B16A16_SFLOAT": "GL_RGBA16F", "VK_FORMAT_R32G32B32A32_SFLOAT": "GL_RGBA32F"}


def manifest_path(layer) -> Path:
    """``DIR/<scene>.sgbake.json`` of the layer ``DIR/<scene>.sgbake.usda``."""
    layer = Path(layer)
    return layer.with_name(layer.name.removesuffix(".usda") + ".json")


class _Out:
    """The folder of the manifest: relative names, and the files written so far."""

    def __init__(self, layer: Path):
        self.layer = layer
        self.root = layer.parent
        self.written = []

    def asset(self, prim, name):
        """The file a prim's asset property names (``None`` when empty)."""
        value = prim.assets.get(name) or ""
        return Path(os.path.normpath(self.root / value)) if value else None

    def rel(self, path) -> str:
        return Path(os.path.relpath(path, self.root)).as_posix()

    def texture(self, path, texture, kind: str) -> dict:
        """Write ``texture`` to ``path``; its manifest entry."""
        from sgbake.export import ktx2
        from sgbake.scene.integrity import file_digest

        ktx2.write(path, texture)
        self.written.append(Path(path))
        entry = {"file": self.rel(path), "container": "KTX2", "type": kind, "vkFormat": texture.format,
                 "glInternalFormat": GL_FORMATS[texture.format], "width": texture.width,
                 "height": texture.height, "levels": len(texture.levels), "orientation": "rd",
                 "bytes": Path(path).stat().st_size,
                 "sha256": file_digest(path)["sha256"]}  # sgbake validate checks it
        if kind == "2d-array":
            entry["layers"] = texture.layers
        if kind == "cube":
            from sgbake.export.textures import FACE_ORDER

            entry["faces"] = 6
            entry["faceOrder"] = FACE_ORDER
        return entry


def _floats(values, width=None):
    a = np.asarray(values if values is not None else [], np.float64)
    return (a.reshape(-1, width) if width else a.reshape(-1)).tolist()


def _lighting(baked, out: _Out):
    """The DomeLight's lobes, light scale and prefiltered chain (``None`` without sgbake data)."""
    from pxr import UsdLux

    from sgbake.export.textures import chain_texture

    domes = [p for p in baked.environment.values() if p.value(_spec.VERSION)]
    if not domes:
        return None
    dome = domes[0]
    light = UsdLux.DomeLight(baked.stage.GetPrimAtPath(dome.path))
    intensity = float(light.GetIntensityAttr().Get())
    exposure = float(light.GetExposureAttr().Get())
    color = [float(c) for c in light.GetColorAttr().Get()]
    sharp = _floats(dome.value(_spec.LOBES_SHARPNESS))
    entry = {"prim": dome.path,
             "lobes": {"count": len(sharp), "axis": _floats(dome.value(_spec.LOBES_AXIS), 3),
                       "sharpness": sharp, "amplitude": _floats(dome.value(_spec.LOBES_AMPLITUDE), 3),
                       "fitError": float(dome.value(_spec.LOBES_FIT_ERROR))},
             "lightScale": {"intensity": intensity, "exposure": exposure, "color": color,
                            "rgb": [intensity * 2.0 ** exposure * c for c in color]},
             "prefiltered": None}
    chain = out.asset(dome, _spec.PREFILTERED_FILE)
    if chain is not None:
        texture, info = chain_texture(chain)
        entry["prefiltered"] = dict(texture=out.texture(chain.with_suffix(".ktx2"), texture, "cube"),
                                    layout="cube", baseSize=info["levelSizes"][0], **info)
    return entry


def _preview_surface(material_prim) -> dict:
    """The authored constant inputs of the material's UsdPreviewSurface (the engine applies the
    specification's fallbacks to the rest, docs/runtime.md)."""
    from pxr import UsdShade

    shader = UsdShade.Material(material_prim).ComputeSurfaceSource()[0]
    out = {}
    if not shader or shader.GetIdAttr().Get() != "UsdPreviewSurface":
        return out
    for name in ("diffuseColor", "specularColor", "metallic", "roughness", "ior", "useSpecularWorkflow"):
        inp = shader.GetInput(name)
        value = inp.Get() if inp and not inp.HasConnectedSource() else None
        if value is not None:
            out[name] = [float(v) for v in value] if hasattr(value, "__len__") else float(value)
    return out


def _brdf(baked, out: _Out):
    """``(tables, textures, materials)``: one entry per distinct table, the array textures, and
    each material's model and table."""
    from sgbake.export.textures import lut_array

    files = {}
    for material in baked.materials.values():
        path = out.asset(material, _spec.BRDF_FILE)
        if path is not None:
            files.setdefault(path, len(files))
    tables, textures, index = [], [], {}
    stem = out.layer.name.removesuffix(".usda")
    for g, (texture, members) in enumerate(lut_array(list(files))):
        name = f"{stem}.brdf.ktx2" if g == 0 else f"{stem}.brdf-{g}.ktx2"
        textures.append(out.texture(out.root / name, texture, "2d-array"))
        for layer, (path, h) in enumerate(members):
            index[path] = len(tables)
            r0, r1 = (float(v) for v in h["sgbake:roughnessRange"])
            tables.append({"model": h["sgbake:model"], "lobes": int(h["sgbake:lobes"]), "texture": g,
                           "layer": layer, "source": out.rel(path), "layout": h["sgbake:layout"],
                           "channels": list(h["sgbake:channels"]),
                           "resolution": [int(v) for v in h["sgbake:resolution"]],
                           "cosThetaRange": [float(v) for v in h["sgbake:cosThetaRange"]],
                           "roughnessRange": [r0, r1], "roughnessAxis": h["sgbake:roughnessAxis"],
                           "variant": h.get("sgbake:variant", "cosine-weighted"),
                           "info": [float(h["sgbake:lobes"]), r0, r1,
                                    1.0 if h.get("sgbake:variant") == "exact-cosine" else 0.0]})
    materials = []
    for material in baked.materials.values():
        path = out.asset(material, _spec.BRDF_FILE)
        materials.append({"prim": material.path, "model": str(material.value(_spec.BRDF_MODEL)),
                          "table": index.get(path) if path is not None else None,
                          "previewSurface": _preview_surface(baked.stage.GetPrimAtPath(material.path))})
    return tables, textures, materials


def _ssdf(path, out: _Out, done: dict) -> dict:
    """The manifest entry of one SSDF atlas (exported once however many meshes name it)."""
    from sgbake.export.textures import ssdf_texture

    if path in done:
        return done[path]
    texture, h, encoding = ssdf_texture(path)
    entry = {"atlas": out.texture(path.with_suffix(".ktx2"), texture, "2d"), "encoding": encoding,
             "domain": h["sgbake:domain"], "mapping": "equal-area octahedral, +Z at the centre",
             "tileSize": int(h["sgbake:tileSize"]), "gutter": int(h["sgbake:gutter"]),
             "storedResolution": int(h["sgbake:storedResolution"]),
             "tilesPerRow": int(h["sgbake:tilesPerRow"]), "sampleCount": int(h["sgbake:sampleCount"]),
             "maxDistance": float(h["sgbake:maxDistance"])}
    if "sgbake:lightmapSize" in h:
        entry["lightmapSize"] = [int(v) for v in h["sgbake:lightmapSize"]]
    if "sgbake:regions" in h:  # a lightmap atlas shared by several meshes
        entry["regions"] = int(h["sgbake:regions"])
    if "sgbake:volumeDims" in h:
        entry["volumeDims"] = [int(v) for v in h["sgbake:volumeDims"]]
        entry["volumeBox"] = _floats(h["sgbake:volumeBox"], 3)
    done[path] = entry
    return entry


def _visibility(mesh, prim, out: _Out, done: dict, primvars: list) -> dict:
    """One mesh's visibility entry: its SSDF (none: nothing occludes it) and, for a moving prim,
    the static scene's probe volume it reads as well. An instance proxy gets no lightmap primvar
    (composition hides what a layer authors below an instanceable prim)."""
    from sgbake.export.primvar import ATTRIBUTE, lightmap_primvar
    from sgbake.visibility.texel import region_extras

    vis = {"domain": str(mesh.value(_spec.VISIBILITY_DOMAIN)), "reason": str(mesh.value(_spec.VISIBILITY_REASON)),
           "space": str(mesh.value(_spec.VISIBILITY_SPACE))}
    file = out.asset(mesh, _spec.VISIBILITY_FILE)
    if file is not None and vis["domain"] != "none":
        vis = dict(_ssdf(file, out, done), **vis)
        if vis["domain"] == "texel" and prim.IsInstanceProxy():
            vis["uvPrimvar"] = None
            vis["uvPrimvarReason"] = "an instance proxy: a primvar below an instanceable prim is not composed"
        elif vis["domain"] == "texel":
            region = int(mesh.value(_spec.VISIBILITY_REGION))
            extras = _samples(out.asset(mesh, _spec.VISIBILITY_SAMPLES_FILE), done)
            if region >= 0:  # one region of a lightmap atlas shared by several meshes
                vis["region"] = region
                vis["regionRect"] = [int(v) for v in extras["region_rects"][region]]
            values, indices, why = lightmap_primvar(prim, region_extras(extras, region))
            vis["uvPrimvar"] = None if values is None else ATTRIBUTE
            if values is None:
                vis["uvPrimvarReason"] = why
            else:
                primvars.append((mesh.path, values, indices))
    scene = out.asset(mesh, _spec.VISIBILITY_SCENE_FILE)
    if scene is not None:
        vis["sceneVolume"] = _ssdf(scene, out, done)
    return vis


def _samples(path, done: dict) -> dict:
    """A texel asset's samples file as a dict of arrays, read once however many meshes share it."""
    key = ("samples", path)
    if key not in done:
        with np.load(path) as npz:
            done[key] = {k: npz[k] for k in npz.files if k not in ("positions", "normals")}
    return done[key]


def _instance_proxies(baked) -> list:
    """A :class:`sgbake.usd.layer.BakedPrim` of each instance-proxy mesh with sgbake data: its
    composed properties where the stage gives them, else the root layer's own specs at the
    instance's path (composition hides what a layer authors below an instanceable prim; the bake
    writes there the prototype's own-frame SSDF and the scene's probe volume,
    docs/decisions/006-instancing.md)."""
    from pxr import Sdf, Usd, UsdGeom

    from sgbake.usd.layer import BakedPrim, _baked_prim

    layer = baked.stage.GetRootLayer()
    out = []
    for prim in baked.stage.Traverse(Usd.TraverseInstanceProxies()):
        if not prim.IsInstanceProxy() or not prim.IsA(UsdGeom.Mesh):
            continue
        composed = _baked_prim(prim, "Mesh")
        if composed.values:
            points = UsdGeom.Mesh(prim).GetPointsAttr().Get()
            composed.points = 0 if points is None else len(points)
            out.append(composed)
            continue
        spec = layer.GetPrimAtPath(prim.GetPath())
        values, assets = {}, {}
        for attr in [] if spec is None else spec.attributes:
            if attr.name.startswith("sgbake:") and attr.default is not None:
                value = attr.default
                if isinstance(value, Sdf.AssetPath):
                    assets[attr.name], value = value.path or "", value.path or None
                values[attr.name] = value
        if values:
            points = UsdGeom.Mesh(prim).GetPointsAttr().Get()
            out.append(BakedPrim(str(prim.GetPath()), "Mesh", (), values, assets, 0 if points is None else len(points)))
    return out


def _gprims(baked) -> list:
    """A :class:`sgbake.usd.layer.BakedPrim` of each implicit gprim (Cube, Sphere, ...: sgbake
    tessellates them, :mod:`sgbake.scene.gprims`) the bake wrote visibility for; ``points`` is
    the tessellation's vertex count (a vertex-domain SSDF's samples are its vertices)."""
    from sgbake.scene.gprims import gprim_mesh, is_supported
    from sgbake.usd.layer import _baked_prim

    out = []
    for prim in baked.stage.Traverse():
        if is_supported(prim) and prim.GetAttribute(_spec.VISIBILITY_DOMAIN).HasAuthoredValue():
            item = _baked_prim(prim, "Mesh")
            item.points = gprim_mesh(prim).vertex_count
            out.append(item)
    return out


def _meshes(baked, out: _Out, primvars: list):
    """Each mesh's material, visibility and occluder spheres (instance proxies too, from the
    layer's own specs); texel meshes add to ``primvars``."""
    from pxr import UsdShade

    done, meshes = {}, []
    for mesh in list(baked.meshes.values()) + _gprims(baked) + _instance_proxies(baked):
        prim = baked.stage.GetPrimAtPath(mesh.path)
        bound = UsdShade.MaterialBindingAPI(prim).ComputeBoundMaterial()[0]
        entry = {"prim": mesh.path, "points": mesh.points,
                 "material": str(bound.GetPath()) if bound else None,
                 "visibility": _visibility(mesh, prim, out, done, primvars)}
        spheres = mesh.get(_spec.OCCLUDER_SPHERES)
        if spheres is not None and len(spheres):
            joints = mesh.get(_spec.OCCLUDER_JOINTS)
            entry["occluders"] = {"space": "local", "spheres": _floats(spheres, 4),
                                  "joints": [] if joints is None else [int(j) for j in np.ravel(joints)]}
        meshes.append(entry)
    return meshes


def _write_primvars(layer: Path, primvars: list):
    """Add the lightmap primvars to the baked layer (rewritten atomically; an open copy reloads)."""
    from pxr import Sdf

    from sgbake.export.primvar import NAME, attribute_spec, author
    from sgbake.io.atomic import write_text

    if not primvars:
        return
    edit = Sdf.Layer.OpenAsAnonymous(str(layer))
    for path, values, indices in primvars:
        author(edit, path, values, indices)
        uv_set = attribute_spec(edit.GetPrimAtPath(path), _spec.VISIBILITY_UV_SET, Sdf.ValueTypeNames.Token,
                                uniform=True)
        uv_set.default = NAME
    write_text(layer, edit.ExportToString())
    opened = Sdf.Layer.Find(str(layer))
    if opened is not None:
        opened.Reload()


def _bindings() -> dict:
    from sgbake.glsl.layout import BINDINGS

    return {k: {"name": name, "binding": b, "set": 0} for k, (name, b) in BINDINGS.items()}


def build_manifest(baked, out: _Out) -> tuple[dict, list]:
    """The manifest of ``baked`` (writing its textures through ``out``) and the primvars to add."""
    from pxr import UsdGeom

    import sgbake

    primvars = []
    lighting = _lighting(baked, out)
    tables, textures, materials = _brdf(baked, out)
    meshes = _meshes(baked, out, primvars)
    stage = baked.stage
    manifest = {
        "manifestVersion": MANIFEST_VERSION,
        "versions": {"sgbake": sgbake.__version__, "formatVersion": sgbake.FORMAT_VERSION, "ktx": "2.0"},
        "layer": out.rel(out.layer),
        "units": {"metersPerUnit": float(UsdGeom.GetStageMetersPerUnit(stage)),
                  "upAxis": str(UsdGeom.GetStageUpAxis(stage)), "handedness": "right",
                  "angles": "radians", "radiance": "DomeLight texture units, before lightScale"},
        "lighting": lighting,
        "brdf": {"tables": tables, "textures": textures},
        "materials": materials,
        "meshes": meshes,
        "bindings": _bindings(),
    }
    return manifest, primvars


def export_layer(layer) -> list:
    """Write the engine output of the baked ``layer`` (module docstring); returns the paths."""
    from sgbake.io.atomic import write_text
    from sgbake.usd.layer import read_baked

    layer = Path(layer).resolve()
    out = _Out(layer)
    try:
        baked = read_baked(layer)
        manifest, primvars = build_manifest(baked, out)
        del baked  # the stage holds the layer open; the primvar edit reloads any copy still open
        _write_primvars(layer, primvars)
        # the layer as written, so an engine can tell a manifest of another bake (sha256, FIPS 180-4)
        manifest["layerSha256"] = hashlib.sha256(layer.read_bytes()).hexdigest()
        text = json.dumps(_finite(manifest), indent=1, sort_keys=True) + "\n"
    except BaseException:
        manifest_path(layer).unlink(missing_ok=True)   # no manifest of an earlier bake beside this layer
        raise
    return out.written + [write_text(manifest_path(layer), text)]


def _finite(value):
    """``value`` with every float checked finite (JSON has no NaN or Inf)."""
    if isinstance(value, float) and not math.isfinite(value):
        from sgbake.errors import AssetError

        raise AssetError(f"non-finite value {value} in the manifest")
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite(v) for v in value]
    return value


__all__ = ["export_layer", "build_manifest", "manifest_path", "MANIFEST_VERSION"]
