"""The texel domain's lightmap UVs as a USD primvar on the mesh, ``primvars:sgbake:st``.

An indexed ``texCoord2f[]`` primvar with ``faceVarying`` interpolation: its values are the SSDF
sidecar's lightmap vertices (``uvs``), its ``indices`` give one of them per face-vertex of the
mesh's own ``faceVertexIndices``, so every DCC and engine that reads primvars gets the lightmap
without sgbake's sidecar (USD, "UsdGeomPrimvar": indexed primvars and faceVarying
interpolation). The bake triangulates polygons as fans from their first corner
(:func:`sgbake.io.meshes.mesh_from_usd`), and lightmap triangle ``f`` is the bake's triangle
``f``; a face-vertex that two triangles of one polygon share must get one UV, so a polygon whose
triangles the unwrapper put into different charts cannot be written: the mesh then has no
primvar and the manifest says why.
"""

from __future__ import annotations

import numpy as np

from sgbake.usd._spec import LIGHTMAP_PRIMVAR as ATTRIBUTE

NAME = ATTRIBUTE.removeprefix("primvars:")


def lightmap_primvar(prim, extras):
    """``(values (V, 2) float32, indices (N,) int32, None)`` of the primvar on ``prim`` (a
    ``UsdGeom.Mesh``) from a texel SSDF's sidecar ``extras`` (``uvs``, ``uv_faces``,
    ``uv_vertex``), or ``(None, None, reason)`` when the lightmap cannot be a faceVarying primvar
    of this mesh."""
    from pxr import UsdGeom

    from sgbake.io.meshes import _fan_triangulate, mesh_from_usd  # the bake's own triangulation

    if not prim.IsA(UsdGeom.Mesh):
        return None, None, "not a UsdGeom.Mesh (an implicit gprim has no face-vertices)"
    mesh = UsdGeom.Mesh(prim)
    counts = np.asarray(mesh.GetFaceVertexCountsAttr().Get(), np.int64)
    indices = np.asarray(mesh.GetFaceVertexIndicesAttr().Get(), np.int64)
    _, corners = _fan_triangulate(counts, indices, str(prim.GetPath()))
    uv_faces = np.asarray(extras["uv_faces"], np.int64)
    uv_vertex = np.asarray(extras["uv_vertex"], np.int64)
    uvs = np.asarray(extras["uvs"], np.float32)
    local = mesh_from_usd(prim, local=True).faces
    if uv_faces.shape != corners.shape or local.shape != corners.shape:
        return None, None, f"the lightmap has {len(uv_faces)} triangles, the mesh {len(corners)} (stale asset)"
    baked = uv_vertex[uv_faces]
    # the local reading reverses triangles of a leftHanded mesh; the bake's (world) reading also
    # reverses them under a mirroring transform: match each triangle to the local order or its reverse
    left = mesh.GetOrientationAttr().Get() == UsdGeom.Tokens.leftHanded
    slots = corners[:, ::-1] if left else corners
    same = np.all(baked == local, axis=1)
    flipped = np.all(baked == local[:, ::-1], axis=1)
    if not np.all(same | flipped):
        return None, None, "the lightmap's triangles do not match the mesh's (stale asset)"
    slots = np.where(same[:, None], slots, slots[:, ::-1])
    index = np.zeros(indices.size, np.int64)
    index[slots.reshape(-1)] = uv_faces.reshape(-1)
    if not np.array_equal(uvs[index[slots]], uvs[uv_faces]):
        return None, None, "a polygon's triangles lie in different lightmap charts (triangulate the mesh)"
    return uvs, index.astype(np.int32), None


def author(layer, prim_path: str, values, indices):
    """Author the primvar on ``prim_path``'s spec in the Sdf ``layer`` (an over is created)."""
    from pxr import Sdf, UsdGeom, Vt

    spec = layer.GetPrimAtPath(prim_path) or Sdf.CreatePrimInLayer(layer, Sdf.Path(prim_path))
    attr = attribute_spec(spec, ATTRIBUTE, Sdf.ValueTypeNames.TexCoord2fArray)
    attr.SetInfo("interpolation", UsdGeom.Tokens.faceVarying)
    attr.default = Vt.Vec2fArray.FromNumpy(np.ascontiguousarray(values, np.float32))
    idx = attribute_spec(spec, ATTRIBUTE + ":indices", Sdf.ValueTypeNames.IntArray)
    idx.default = Vt.IntArray.FromNumpy(np.ascontiguousarray(indices, np.int32))


def attribute_spec(spec, name, type_name, uniform: bool = False):
    """The attribute ``name`` of the prim ``spec``: the one already there (a layer exported
    again), else a new one."""
    from pxr import Sdf

    existing = spec.attributes.get(name)
    if existing is not None:
        return existing
    return Sdf.AttributeSpec(spec, name, type_name, Sdf.VariabilityUniform if uniform else Sdf.VariabilityVarying)


__all__ = ["lightmap_primvar", "author", "attribute_spec", "NAME", "ATTRIBUTE"]
