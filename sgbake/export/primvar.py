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


def _fan_corners(counts, flip: bool) -> np.ndarray:
    """Face-vertex entries ``(T, 3)`` of each polygon's fan from its first corner (the rule of
    :func:`sgbake.io.meshes.mesh_from_usd` and of the bake's lightmap primvar), reversed when the
    winding flips."""
    counts = np.asarray(counts, np.int64)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    rows = [np.stack([np.full(n - 2, s), s + np.arange(1, n - 1), s + np.arange(2, n)], axis=1)
            for s, n in zip(starts, counts) if n >= 3]
    corners = np.concatenate(rows) if rows else np.zeros((0, 3), np.int64)
    return corners[:, ::-1].copy() if flip else corners


def mesh_corners(prim, time, triangles: int):
    """``(points (3 T,), lightmap (3 T, 2) or None)`` at each corner of the ``triangles``
    triangles :func:`sgbake.scene.read.read_scene` gives for a ``UsdGeom.Mesh`` prim: the USD
    point it came from (the vertex domain's SSDF sample) and its ``primvars:sgbake:st`` value
    (None without the primvar); for an implicit gprim (:mod:`sgbake.scene.gprims`) the vertex of
    sgbake's tessellation and the lightmap UV its texel SSDF's samples file holds
    (:func:`_gprim_corners`); ``(None, None)`` where the prim is neither (a PointInstancer
    instance) or its triangles are not these. The viewer's geometry and ``sgbake render`` read
    the lightmap through this one function."""
    from pxr import Usd, UsdGeom

    from sgbake.scene.gprims import is_supported

    mesh = UsdGeom.Mesh(prim) if prim and prim.IsValid() else None
    if not mesh:
        return _gprim_corners(prim, time, triangles) if prim and prim.IsValid() and is_supported(prim) else (None, None)
    when = Usd.TimeCode.Default() if time is None else Usd.TimeCode(time)
    counts = mesh.GetFaceVertexCountsAttr().Get(when)
    indices = np.asarray(mesh.GetFaceVertexIndicesAttr().Get(when), np.int64)
    xf = np.array(UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(when), np.float64)
    flip = (np.linalg.det(xf[:3, :3]) < 0.0) != (mesh.GetOrientationAttr().Get(when) == UsdGeom.Tokens.leftHanded)
    corners = _fan_corners(counts, flip)
    if len(corners) != triangles:
        return None, None
    lightmap = None
    primvar = UsdGeom.PrimvarsAPI(prim).GetPrimvar("sgbake:st")
    if primvar and primvar.HasValue():
        flat = primvar.ComputeFlattened(when)
        if flat is not None and len(flat) == len(indices):
            lightmap = np.asarray(flat, np.float32).reshape(-1, 2)[corners.reshape(-1)]
    return indices[corners.reshape(-1)].astype(np.int32), lightmap


def _gprim_corners(prim, time, triangles: int):
    """``mesh_corners`` of an implicit gprim: a gprim has no face-vertices to carry the lightmap
    primvar, so its UVs stay in the samples file of its texel SSDF (``uvs[uv_faces]``, its region
    of a shared atlas), in the triangle order of sgbake's tessellation, which the bake and both
    renderers read alike (the winding reversed under a mirroring transform, as
    :func:`sgbake.scene.animation.moved_mesh` does). An engine that tessellates the gprim its own
    way cannot use them (docs/engine-output.md)."""
    from pxr import Usd, UsdGeom

    from sgbake.errors import SgbakeError
    from sgbake.scene.gprims import gprim_mesh
    from sgbake.usd import _spec
    from sgbake.usd.assets import load_npz
    from sgbake.visibility.texel import region_extras

    when = Usd.TimeCode.Default() if time is None else Usd.TimeCode(time)
    faces = np.asarray(gprim_mesh(prim, time).faces, np.int64)
    xf = np.array(UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(when), np.float64)
    if np.linalg.det(xf[:3, :3]) < 0.0:
        faces = faces[:, ::-1]
    if len(faces) != triangles:
        return None, None
    lightmap = None
    samples = prim.GetAttribute(_spec.VISIBILITY_SAMPLES_FILE).Get()
    if prim.GetAttribute(_spec.VISIBILITY_DOMAIN).Get() == "texel" and samples is not None and samples.resolvedPath:
        region = prim.GetAttribute(_spec.VISIBILITY_REGION).Get()
        try:
            extras = region_extras(load_npz(samples.resolvedPath), region)
        except SgbakeError:
            extras = {}
        uv_faces = np.asarray(extras.get("uv_faces", np.zeros((0, 3))), np.int64)
        if len(uv_faces) == triangles:
            lightmap = np.asarray(extras["uvs"], np.float32)[uv_faces].reshape(-1, 2)
    return faces.reshape(-1).astype(np.int32), lightmap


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


__all__ = ["lightmap_primvar", "mesh_corners", "author", "attribute_spec", "NAME", "ATTRIBUTE"]
