"""Mesh loading and cleaning: real files through pymeshlab and real USD stages through usd-core."""

from __future__ import annotations

import numpy as np
import pytest

from sgbake.errors import InputError
from sgbake.io.meshes import Mesh, clean_mesh, load_mesh, mesh_from_usd, vertex_normals, write_mesh
from sgbake.scene.procedural import box_between, grid_plane, icosphere


def _ply_text(path, vertices, faces):
    lines = ["ply", "format ascii 1.0", f"element vertex {len(vertices)}", "property float x",
             "property float y", "property float z", f"element face {len(faces)}",
             "property list uchar int vertex_indices", "end_header"]
    lines += [" ".join(str(c) for c in v) for v in vertices]
    lines += ["3 " + " ".join(str(i) for i in f) for f in faces]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("suffix", [".ply", ".obj"])
def test_write_then_load_round_trip(tmp_path, suffix):
    mesh = grid_plane(2.0, 4)
    path = write_mesh(mesh, tmp_path / f"plane{suffix}")
    back = load_mesh(path)
    # float32 storage in the file: 1e-6 relative
    assert back.face_count == mesh.face_count
    assert back.uvs is not None
    key = lambda m: np.round(m.positions[m.faces].reshape(-1, 3), 5)  # noqa: E731
    np.testing.assert_allclose(np.sort(key(back), axis=0), np.sort(key(mesh), axis=0), atol=1e-6)
    np.testing.assert_allclose(back.normals, np.tile([0.0, 1.0, 0.0], (back.vertex_count, 1)), atol=1e-6)


def test_clean_merges_and_drops_degenerate_faces():
    # a box with flat-face vertices: 8 corners appear 3 times each, edge midpoints twice
    mesh = box_between(divisions=1)
    faces = np.concatenate([mesh.faces, [[0, 0, 1], [2, 2, 2]]])  # two degenerate faces
    dirty = Mesh(mesh.positions, faces, mesh.normals, None, name="b", source="b")
    clean, report = clean_mesh(dirty)
    assert report["merged_vertices"] == 24 - 8
    assert report["degenerate_faces"] == 2
    assert clean.vertex_count == 8 and clean.face_count == 12
    # area-weighted normals, reference by a plain loop over the triangles around each corner
    expected = np.zeros((8, 3))
    for a, b, c in clean.faces:
        p = clean.positions
        expected[[a, b, c]] += np.cross(p[b] - p[a], p[c] - p[a])
    expected /= np.linalg.norm(expected, axis=1, keepdims=True)
    np.testing.assert_allclose(clean.normals, expected, atol=1e-12)
    # and every corner normal points outwards, into the corner's own octant
    outward = np.sign(clean.positions - clean.positions.mean(axis=0))
    assert (np.sign(clean.normals) == outward).all()


def test_clean_keeps_uv_seams_split():
    mesh = grid_plane(1.0, 2)
    uv = mesh.uvs.copy()
    doubled = Mesh(np.concatenate([mesh.positions, mesh.positions]),
                   np.concatenate([mesh.faces, mesh.faces[:1] + mesh.vertex_count]),
                   np.concatenate([mesh.normals, mesh.normals]), np.concatenate([uv, uv + 0.5]))
    clean, report = clean_mesh(doubled)
    # the copies carry other UVs, so they must not merge; the unreferenced ones are dropped
    assert report["merged_vertices"] == 0
    assert clean.vertex_count == mesh.vertex_count + 3


def test_nan_coordinates_are_one_line_errors(tmp_path):
    # ASCII "nan": pymeshlab stops reading there; the header count catches it
    path = _ply_text(tmp_path / "nan.ply", [(0, 0, 0), (1, 0, 0), ("nan", 1, 0)], [(0, 1, 2)])
    with pytest.raises(InputError) as info:
        load_mesh(path)
    assert str(path) in str(info.value) and "NaN" in str(info.value)
    assert "\n" not in str(info.value)
    # binary NaN is read as a number: the coordinate check catches it
    mesh = grid_plane(1.0, 2)
    mesh.positions[4, 1] = np.nan
    binary = tmp_path / "nan_bin.ply"
    write_mesh(mesh, binary)
    with pytest.raises(InputError, match="NaN") as info:
        load_mesh(binary)
    assert str(binary) in str(info.value)


def test_faces_out_of_range(tmp_path):
    path = _ply_text(tmp_path / "range.ply", [(0, 0, 0), (1, 0, 0), (0, 1, 0)], [(0, 1, 7)])
    with pytest.raises(InputError) as info:
        load_mesh(path)
    assert str(path) in str(info.value)


def test_empty_mesh(tmp_path):
    path = _ply_text(tmp_path / "empty.ply", [(0, 0, 0), (1, 0, 0), (0, 1, 0)], [])
    with pytest.raises(InputError, match="no faces"):
        load_mesh(path)
    with pytest.raises(InputError, match="not found"):
        load_mesh(tmp_path / "missing.obj")


def _usd_quad_stage(path):
    from pxr import Gf, Usd, UsdGeom, Vt

    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    xf = UsdGeom.Xform.Define(stage, "/World")
    xf.AddTranslateOp().Set(Gf.Vec3d(1.0, 2.0, 3.0))
    xf.AddRotateYOp().Set(90.0)
    xf.AddScaleOp().Set(Gf.Vec3f(2.0, 1.0, 1.0))
    mesh = UsdGeom.Mesh.Define(stage, "/World/Quad")
    mesh.CreatePointsAttr([(0, 0, 0), (1, 0, 0), (1, 0, -1), (0, 0, -1), (2, 0, 0), (2, 0, -1)])
    mesh.CreateFaceVertexCountsAttr([4, 4])
    mesh.CreateFaceVertexIndicesAttr([0, 1, 2, 3, 1, 4, 5, 2])
    st = UsdGeom.PrimvarsAPI(mesh).CreatePrimvar("st", Vt.Vec2fArray.__name__ and
                                                  __import__("pxr").Sdf.ValueTypeNames.TexCoord2fArray,
                                                  UsdGeom.Tokens.faceVarying)
    # the second quad's UVs start over: vertices 1 and 2 get two UVs each (a seam)
    st.Set([(0, 0), (0.5, 0), (0.5, 1), (0, 1), (0, 0), (1, 0), (1, 1), (0, 1)])
    other = UsdGeom.Mesh.Define(stage, "/Other")
    other.CreatePointsAttr([(0, 0, 0), (1, 0, 0), (0, 1, 0)])
    other.CreateFaceVertexCountsAttr([3])
    other.CreateFaceVertexIndicesAttr([0, 1, 2])
    stage.Save()
    return stage


def test_usd_mesh_world_transform_and_uv_seams(tmp_path):
    from pxr import Gf, Usd, UsdGeom

    stage = _usd_quad_stage(tmp_path / "quad.usda")
    prim = stage.GetPrimAtPath("/World/Quad")
    mesh = mesh_from_usd(prim)
    assert mesh.face_count == 4  # two quads, fan-triangulated
    # independent reference: Gf transforms each point (USD row-vector convention)
    m = UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(Usd.TimeCode.Default())
    pts = [m.Transform(Gf.Vec3d(*p)) for p in prim.GetAttribute("points").Get()]
    world = np.array([[p[0], p[1], p[2]] for p in pts])
    for v in range(mesh.vertex_count):
        assert np.min(np.linalg.norm(world - mesh.positions[v], axis=1)) < 1e-9
    # the seam splits vertices 1 and 2 into two copies each: 6 + 2
    assert mesh.vertex_count == 8 and mesh.uvs is not None
    # the quad lies in the local XZ plane facing +Y (counter-clockwise from above): rotate/scale
    # keep +Y, so the computed normals are +Y
    np.testing.assert_allclose(mesh.normals, np.tile([0, 1.0, 0], (8, 1)), atol=1e-12)


def test_usd_file_merges_all_meshes(tmp_path):
    _usd_quad_stage(tmp_path / "quad.usda")
    mesh = load_mesh(tmp_path / "quad.usda")
    assert mesh.face_count == 5


def test_usd_nan_points(tmp_path):
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.CreateNew(str(tmp_path / "nan.usda"))
    mesh = UsdGeom.Mesh.Define(stage, "/M")
    mesh.CreatePointsAttr([(0, 0, 0), (1, 0, 0), (float("nan"), 1, 0)])
    mesh.CreateFaceVertexCountsAttr([3])
    mesh.CreateFaceVertexIndicesAttr([0, 1, 2])
    stage.Save()
    with pytest.raises(InputError, match="NaN"):
        load_mesh(tmp_path / "nan.usda")


def test_vertex_normals_of_sphere_are_radial():
    # reference: the exact sphere normal p/|p|; a subdivision-3 icosphere's area-weighted normals
    # are within 0.011 of it (measured; facets about 0.07 rad, uneven around the 12 valence-5
    # vertices), so 0.015
    s = icosphere(3)
    n = vertex_normals(s.positions, s.faces)
    np.testing.assert_allclose(n, s.positions / np.linalg.norm(s.positions, axis=1, keepdims=True), atol=0.015)


def test_bunny(shared_data):
    path = shared_data / "meshes" / "bun_zipper.ply"
    if not path.exists():
        pytest.skip("bunny absent")
    mesh = load_mesh(path)
    clean, report = clean_mesh(mesh)
    assert mesh.vertex_count == 35947 and mesh.face_count == 69451
    assert report["unreferenced_vertices"] == 1113 and clean.vertex_count == 34834
    assert np.isfinite(clean.normals).all()


@pytest.mark.parametrize("scale", [(3.0, 1.0, 0.5), (-2.0, 1.0, 1.0)])
def test_usd_authored_normals_follow_the_inverse_transpose(tmp_path, scale):
    # (-2, 1, 1) mirrors: the winding flips so the triangles stay counter-clockwise
    from pxr import Gf, Usd, UsdGeom

    stage = Usd.Stage.CreateNew(str(tmp_path / "n.usda"))
    xf = UsdGeom.Xform.Define(stage, "/X")
    xf.AddRotateXOp().Set(30.0)
    xf.AddScaleOp().Set(Gf.Vec3f(*scale))  # non-uniform: normals are not transformed points
    mesh = UsdGeom.Mesh.Define(stage, "/X/Tilted")
    pts = [(0, 0, 0), (1, 1, 0), (1, 1, -1), (0, 0, -1)]  # a plane tilted 45 degrees about Z
    mesh.CreatePointsAttr(pts)
    mesh.CreateFaceVertexCountsAttr([4])
    mesh.CreateFaceVertexIndicesAttr([0, 1, 2, 3])
    n = np.array([-1.0, 1.0, 0.0]) / np.sqrt(2.0)
    mesh.CreateNormalsAttr([tuple(n)] * 4)
    mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
    stage.Save()
    out = mesh_from_usd(stage.GetPrimAtPath("/X/Tilted"))
    assert out.normals_from_source
    # independent reference: the geometric normal of the transformed triangle
    p = out.positions
    f = out.faces[0]
    g = np.cross(p[f[1]] - p[f[0]], p[f[2]] - p[f[0]])
    g /= np.linalg.norm(g)
    np.testing.assert_allclose(out.normals, np.tile(g, (4, 1)), atol=1e-9)
