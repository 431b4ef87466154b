"""Normals of USD meshes as a renderer takes them (sgbake.io.meshes.mesh_from_usd)."""

from __future__ import annotations

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, Vt

from sgbake.io.meshes import mesh_from_usd


def _stage():
    return Usd.Stage.CreateInMemory()


def test_authored_normals_survive_a_point_no_face_uses():
    # an OBJ converted as written: its point list holds a point no face references
    stage = _stage()
    mesh = UsdGeom.Mesh.Define(stage, "/M")
    mesh.CreatePointsAttr([(0, 0, 0), (1, 0, 0), (1, 0, 1), (0, 0, 1), (5, 5, 5)])
    mesh.CreateFaceVertexCountsAttr([4])
    mesh.CreateFaceVertexIndicesAttr([0, 3, 2, 1])
    pv = UsdGeom.PrimvarsAPI(mesh).CreatePrimvar("normals", Sdf.ValueTypeNames.Normal3fArray,
                                                UsdGeom.Tokens.vertex)
    # authored normals tilted off the face's, so keeping them is visible
    tilted = [(0.0, 0.8, 0.6)] * 4 + [(1.0, 0.0, 0.0)]
    pv.Set(Vt.Vec3fArray([Gf.Vec3f(*n) for n in tilted]))
    m = mesh_from_usd(mesh.GetPrim())
    assert m.normals_from_source
    np.testing.assert_allclose(m.normals[:4], np.tile([0.0, 0.8, 0.6], (4, 1)), atol=1e-6)
    assert np.isfinite(m.normals).all()


def test_computed_normals_are_smooth_across_a_uv_seam_and_creased_at_split_points():
    stage = _stage()
    mesh = UsdGeom.Mesh.Define(stage, "/M")
    # two faces folded 90 degrees about the shared edge (points 1, 2), plus a third face that
    # touches point 1's position with its own point 4 (coincident, not shared)
    mesh.CreatePointsAttr([(0, 0, 0), (1, 0, 0), (1, 0, 1), (1, 1, 0), (1, 0, 0), (2, 0, 0), (2, 0, -1)])
    mesh.CreateFaceVertexCountsAttr([3, 3, 3])
    mesh.CreateFaceVertexIndicesAttr([0, 2, 1, 1, 2, 3, 4, 5, 6])
    st = UsdGeom.PrimvarsAPI(mesh).CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray,
                                                UsdGeom.Tokens.faceVarying)
    # a seam along the shared edge: the two faces give points 1 and 2 different st
    st.Set(Vt.Vec2fArray([(0, 0), (1, 1), (1, 0), (0.5, 0), (0.5, 1), (0, 0),
                          (0, 0), (1, 0), (1, 1)]))
    m = mesh_from_usd(mesh.GetPrim())
    assert not m.normals_from_source
    pos = np.asarray(m.positions)
    at_edge = np.nonzero(np.all(np.isclose(pos, [1, 0, 1]), axis=1))[0]
    assert len(at_edge) == 2  # split by the seam
    np.testing.assert_allclose(m.normals[at_edge[0]], m.normals[at_edge[1]], atol=1e-12)
    # point 4 coincides with point 1 but is its own point: its normal is its own face's (+Y up to
    # sign), not averaged with the folded pair's
    own = np.nonzero(np.all(np.isclose(pos, [2, 0, -1]), axis=1))[0][0]
    corner = [k for k in np.nonzero(np.all(np.isclose(pos, [1, 0, 0]), axis=1))[0]
              if np.allclose(np.abs(m.normals[k]), np.abs(m.normals[own]), atol=1e-9)]
    assert len(corner) == 1
