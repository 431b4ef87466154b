"""Sphere-set occluders in USD: one prim per mesh under ``/Occluders`` with ``SgbakeOccluderAPI``.

:func:`write_occluder_layer` writes a layer of its own (the ``sgbake spheres`` command) and is
what the bake reuses. Each prim is an ``Xform`` named after its mesh and carries, authored
explicitly so that a reader without the schema plug-in finds the same values (``uniform`` or not
as the schema declares, plus ``sgbake:formatVersion``):

=================================  ==========  ====================================================
``sgbake:occluder:spheres``        float4[]    centre xyz and radius per sphere, in the mesh file's
                                               coordinates (float32; the fit is float64)
``sgbake:occluder:count``          int         number of spheres
``sgbake:occluder:method``         token       fitting method (``optimized``, ``coverage``)
``sgbake:occluder:fitError``       float       visibility error, mean over the report's lobes
``sgbake:occluder:fitErrorP95``    float       visibility error, 95th percentile
``sgbake:occluder:source``         asset       the mesh, relative to the layer
=================================  ==========  ====================================================

(:mod:`sgbake.occluders.metrics` defines the visibility error.)
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from sgbake.io.atomic import write_text

SCHEMA = "SgbakeOccluderAPI"
ROOT = "/Occluders"
#: The asset contract's version property, authored on every occluder prim (docs/asset-contract.md).
VERSION = "sgbake:formatVersion"


@dataclasses.dataclass(frozen=True)
class OccluderEntry:
    """One occluder prim: ``name`` (made a valid, unique prim name), the mesh file ``source``
    and its :class:`sgbake.occluders.fit.SphereSet`."""

    name: str
    source: str
    spheres: object


def _prim_names(names):
    from pxr import Tf

    seen, out = set(), []
    for name in names:
        base = Tf.MakeValidIdentifier(name or "mesh")
        cand, k = base, 2
        while cand in seen:
            cand, k = f"{base}_{k}", k + 1
        seen.add(cand)
        out.append(cand)
    return out


def _variability(name: str, Sdf):
    """``uniform`` or varying as the schema's property table (``sgbake.usd._spec``) declares."""
    from sgbake.usd._spec import SCHEMAS

    props = SCHEMAS.get(SCHEMA, (None, {}, None))[1]
    uniform = props[name][1] if name in props else True
    return Sdf.VariabilityUniform if uniform else Sdf.VariabilityVarying


def write_occluder_layer(path, entries, layer_data: dict | None = None) -> Path:
    """Write ``entries`` (:class:`OccluderEntry`) as a ``.usda`` layer, atomically.

    ``layer_data`` goes into the layer's ``customLayerData["sgbake"]`` with sgbake's version.
    Returns the path.
    """
    from sgbake.errors import EnvironmentError_

    try:
        import sgbake.usd  # noqa: F401  (register the schemas before the first stage)
    except EnvironmentError_:
        pass  # the attributes are authored explicitly; the plug-in only adds their fallbacks
    from pxr import Sdf, Usd, UsdGeom, Vt

    from sgbake import FORMAT_VERSION, __version__
    from sgbake.usd.layer import relative_asset

    path = Path(path)
    stage = Usd.Stage.CreateInMemory()
    root = UsdGeom.Scope.Define(stage, ROOT).GetPrim()
    stage.SetDefaultPrim(root)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    for entry, prim_name in zip(entries, _prim_names([e.name for e in entries])):
        prim = UsdGeom.Xform.Define(stage, f"{ROOT}/{prim_name}").GetPrim()
        prim.AddAppliedSchema(SCHEMA)
        fit = entry.spheres
        spheres = np.asarray(fit.spheres, np.float64).reshape(-1, 4)
        values = [
            ("spheres", Sdf.ValueTypeNames.Float4Array,
             Vt.Vec4fArray.FromNumpy(np.ascontiguousarray(spheres, np.float32))),
            ("count", Sdf.ValueTypeNames.Int, int(spheres.shape[0])),
            ("method", Sdf.ValueTypeNames.Token, str(fit.method)),
            ("fitError", Sdf.ValueTypeNames.Float, float(fit.report.get("visibility_error_mean", np.nan))),
            ("fitErrorP95", Sdf.ValueTypeNames.Float, float(fit.report.get("visibility_error_p95", np.nan))),
            ("source", Sdf.ValueTypeNames.Asset, Sdf.AssetPath(relative_asset(entry.source, path))),
        ]
        for name, type_name, value in values:
            full = f"sgbake:occluder:{name}"
            attr = prim.CreateAttribute(full, type_name, custom=False,
                                        variability=_variability(full, Sdf))
            attr.Set(value)
        prim.CreateAttribute(VERSION, Sdf.ValueTypeNames.Int, custom=False,
                             variability=Sdf.VariabilityUniform).Set(int(FORMAT_VERSION))
    layer = stage.GetRootLayer()
    layer.customLayerData = {"sgbake": dict(layer_data or {}, formatVersion=FORMAT_VERSION,
                                            version=__version__)}
    layer.comment = "Written by sgbake spheres: sphere sets standing in for meshes as occluders."
    write_text(path, layer.ExportToString())
    return path
