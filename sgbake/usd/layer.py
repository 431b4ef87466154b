"""Write and read the baked layer: ``<scene>.sgbake.usda`` sublayers the input scene and adds the
sgbake properties as ``over``s (asset contract, docs/asset-contract.md).

Written with the Sdf API (no composition needed), exported to text and written atomically, so a
reader sees either the previous layer or the complete new one. Every property is authored
explicitly, so a reader without the schema plug-in finds the same values.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np

import sgbake.usd  # noqa: F401  (schemas)
from sgbake import FORMAT_VERSION, __version__
from sgbake.errors import InputError
from sgbake.io.atomic import write_text
from sgbake.usd._spec import SCHEMAS, VERSION, fallback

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


#: Root of the class prims the baked layer writes for instanceable prims: USD composes nothing a
#: layer authors below an instance (its descendants come from the shared prototype), so the
#: properties every instance of a prototype shares go on a class prim that each instance root
#: inherits (docs/asset-contract.md, "Instances"): instances with the same arcs still share one
#: prototype, and every instance proxy composes them.
INSTANCE_CLASSES = "/_sgbake_prototypes"


class Overs(dict):
    """The ``overs`` of :func:`write_baked_layer` (``prim path -> (schema, values)``) and the
    ``inherits`` arcs (``instance root -> class prim``) that deliver the overs under
    :data:`INSTANCE_CLASSES` into instance proxies."""

    def __init__(self, items=(), inherits=None):
        super().__init__(items)
        self.inherits = dict(inherits or {})


def write_baked_layer(path, input_scene, overs: dict, layer_data: dict, *, stage_metadata=None,
                      inherits=None) -> Path:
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
    inherits : dict, optional
        ``instance root path -> class prim path`` (under :data:`INSTANCE_CLASSES`; default the
        ``inherits`` of an :class:`Overs`): the root
        inherits the class (prepended), and the class's root is written with the ``class``
        specifier, so the overs ``overs`` holds below it compose into every instance proxy.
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
        authored.setdefault(VERSION, (SCHEMAS[pairs[0][0]][1][VERSION], FORMAT_VERSION))
        for name, (prop, value) in authored.items():
            type_name, uniform = prop[0], prop[1]
            variability = Sdf.VariabilityUniform if uniform else Sdf.VariabilityVarying
            attr = Sdf.AttributeSpec(spec, name, types[type_name], variability)
            attr.default = _convert(type_name, value)
    inherits = getattr(overs, "inherits", {}) if inherits is None else inherits
    for root, target in sorted(inherits.items()):
        spec = Sdf.CreatePrimInLayer(layer, Sdf.Path(root))
        spec.specifier = Sdf.SpecifierOver
        spec.inheritPathList.Prepend(Sdf.Path(target))
    classes = layer.GetPrimAtPath(INSTANCE_CLASSES)
    if classes is not None:
        classes.specifier = Sdf.SpecifierClass  # abstract: never traversed or drawn itself
    write_text(path, layer.ExportToString())
    return Path(path)


def open_stage(path):
    """Open a USD stage; :class:`InputError` naming the file when it is missing or unreadable."""
    from pxr import Tf, Usd

    from sgbake.usd import assets

    from sgbake.io.files import regular_file

    path = Path(path)
    if not path.exists():
        raise InputError("file not found", path)
    if not str(path).endswith("]"):  # a package member (scene.usdz[x.usda]) is no file of its own
        regular_file(path)  # a FIFO would block USD's reader forever, a folder is no layer
    # Every asset path the layers name is checked before USD composes (and opens) anything:
    # containment, no URLs, no FIFOs or devices, no sublayer cycles (sgbake.usd.assets).
    assets.check_layer_tree(path)
    try:
        stage = Usd.Stage.Open(str(path), Usd.Stage.LoadAll)
    except Tf.ErrorException as exc:
        message = " ".join(str(exc).split())
        raise InputError(f"cannot open USD stage: {message[-200:]}", path) from None
    if stage is None:
        raise InputError("cannot open USD stage", path)
    assets.check_composition(stage, path)
    return stage


def read_layer_data(path) -> dict:
    """The ``customLayerData["sgbake"]`` of a baked layer (empty dict when absent)."""
    from pxr import Sdf, Tf

    try:
        layer = Sdf.Layer.OpenAsAnonymous(str(path))
    except Tf.ErrorException as exc:
        raise InputError(f"cannot read the layer: {' '.join(str(exc).split())[-200:]}", path) from None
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
    return _read_prim(prim)[0]


def _read_prim(prim):
    """``(values, assets)``: :func:`read_properties`'s values, and each authored asset property's
    path as written in the layer (``""`` when empty)."""
    from pxr import Sdf

    values, assets = {}, {}
    for attr in prim.GetAttributes():
        name = attr.GetName()
        if not name.startswith("sgbake:") or not attr.HasAuthoredValue():
            continue
        value = attr.Get()
        if isinstance(value, Sdf.AssetPath):
            assets[name] = value.path or ""
            value = value.resolvedPath or None
        elif hasattr(value, "__len__") and not isinstance(value, str):
            value = np.asarray(value, np.float64)
        values[name] = value
    return values, assets


@dataclasses.dataclass
class BakedPrim:
    """The sgbake data of one prim of a baked layer.

    Attributes
    ----------
    path : str
        Prim path.
    type_name : str
        ``DomeLight``, ``Material`` or ``Mesh``.
    schemas : tuple of str
        The API schemas applied to the prim (``SgbakeEnvironmentAPI``, ...).
    values : dict
        Every authored ``sgbake:*`` property (:func:`read_properties`): ``prim[name]`` and
        :meth:`get` read it, :meth:`value` falls back to the schema's fallback.
    assets : dict
        Each authored asset property's path as the layer writes it (``""`` when empty), so a
        reader can name a file that does not resolve.
    points : int
        A Mesh's point count (0 for other prims).
    """

    path: str
    type_name: str
    schemas: tuple = ()
    values: dict = dataclasses.field(default_factory=dict)
    assets: dict = dataclasses.field(default_factory=dict)
    points: int = 0

    def __getitem__(self, name):
        return self.values[name]

    def get(self, name, default=None):
        """The authored value of ``name`` (``default`` when unauthored)."""
        return self.values.get(name, default)

    def value(self, name):
        """The authored value of ``name``, else the schema's fallback (:mod:`sgbake.usd._spec`)."""
        return self.values[name] if name in self.values else fallback(name)


@dataclasses.dataclass
class BakedLayer:
    """A baked layer read once: the open stage, its ``customLayerData["sgbake"]`` and the sgbake
    data of every DomeLight, every Mesh and every Material bound to a mesh.

    Attributes
    ----------
    path : Path
    stage : pxr.Usd.Stage
        The composed stage (the input scene under the overs), for readers of the scene itself
        (:func:`sgbake.scene.read.read_scene` takes it as ``stage=``).
    data : dict
        :func:`read_layer_data` of the layer (empty when it is not a baked layer).
    environment, materials, meshes : dict of str to BakedPrim
        By prim path.
    """

    path: Path
    stage: object
    data: dict
    environment: dict
    materials: dict
    meshes: dict


def read_baked(path) -> BakedLayer:
    """Open a baked layer (or any scene) once and read its sgbake data: the one reader of baked
    layers for renderers, ``sgbake validate`` and tools.

    Raises
    ------
    InputError
        The file is missing or is not a USD stage (:func:`open_stage`).
    """
    from pxr import UsdGeom, UsdLux, UsdShade

    path = Path(path)
    stage = open_stage(path)
    data = _plain(stage.GetRootLayer().customLayerData.get("sgbake", {}))  # read_layer_data, unopened again
    out = BakedLayer(path, stage, data, {}, {}, {})
    bound = {}
    for prim in stage.Traverse():
        if prim.IsA(UsdLux.DomeLight):
            out.environment[str(prim.GetPath())] = _baked_prim(prim, "DomeLight")
        elif prim.IsA(UsdGeom.Mesh):
            item = _baked_prim(prim, "Mesh")
            points = UsdGeom.Mesh(prim).GetPointsAttr().Get()
            item.points = 0 if points is None else len(points)
            out.meshes[item.path] = item
            material = UsdShade.MaterialBindingAPI(prim).ComputeBoundMaterial()[0]
            if material:
                bound.setdefault(str(material.GetPath()), material.GetPrim())
    for name, prim in bound.items():
        out.materials[name] = _baked_prim(prim, "Material")
    return out


def _baked_prim(prim, type_name: str) -> BakedPrim:
    values, assets = _read_prim(prim)
    return BakedPrim(str(prim.GetPath()), type_name, tuple(prim.GetAppliedSchemas()), values, assets)
