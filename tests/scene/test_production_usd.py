"""Production USD in (issue #26): the reader draws what a renderer asked for the render purpose
draws (instance proxies, PointInstancer instances, implicit gprims) and lists everything else.

The instance bounds are checked against USD's own ``UsdGeom.BBoxCache`` (which evaluates
instance proxies and PointInstancer instances itself), the drawn set against
``UsdGeom.Imageable.ComputeVisibility`` / ``ComputePurpose``.
"""

from __future__ import annotations

import numpy as np
import pytest

from sgbake.errors import InputError
from sgbake.scene.read import read_scene

from .production_scene import SCATTER_POSITIONS, write_production_scene


@pytest.fixture(scope="module")
def production(tmp_path_factory):
    return write_production_scene(tmp_path_factory.mktemp("production"), floor_divisions=8, map_width=32)


def _world_bounds(prim, instance=None):
    from pxr import Usd, UsdGeom

    cache = UsdGeom.BBoxCache(Usd.TimeCode.Default(), [UsdGeom.Tokens.default_, UsdGeom.Tokens.render],
                              useExtentsHint=False)
    if instance is None:
        box = cache.ComputeWorldBound(prim)
    else:
        box = cache.ComputePointInstanceWorldBound(UsdGeom.PointInstancer(prim), instance)
    r = box.ComputeAlignedRange()
    return np.array(r.GetMin()), np.array(r.GetMax())


def test_instances_gprims_and_skipped_prims(production):
    from pxr import Usd

    scene = read_scene(production)
    stage = Usd.Stage.Open(str(production))
    by_path = {m.path: m for m in scene.meshes}
    props = ["/World/Props/InstA/Geo/Box", "/World/Props/InstB/Geo/Box"]
    scatter = [f"/World/Scatter/instance_{i}/Pebble" for i in range(3)]
    assert sorted(by_path) == sorted(["/World/Geometry/Floor", "/World/Roof", "/World/Smooth"] + props + scatter)
    # one prototype key per prototype mesh, shared by its instances; none on ordinary prims
    assert len({by_path[p].prototype for p in props}) == 1 and by_path[props[0]].prototype
    assert {by_path[p].prototype for p in scatter} == {"/World/Scatter/Prototypes/Pebble"}
    assert by_path["/World/Roof"].prototype == by_path["/World/Geometry/Floor"].prototype == ""
    # bounds of every instance and of the roof against USD's own bounding boxes
    for p in props + ["/World/Roof"]:
        lo, hi = _world_bounds(stage.GetPrimAtPath(p))
        np.testing.assert_allclose(by_path[p].mesh.bounds(), (lo, hi), atol=1e-6)
    for i, p in enumerate(scatter):
        lo, hi = _world_bounds(stage.GetPrimAtPath("/World/Scatter"), i)
        np.testing.assert_allclose(by_path[p].mesh.bounds(), (lo, hi), atol=1e-5)
        # the instance is its rest mesh (prototype frame) through to_world
        rest = by_path[p].rest.positions
        np.testing.assert_allclose(rest @ by_path[p].to_world[:3, :3].T + by_path[p].to_world[:3, 3],
                                   by_path[p].mesh.positions, atol=1e-12)
        np.testing.assert_allclose(by_path[p].to_world[:3, 3], SCATTER_POSITIONS[i], atol=1e-6)
    # materials bound inside the referenced prototype resolve on the instance proxies
    red = scene.materials[by_path[props[1]].material]
    np.testing.assert_allclose(red.diffuse_color, (0.7, 0.15, 0.1), atol=1e-6)
    assert scene.materials[by_path[scatter[0]].material].path == "/World/Scatter/Prototypes/Blue"
    reasons = dict(scene.skipped)
    assert set(reasons) == {"/World/Guide", "/World/Hair", "/World/Hidden", "/World/Off", "/World/Scatter"}
    assert reasons["/World/Guide"].startswith("purpose guide")
    assert "BasisCurves" in reasons["/World/Hair"]
    assert reasons["/World/Hidden"].startswith("invisible") and reasons["/World/Off"].startswith("inactive")
    assert reasons["/World/Scatter"].startswith("1 of 4 instances hidden")


def test_drawn_set_matches_usd_visibility_and_purpose(tmp_path):
    """Nested purposes and visibilities: a mesh is read exactly when USD computes it visible with
    the default or render purpose (a purpose authored on the prim wins over its parent's)."""
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.CreateNew(str(tmp_path / "p.usda"))
    cases = {"render": None, "guide": None, "proxy": None, "default": None}
    for parent in ("default", "render", "guide", "proxy"):
        for vis in ("inherited", "invisible"):
            group = UsdGeom.Xform.Define(stage, f"/W/{parent}_{vis}")
            group.CreatePurposeAttr(parent)
            group.CreateVisibilityAttr(vis)
            for child in cases:
                for child_vis in ("inherited", "invisible"):
                    mesh = UsdGeom.Mesh.Define(stage, f"/W/{parent}_{vis}/{child}_{child_vis}")
                    mesh.CreatePointsAttr([(0, 0, 0), (1, 0, 0), (0, 1, 0)])
                    mesh.CreateFaceVertexCountsAttr([3])
                    mesh.CreateFaceVertexIndicesAttr([0, 1, 2])
                    mesh.CreatePurposeAttr(child)
                    mesh.CreateVisibilityAttr(child_vis)
    stage.GetRootLayer().Save()
    drawn = {m.path for m in read_scene(tmp_path / "p.usda").meshes}
    expected = set()
    for prim in stage.Traverse():
        if prim.IsA(UsdGeom.Mesh):
            img = UsdGeom.Imageable(prim)
            if (img.ComputeVisibility() != UsdGeom.Tokens.invisible
                    and img.ComputePurpose() in (UsdGeom.Tokens.default_, UsdGeom.Tokens.render)):
                expected.add(str(prim.GetPath()))
    assert drawn == expected and len(expected) == 8  # the default and render children of the visible groups
    assert not {p for p, _ in read_scene(tmp_path / "p.usda").skipped} & drawn


def test_bad_point_instancer_is_an_input_error(tmp_path):
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.CreateNew(str(tmp_path / "bad.usda"))
    pi = UsdGeom.PointInstancer.Define(stage, "/W/PI")
    UsdGeom.Cube.Define(stage, "/W/PI/Protos/C")
    pi.CreatePrototypesRel().AddTarget("/W/PI/Protos/C")
    pi.CreateProtoIndicesAttr([0, 1])
    pi.CreatePositionsAttr([(0, 0, 0), (1, 0, 0)])
    stage.GetRootLayer().Save()
    with pytest.raises(InputError, match="protoIndices reach 1, out of range for 1 prototypes"):
        read_scene(tmp_path / "bad.usda")
    pi.CreateProtoIndicesAttr([0, 0, 0])
    stage.GetRootLayer().Save()
    with pytest.raises(InputError, match="instance arrays disagree"):
        read_scene(tmp_path / "bad.usda")


def test_subdivision_listing(tmp_path):
    """Meshes a subdivision renderer would round are listed once each (per prototype); triangle
    meshes at the catmullClark fallback and meshes marked none are not."""
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.CreateNew(str(tmp_path / "s.usda"))
    quad = ([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)], [4], [0, 1, 2, 3])
    tri = ([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [3], [0, 1, 2])
    cases = {"QuadFallback": (quad, None), "QuadNone": (quad, "none"), "QuadBilinear": (quad, "bilinear"),
             "TriFallback": (tri, None), "TriCatmull": (tri, "catmullClark"), "TriLoop": (tri, "loop")}
    for name, ((points, counts, indices), scheme) in cases.items():
        mesh = UsdGeom.Mesh.Define(stage, f"/W/{name}")
        mesh.CreatePointsAttr(points)
        mesh.CreateFaceVertexCountsAttr(counts)
        mesh.CreateFaceVertexIndicesAttr(indices)
        if scheme:
            mesh.CreateSubdivisionSchemeAttr(scheme)
    pi = UsdGeom.PointInstancer.Define(stage, "/W/PI")
    pi.CreatePrototypesRel().AddTarget("/W/QuadFallback")  # drawn where it sits and twice here
    pi.CreateProtoIndicesAttr([0, 0])
    pi.CreatePositionsAttr([(0, 0, 2), (0, 0, 4)])
    stage.GetRootLayer().Save()
    notes = dict(read_scene(tmp_path / "s.usda").subdivision)
    assert set(notes) == {"/W/QuadFallback", "/W/QuadBilinear", "/W/TriLoop", "/W/PI/instance_0/QuadFallback"}
    assert notes["/W/QuadFallback"] == ("subdivisionScheme catmullClark (USD's fallback) on 1 of 1 faces with "
                                        "more than 3 corners: baked as its cage, not the limit surface")
    assert notes["/W/TriLoop"].startswith("subdivisionScheme loop (authored) on 1 triangles")


def test_guide_point_instancer_draws_neither_instances_nor_prototypes(tmp_path):
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.CreateNew(str(tmp_path / "g.usda"))
    pi = UsdGeom.PointInstancer.Define(stage, "/W/PI")
    pi.CreatePurposeAttr("guide")
    UsdGeom.Cube.Define(stage, "/W/PI/Protos/C").CreatePurposeAttr("render")
    pi.CreatePrototypesRel().AddTarget("/W/PI/Protos/C")
    pi.CreateProtoIndicesAttr([0])
    pi.CreatePositionsAttr([(0, 0, 0)])
    stage.GetRootLayer().Save()
    scene = read_scene(tmp_path / "g.usda")
    assert scene.meshes == [] and [p for p, _ in scene.skipped] == ["/W/PI"]


def test_payloads_and_variant_selections_as_composed(tmp_path):
    from pxr import Usd, UsdGeom

    from .production_scene import write_prop

    write_prop(tmp_path / "prop.usda")
    stage = Usd.Stage.CreateNew(str(tmp_path / "v.usda"))
    holder = UsdGeom.Xform.Define(stage, "/W/Payloaded").GetPrim()
    holder.GetPayloads().AddPayload("./prop.usda")
    choice = UsdGeom.Xform.Define(stage, "/W/Choice").GetPrim()
    variants = choice.GetVariantSets().AddVariantSet("shape")
    for name in ("ball", "block"):
        variants.AddVariant(name)
        variants.SetVariantSelection(name)
        with variants.GetVariantEditContext():
            (UsdGeom.Sphere if name == "ball" else UsdGeom.Cube).Define(stage, f"/W/Choice/{name.title()}")
    variants.SetVariantSelection("block")
    stage.GetRootLayer().Save()
    paths = [m.path for m in read_scene(tmp_path / "v.usda").meshes]
    assert paths == ["/W/Payloaded/Geo/Box", "/W/Choice/Block"]
