"""Implicit gprims tessellated (sgbake.scene.gprims) against the analytic shapes.

The tessellation is inscribed in a convex shape and contains the shape shrunk by the stated
radial error, so its area and volume lie between the two analytic values (area and volume grow
with inclusion for convex bodies); normals are compared with the analytic normals at the
vertices, the winding with the outward direction of every facet.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sgbake.errors import InputError
from sgbake.scene import gprims

AXES = {"X": 0, "Y": 1, "Z": 2}


_STAGES = []  # in-memory stages outlive the prims the tests hold


def _stage():
    from pxr import Usd

    _STAGES.append(Usd.Stage.CreateInMemory())
    del _STAGES[:-4]
    return _STAGES[-1]


def _define(kind, **attrs):
    from pxr import UsdGeom

    stage = _stage()
    prim = getattr(UsdGeom, kind).Define(stage, f"/{kind}").GetPrim()
    for name, value in attrs.items():
        prim.GetAttribute(name).Set(value)
    return prim


def _area_volume(mesh):
    p, f = mesh.positions, mesh.faces
    cross = np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]])
    volume = np.einsum("ij,ij->i", p[f[:, 0]], np.cross(p[f[:, 1]], p[f[:, 2]])).sum() / 6.0
    return 0.5 * np.linalg.norm(cross, axis=1).sum(), volume, cross


def _exact(kind, r=0.0, h=0.0, size=0.0):
    """``(area, volume)`` of the analytic shape."""
    if kind == "Cube":
        return 6 * size ** 2, size ** 3
    if kind == "Sphere":
        return 4 * math.pi * r * r, 4 / 3 * math.pi * r ** 3
    if kind == "Cylinder":
        return 2 * math.pi * r * (r + h), math.pi * r * r * h
    if kind == "Cone":
        return math.pi * r * (r + math.hypot(r, h)), math.pi * r * r * h / 3
    return 2 * math.pi * r * h + 4 * math.pi * r * r, math.pi * r * r * (h + 4 / 3 * r)  # capsule


def _analytic_normal_error(kind, mesh, r, h, axis):
    """Largest angle (radians) between a vertex normal and the analytic normal there."""
    a = AXES[axis]
    p, n = mesh.positions, mesh.normals
    along = p[:, a]
    radial = p.copy()
    radial[:, a] = 0.0
    rho = np.linalg.norm(radial, axis=1)
    unit_radial = radial / np.where(rho > 0, rho, 1.0)[:, None]
    # on the axis (a cone's apex: one vertex per generator) the radial direction is the generator's
    n_radial = n - (n @ np.eye(3)[a])[:, None] * np.eye(3)[a]
    apex = rho <= 1e-12 * max(r, h)
    unit_radial[apex] = n_radial[apex] / np.maximum(np.linalg.norm(n_radial[apex], axis=1), 1e-300)[:, None]
    axis_v = np.eye(3)[a]
    if kind == "Sphere":
        expected = p / r
    elif kind == "Capsule":
        centre = np.clip(along, -0.5 * h, 0.5 * h)[:, None] * axis_v
        expected = (p - centre) / r
    else:
        on_cap = np.abs(np.abs(along) - 0.5 * h) < 1e-9 * max(1.0, h)
        # split vertices: a cap vertex has the axial normal (a cone's side normal points up the axis)
        side = np.abs(n @ axis_v) < 0.5 if kind == "Cylinder" else n @ axis_v > -0.5
        if kind == "Cylinder":
            expected = np.where(side[:, None], unit_radial, np.sign(along)[:, None] * axis_v)
        else:  # cone: base cap -axis, side (h radial + r axis) / slant
            slant = (h * unit_radial + r * axis_v) / math.hypot(r, h)
            expected = np.where(side[:, None], slant, -axis_v)
        assert on_cap[~side].all()
    cos = np.clip(np.sum(n * expected, axis=1), -1.0, 1.0)
    return float(np.max(np.arccos(cos)))


@settings(max_examples=40, deadline=None)
@given(kind=st.sampled_from(["Sphere", "Cylinder", "Cone", "Capsule"]),
       r=st.floats(1e-3, 1e3), ratio=st.floats(0.0, 20.0), axis=st.sampled_from("XYZ"))
def test_round_gprims_area_volume_normals(kind, r, ratio, axis):
    h = r * ratio if kind == "Capsule" else max(r * ratio, 1e-3 * r)
    attrs = {"radius": r} if kind == "Sphere" else {"radius": r, "height": h, "axis": axis}
    mesh = gprims.gprim_mesh(_define(kind, **attrs))
    assert np.isfinite(mesh.positions).all() and np.isfinite(mesh.normals).all()
    np.testing.assert_allclose(np.linalg.norm(mesh.normals, axis=1), 1.0, atol=1e-12)
    area, volume, cross = _area_volume(mesh)
    e = gprims.SPHERE_ERROR if kind in ("Sphere", "Capsule") else gprims.CHORD_ERROR
    hi = _exact(kind, r, h)
    lo = _exact(kind, r * (1 - e), h)  # the round part shrunk by the stated radial error
    assert lo[0] * (1 - 1e-9) <= area <= hi[0] * (1 + 1e-9)
    assert lo[1] * (1 - 1e-9) <= volume <= hi[1] * (1 + 1e-9)
    # every facet faces outward (the shapes are convex about the origin)
    centroid = mesh.positions[mesh.faces].mean(axis=1)
    assert (np.einsum("ij,ij->i", cross, centroid) > 0).all()
    # and agrees with its vertices' normals
    assert (np.einsum("ij,ij->i", cross, mesh.normals[mesh.faces].sum(axis=1)) > 0).all()
    if kind != "Sphere":
        assert _analytic_normal_error(kind, mesh, r, h, axis) < 1e-6  # arccos near 1: 1.5e-8 rounding
        extent = mesh.positions.max(axis=0) - mesh.positions.min(axis=0)
        length = h + 2 * r if kind == "Capsule" else h
        assert extent[AXES[axis]] == pytest.approx(length, rel=1e-12)
    else:
        assert _analytic_normal_error(kind, mesh, r, 0.0, "Z") < 1e-6
        np.testing.assert_allclose(np.linalg.norm(mesh.positions, axis=1), r, rtol=1e-12)


def test_stated_sphere_error_is_the_facets_distance():
    """SPHERE_ERROR is the sphere's measured worst facet (the plane of every triangle is at least
    r (1 - SPHERE_ERROR) from the centre, and one is within 1 % of that bound)."""
    mesh = gprims.gprim_mesh(_define("Sphere", radius=2.0))
    p, f = mesh.positions, mesh.faces
    cross = np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]])
    distance = np.einsum("ij,ij->i", cross / np.linalg.norm(cross, axis=1, keepdims=True), p[f[:, 0]])
    worst = 1.0 - distance.min() / 2.0
    assert worst <= gprims.SPHERE_ERROR * (1 + 1e-9)
    assert worst >= 0.99 * gprims.SPHERE_ERROR


@settings(max_examples=25, deadline=None)
@given(size=st.floats(1e-3, 1e3), width=st.floats(1e-3, 1e3), length=st.floats(1e-3, 1e3),
       axis=st.sampled_from("XYZ"), double=st.booleans())
def test_cube_and_plane_are_exact(size, width, length, axis, double):
    cube = gprims.gprim_mesh(_define("Cube", size=size))
    area, volume, cross = _area_volume(cube)
    assert area == pytest.approx(6 * size * size, rel=1e-12)
    assert volume == pytest.approx(size ** 3, rel=1e-12)
    centroid = cube.positions[cube.faces].mean(axis=1)
    assert (np.einsum("ij,ij->i", cross, centroid) > 0).all()
    np.testing.assert_allclose(np.abs(cube.positions).max(axis=0), 0.5 * size, rtol=1e-12)
    plane = gprims.gprim_mesh(_define("Plane", width=width, length=length, axis=axis, doubleSided=double))
    area, _, cross = _area_volume(plane)
    assert area == pytest.approx(width * length * (2 if double else 1), rel=1e-12)
    normal = np.eye(3)[AXES[axis]]
    up = plane.normals @ normal
    assert set(np.round(up, 12)) == ({1.0, -1.0} if double else {1.0})
    assert (np.einsum("ij,ij->i", cross, plane.normals[plane.faces[:, 0]]) > 0).all()
    # USD's plane: width along X (Z for axis X), length along Y (Z for axis Y)
    extent = plane.positions.max(axis=0) - plane.positions.min(axis=0)
    w_axis, l_axis = {"X": (2, 1), "Y": (0, 2), "Z": (0, 1)}[axis]
    assert extent[w_axis] == pytest.approx(width, rel=1e-12) and extent[l_axis] == pytest.approx(length, rel=1e-12)


@pytest.mark.parametrize("kind, attrs, name", [("Sphere", {"radius": 0.0}, "radius"),
                                               ("Cube", {"size": float("nan")}, "size"),
                                               ("Cylinder", {"height": -1.0}, "height"),
                                               ("Plane", {"width": float("inf")}, "width")])
def test_bad_sizes_are_input_errors(kind, attrs, name):
    with pytest.raises(InputError, match=f"{name} = .*must be a positive finite number"):
        gprims.gprim_mesh(_define(kind, **attrs))


def test_gprims_in_the_scene_carry_transform_material_and_purpose(tmp_path):
    """A scaled, rotated Cylinder reads in world space through its transform (USD's own world
    bound), with its material; a guide-purpose Sphere is skipped."""
    from pxr import Gf, Usd, UsdGeom, UsdShade

    from sgbake.scene.read import read_scene

    stage = Usd.Stage.CreateNew(str(tmp_path / "g.usda"))
    cyl = UsdGeom.Cylinder.Define(stage, "/W/Pillar")
    cyl.CreateRadiusAttr(0.25)
    cyl.CreateHeightAttr(2.0)
    cyl.CreateAxisAttr("Y")
    cyl.AddTranslateOp().Set(Gf.Vec3d(1.0, 1.0, -2.0))
    cyl.AddRotateZOp().Set(90.0)
    cyl.AddScaleOp().Set(Gf.Vec3f(1.0, 1.5, 1.0))
    mat = UsdShade.Material.Define(stage, "/W/M")
    UsdShade.MaterialBindingAPI.Apply(cyl.GetPrim()).Bind(mat)
    guide = UsdGeom.Sphere.Define(stage, "/W/Guide")
    guide.CreatePurposeAttr("guide")
    stage.GetRootLayer().Save()
    scene = read_scene(tmp_path / "g.usda")
    (item,) = scene.meshes
    assert item.path == "/W/Pillar" and item.material == "/W/M"
    # axis Y rotated 90 degrees about Z, scaled 1.5 along its axis: a 3 m pillar along -X
    lo, hi = item.mesh.bounds()
    np.testing.assert_allclose(lo, (-0.5, 0.75, -2.25), atol=1e-9)
    np.testing.assert_allclose(hi, (2.5, 1.25, -1.75), atol=1e-9)
    assert dict(scene.skipped)["/W/Guide"].startswith("purpose guide")


def _block_scene(root, as_mesh: bool):
    """A floor and a 0.6 m block resting on it (a ``UsdGeom.Cube``, or its tessellation authored as
    a ``UsdGeom.Mesh``), seen from the side: the floor shadows the block's sides."""
    from pxr import Gf, Usd, UsdGeom, UsdShade

    from sgbake.io.images import write_exr
    from sgbake.scene import procedural as proc
    from sgbake.scene.animation import moved_mesh
    from sgbake.scene.compose import MaterialSpec, MeshPart, write_scene

    root.mkdir(parents=True, exist_ok=True)
    write_exr(root / "sky.exr", proc.sky_map(64, 32, sun_direction=(0.3, 0.8, 0.5), sun_radius_degrees=8.0,
                                             sun_radiance=20.0))
    probe = Usd.Stage.CreateInMemory()
    cube = UsdGeom.Cube.Define(probe, "/Block")
    cube.CreateSizeAttr(0.6)
    cube.AddTranslateOp().Set(Gf.Vec3d(0.0, 0.3, 0.0))
    cube.AddRotateYOp().Set(20.0)
    parts = [MeshPart("Floor", proc.plane(4.0, 8), material=0)]
    if as_mesh:
        to_world = np.array(UsdGeom.Xformable(cube.GetPrim()).ComputeLocalToWorldTransform(0.0)).T
        parts.append(MeshPart("Block", moved_mesh(gprims.gprim_mesh(cube.GetPrim()), to_world), material=0))
    scene = write_scene(root / "scene.usda", env=root / "sky.exr", parts=parts,
                        materials=[MaterialSpec("diffuse", color=(0.5, 0.5, 0.5), name="Ground")],
                        camera=((1.6, 0.5, 2.2), (0.0, 0.25, 0.0)), fov_y_degrees=40.0, aspect=4 / 3)
    if not as_mesh:
        stage = Usd.Stage.Open(str(scene))
        block = UsdGeom.Cube.Define(stage, "/World/Geometry/Block")
        block.CreateSizeAttr(0.6)
        block.AddTranslateOp().Set(Gf.Vec3d(0.0, 0.3, 0.0))
        block.AddRotateYOp().Set(20.0)
        UsdShade.MaterialBindingAPI.Apply(block.GetPrim()).Bind(UsdShade.Material.Get(stage, "/World/Materials/Ground"))
        stage.GetRootLayer().Save()
    return scene


@pytest.mark.usefixtures("gl")
def test_a_gprim_receives_its_ssdf_in_the_preview(tmp_path):
    """An implicit gprim's texel SSDF reaches the preview (its UVs from the samples file: a gprim
    has no face-vertices for the lightmap primvar) and the manifest: the Cube renders as its
    tessellation authored as a Mesh does, and its sides, shadowed by the floor, agree with the
    reference. Before, the gprim had no manifest entry and drew unoccluded: 16 % brighter than
    the reference (9 % darker now, as the Mesh twin at these small settings; 5 % at the defaults)."""
    import json

    from click.testing import CliRunner

    from sgbake.cli import cli
    from sgbake.io.images import read_image
    from sgbake.render.metrics import relative_rmse
    from tests.scene.test_production_bake import _primary_hits

    def run(*args):
        result = CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)
        assert result.exit_code == 0, (result.stdout, result.stderr)

    images = {}
    size = (96, 72)
    for name, as_mesh in (("cube", False), ("mesh", True)):
        scene = _block_scene(tmp_path / name, as_mesh)
        run("bake", scene, "-o", tmp_path / name / "baked", "--ssdf-resolution", 16, "--base-size", 16,
            "--lightmap-size", 32, "--lobes", 8, "-q")
        layer = tmp_path / name / "baked" / "scene.sgbake.usda"
        renders = [("gl", [])] + ([("ref0", ["--reference", "--spp", 48, "--seed", 0]),
                                   ("ref1", ["--reference", "--spp", 48, "--seed", 1])] if not as_mesh else [])
        for kind, extra in renders:
            out = tmp_path / f"{name}-{kind}.exr"
            run("render", layer, "-o", out, "--size", f"{size[0]}x{size[1]}", *extra, "-q")
            images[f"{name}-{kind}"] = np.asarray(read_image(out, channels=3)[0], np.float64)
    manifest = json.loads((tmp_path / "cube" / "baked" / "scene.sgbake.json").read_text())
    entry = {m["prim"]: m for m in manifest["meshes"]}["/World/Geometry/Block"]
    assert entry["visibility"]["domain"] == "texel" and entry["visibility"]["uvPrimvar"] is None
    paths, index, _, interior = _primary_hits(tmp_path / "cube" / "scene.usda", size)
    block = interior & (index == paths.index("/World/Geometry/Block"))
    assert block.sum() > 200
    gl, twin = images["cube-gl"][block], images["mesh-gl"][block]
    np.testing.assert_allclose(gl, twin, rtol=2e-3, atol=1e-4)
    ref = 0.5 * (images["cube-ref0"] + images["cube-ref1"])
    noise = relative_rmse(images["cube-ref1"], images["cube-ref0"], block) / np.sqrt(2)
    err = np.sqrt(max(0.0, relative_rmse(images["cube-gl"], images["cube-ref0"], block) ** 2 - noise ** 2))
    assert err < 0.12 and abs(gl.mean() / ref[block].mean() - 1.0) < 0.12, (err, gl.mean() / ref[block].mean())
