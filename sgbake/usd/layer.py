"""Write and read the baked layer: ``<scene>.sgbake.usda`` sublayers the input scene and adds the
sgbake properties as ``over``s (asset contract, docs/asset-contract.md).

Written with the Sdf API (no composition needed), exported to text and written atomically, so a
reader sees either the previous layer or the complete new one. Every property is authored
explicitly, so a reader without the schema plug-in finds the same values.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

import sgbake.usd  # noqa: F401  (schemas)
from sgbake import FORMAT_VERSION, __version__
from sgbake.io.atomic import write_text
from sgbake.usd._spec import SCHEMAS

_TYPES = None


def _value_types():
    from pxr import Sdf

    return {"int": Sdf.ValueTypeNames.Int, "float": Sdf.ValueTypeNames.Float,
            "string": Sdf.ValueTypeNames.String, "token": Sdf.ValueTypeNames.Token,
            "asset": Sdf.ValueTypeNames.Asset, "float[]": Sdf.ValueTypeNames.FloatArray,
            "vector3f[]": Sdf.ValueTypeNames.Vector3fArray, "color3f[]": Sdf.ValueTypeNames.Color3fArray,
            "float4[]": Sdf.ValueTypeNames.Float4Array, "int[]": Sdf.ValueTypeNames.IntArray}


def _convert(type_name: str, value):
    from pxr import Sdf, Vt

    if type_name == "asset":
        return Sdf.AssetPath(value or "")
    if type_name == "float[]":
        return Vt.FloatArray.FromNumpy(np.asarray(value, np.float32).reshape(-1))
    if type_name in ("vector3f[]", "color3f[]"):
        arr = np.asarray(value, np.float32).reshape(-1, 3)
        return Vt.Vec3fArray.FromNumpy(arr)
    if type_name == "float4[]":
        return Vt.Vec4fArray.FromNumpy(np.asarray(value, np.float32).reshape(-1, 4))
    if type_name == "int[]":
        return Vt.IntArray.FromNumpy(np.asarray(value, np.int32).reshape(-1))
    if type_name == "int":
        return int(value)
    if type_name == "float":
        return float(value)
    return str(value)


def relative_asset(path, layer_path) -> str:
    """``./...`` path of ``path`` relative to the folder of ``layer_path``."""
    rel = os.path.relpath(Path(path).resolve(), Path(layer_path).resolve().parent)
    return rel if rel.startswith("..") else f"./{rel}"


def write_baked_layer(path, input_scene, overs: dict, layer_data: dict, *, stage_metadata=None) -> Path:
    """Write the baked layer.

    Parameters
    ----------
    path : Path
        ``DIR/<scene>.sgbake.usda``.
    input_scene : Path
        The scene it sublayers (referenced by a relative path).
    overs : dict
        ``prim path -> (schema name, {property: value})``, or a list of such pairs for a prim that
        carries several schemas; properties not given keep the fallback but
        ``sgbake:formatVersion`` is always authored.
    layer_data : dict
        Stored as ``customLayerData["sgbake"]`` (options, stage keys, versions).
    stage_metadata : dict, optional
        ``defaultPrim``, ``upAxis``, ``metersPerUnit`` copied from the input, since a stage takes
        them from its root layer only.
    """
    from pxr import Sdf

    types = _value_types()
    layer = Sdf.Layer.CreateAnonymous(".usda")
    layer.subLayerPaths.append(relative_asset(input_scene, path))
    layer.customLayerData = {"sgbake": dict(layer_data, formatVersion=FORMAT_VERSION, version=__version__)}
    for key, value in (stage_metadata or {}).items():
        if value is not None:
            layer.pseudoRoot.SetInfo(key, value)
    layer.comment = "Written by sgbake bake: SG lighting, BRDF lobe tables and SSDF visibility as overs on the input scene."
    for prim_path, entry in sorted(overs.items()):
        pairs = entry if isinstance(entry, list) else [entry]
        spec = Sdf.CreatePrimInLayer(layer, Sdf.Path(prim_path))
        spec.specifier = Sdf.SpecifierOver
        spec.SetInfo("apiSchemas", Sdf.TokenListOp.Create(prependedItems=[schema for schema, _ in pairs]))
        authored = {}
        for schema, values in pairs:
            props = SCHEMAS[schema][1]
            for name, value in values.items():
                authored[name] = (props[name], value)
        authored.setdefault("sgbake:formatVersion", (SCHEMAS[pairs[0][0]][1]["sgbake:formatVersion"], FORMAT_VERSION))
        for name, (prop, value) in authored.items():
            type_name, uniform = prop[0], prop[1]
            variability = Sdf.VariabilityUniform if uniform else Sdf.VariabilityVarying
            attr = Sdf.AttributeSpec(spec, name, types[type_name], variability)
            attr.default = _convert(type_name, value)
    write_text(path, layer.ExportToString())
    return Path(path)


def read_layer_data(path) -> dict:
    """The ``customLayerData["sgbake"]`` of a baked layer (empty dict when absent)."""
    from pxr import Sdf

    layer = Sdf.Layer.OpenAsAnonymous(str(path))
    if layer is None:
        return {}
    data = layer.customLayerData.get("sgbake", {})
    return _plain(data)


def _plain(value):
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if hasattr(value, "__len__") and not isinstance(value, str) and type(value).__module__.startswith("pxr"):
        return [_plain(v) for v in value]
    return value


def read_properties(prim) -> dict:
    """Every ``sgbake:*`` attribute of a prim as plain Python: arrays as float64 ndarrays, assets
    as resolved absolute paths (``None`` when empty or unresolvable), other values as they are.

    Works with or without the schema plug-in (the values are authored on the prim).
    """
    from pxr import Sdf

    out = {}
    for attr in prim.GetAttributes():
        name = attr.GetName()
        if not name.startswith("sgbake:") or not attr.HasAuthoredValue():
            continue
        value = attr.Get()
        if isinstance(value, Sdf.AssetPath):
            value = value.resolvedPath or None
        elif hasattr(value, "__len__") and not isinstance(value, str):
            value = np.asarray(value, np.float64)
        out[name] = value
    return out


def read_baked(path) -> dict:
    """The sgbake data of a baked layer: ``{"environment": {prim: props}, "materials": {...},
    "meshes": {...}}``, each ``props`` from :func:`read_properties` (for renderers and tools)."""
    from pxr import Usd

    stage = Usd.Stage.Open(str(path))
    out = {"environment": {}, "materials": {}, "meshes": {}}
    for prim in stage.Traverse():
        props = read_properties(prim)
        if not props:
            continue
        if prim.GetTypeName() == "DomeLight":
            out["environment"][str(prim.GetPath())] = props
        elif prim.GetTypeName() == "Material":
            out["materials"][str(prim.GetPath())] = props
        elif prim.GetTypeName() == "Mesh":
            out["meshes"][str(prim.GetPath())] = props
    return out
