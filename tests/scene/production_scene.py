"""A small "production" USD scene written with plain pxr (issue #26): what a DCC export holds
that the procedural examples do not.

Layout (Y up, metres; the floor is 6 x 6 at y = 0):

- ``/World/Geometry/Floor``: the floor mesh (``sgbake.scene.compose.write_scene`` writes it, the
  dome, the camera and the floor material; everything below is plain pxr).
- ``/World/Props/InstA``, ``InstB``: instanceable references to ``prop.usda`` (a closed 0.5 m box
  with its own bound material inside the referenced prim).
- ``/World/Scatter``: a PointInstancer of one prototype (a 0.3 m box) with four positions,
  orientations and scales; ``invisibleIds`` hides the fourth, so three are drawn.
- ``/World/Roof``: a ``UsdGeom.Cube`` (size 1, scaled to 1.5 x 0.1 x 1.5) 1.3 m above the floor
  at ``ROOF_CENTRE``.
- ``/World/Guide``: a guide-purpose box above ``OPEN_FLOOR`` (a renderer does not draw it: if it
  were baked as an occluder, the open floor would be shadowed like the floor under the roof).
- ``/World/Smooth``: a quad box tagged ``subdivisionScheme = "catmullClark"``.
- ``/World/Hair``: a BasisCurves prim.
- ``/World/Hidden``: an invisible mesh; ``/World/Off``: an inactive one.
- The DomeLight's texture is a small procedural sky (:func:`sgbake.scene.procedural.sky_map`)
  with a wide sun nearly overhead, so the roof's shadow falls under it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

#: Where the roof's centre is (x, z), and the floor point with nothing above it.
ROOF_CENTRE = (1.5, -1.5)
OPEN_FLOOR = (-2.0, 2.2)
#: PointInstancer instances: positions (the fourth is hidden by invisibleIds), Y rotations and scales.
SCATTER_POSITIONS = ((-2.0, 0.0, -1.2), (-0.9, 0.0, -1.9), (-0.2, 0.0, -0.6), (0.0, 0.0, 2.5))
SCATTER_ANGLES = (0.0, 30.0, 60.0, 0.0)
SCATTER_SCALES = (1.0, 1.4, 0.8, 1.0)
#: The instanceable references' translations.
PROP_POSITIONS = ((-1.5, 0.0, 0.6), (1.6, 0.0, 0.9))
SUN = (0.2, 0.9, 0.15)
#: A wide, soft sun (6 degrees, 200 times the sky): a 64-texel map resolves it (a 1.5 degree sun
#: is one texel there), and its shadow edges are as wide as a small bake's texels.
SUN_RADIUS, SUN_RADIANCE = 6.0, 60.0


def _box_mesh(stage, path, size, centre=(0.0, 0.0, 0.0), quads=True):
    """A closed box Mesh of six quads (or triangles) about ``centre``, no normals authored."""
    from pxr import Gf, UsdGeom

    h = 0.5 * np.asarray(size, np.float64)
    c = np.asarray(centre, np.float64)
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], np.float64) * h + c
    quads_ = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    mesh = UsdGeom.Mesh.Define(stage, path)
    mesh.CreatePointsAttr([Gf.Vec3f(*map(float, p)) for p in corners])
    if quads:
        mesh.CreateFaceVertexCountsAttr([4] * 6)
        mesh.CreateFaceVertexIndicesAttr([i for q in quads_ for i in q])
    else:
        tris = [(q[0], q[1], q[2]) for q in quads_] + [(q[0], q[2], q[3]) for q in quads_]
        mesh.CreateFaceVertexCountsAttr([3] * 12)
        mesh.CreateFaceVertexIndicesAttr([i for t in tris for i in t])
    return mesh


def _material(stage, path, colour):
    from pxr import Gf, Sdf, UsdShade

    mat = UsdShade.Material.Define(stage, path)
    shader = UsdShade.Shader.Define(stage, f"{path}/PreviewSurface")
    shader.CreateIdAttr("UsdPreviewSurface")
    shader.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).Set(Gf.Vec3f(*colour))
    shader.CreateInput("useSpecularWorkflow", Sdf.ValueTypeNames.Int).Set(1)
    shader.CreateInput("specularColor", Sdf.ValueTypeNames.Color3f).Set(Gf.Vec3f(0.0, 0.0, 0.0))
    mat.CreateSurfaceOutput().ConnectToSource(shader.ConnectableAPI(), "surface")
    return mat


def _bind(prim, material):
    from pxr import UsdShade

    UsdShade.MaterialBindingAPI.Apply(prim.GetPrim()).Bind(material)


def write_prop(path: Path) -> Path:
    """``prop.usda``: ``/Prop`` (the default prim) with a 0.5 m box standing on y = 0 and a red
    material bound inside it."""
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    root = UsdGeom.Xform.Define(stage, "/Prop")
    stage.SetDefaultPrim(root.GetPrim())
    box = _box_mesh(stage, "/Prop/Geo/Box", (0.5, 0.5, 0.5), (0.0, 0.25, 0.0), quads=False)
    box.CreateSubdivisionSchemeAttr("none")
    _bind(box, _material(stage, "/Prop/Looks/Red", (0.7, 0.15, 0.1)))
    stage.GetRootLayer().Save()
    return path


def write_production_scene(out: Path, *, floor_divisions: int = 16, map_width: int = 64) -> Path:
    """Write ``out/scene.usda`` (and ``prop.usda``, ``sky.exr``); returns the scene path."""
    from pxr import Gf, Sdf, Usd, UsdGeom, Vt

    from sgbake.io.images import write_exr
    from sgbake.scene import procedural as proc
    from sgbake.scene.compose import MaterialSpec, MeshPart, write_scene

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_exr(out / "sky.exr", proc.sky_map(map_width, map_width // 2, sun_direction=SUN, sun_radius_degrees=SUN_RADIUS,
                                            sun_radiance=SUN_RADIANCE))
    write_prop(out / "prop.usda")
    scene = write_scene(out / "scene.usda", env=out / "sky.exr",
                        parts=[MeshPart("Floor", proc.plane(6.0, floor_divisions), material=0)],
                        materials=[MaterialSpec("diffuse", color=(0.5, 0.5, 0.5), name="Ground")],
                        camera=((0.0, 6.5, 5.5), (0.0, 0.0, 0.2)), fov_y_degrees=50.0, aspect=4 / 3)
    stage = Usd.Stage.Open(str(scene))
    grey = _material(stage, "/World/Materials/Grey", (0.6, 0.6, 0.6))
    for i, position in enumerate(PROP_POSITIONS):
        prim = UsdGeom.Xform.Define(stage, f"/World/Props/Inst{'AB'[i]}")
        prim.AddTranslateOp().Set(Gf.Vec3d(*position))
        prim.GetPrim().GetReferences().AddReference("./prop.usda")
        prim.GetPrim().SetInstanceable(True)

    scatter = UsdGeom.PointInstancer.Define(stage, "/World/Scatter")
    pebble = _box_mesh(stage, "/World/Scatter/Prototypes/Pebble", (0.3, 0.3, 0.3), (0.0, 0.15, 0.0), quads=False)
    _bind(pebble, _material(stage, "/World/Scatter/Prototypes/Blue", (0.1, 0.2, 0.7)))
    scatter.CreatePrototypesRel().AddTarget(pebble.GetPath())
    scatter.CreateProtoIndicesAttr(Vt.IntArray([0] * len(SCATTER_POSITIONS)))
    scatter.CreatePositionsAttr(Vt.Vec3fArray([Gf.Vec3f(*p) for p in SCATTER_POSITIONS]))
    scatter.CreateOrientationsAttr(Vt.QuathArray([Gf.Quath(Gf.Rotation(Gf.Vec3d(0, 1, 0), a).GetQuat())
                                                  for a in SCATTER_ANGLES]))
    scatter.CreateScalesAttr(Vt.Vec3fArray([Gf.Vec3f(s, s, s) for s in SCATTER_SCALES]))
    scatter.CreateInvisibleIdsAttr(Vt.Int64Array([3]))

    roof = UsdGeom.Cube.Define(stage, "/World/Roof")
    roof.CreateSizeAttr(1.0)
    roof.AddTranslateOp().Set(Gf.Vec3d(ROOF_CENTRE[0], 1.3, ROOF_CENTRE[1]))
    roof.AddScaleOp().Set(Gf.Vec3f(1.5, 0.1, 1.5))
    _bind(roof, grey)

    guide = _box_mesh(stage, "/World/Guide", (1.5, 0.1, 1.5), (OPEN_FLOOR[0], 1.3, OPEN_FLOOR[1]))
    guide.CreatePurposeAttr(UsdGeom.Tokens.guide)
    _bind(guide, grey)
    smooth = _box_mesh(stage, "/World/Smooth", (0.4, 0.4, 0.4), (0.3, 0.2, 0.9))
    smooth.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.catmullClark)
    _bind(smooth, grey)
    hidden = _box_mesh(stage, "/World/Hidden", (1.0, 1.0, 1.0), (OPEN_FLOOR[0], 2.0, OPEN_FLOOR[1]))
    hidden.CreateVisibilityAttr(UsdGeom.Tokens.invisible)
    off = _box_mesh(stage, "/World/Off", (1.0, 1.0, 1.0), (OPEN_FLOOR[0], 2.5, OPEN_FLOOR[1]))
    off.GetPrim().SetActive(False)

    hair = UsdGeom.BasisCurves.Define(stage, "/World/Hair")
    hair.CreateCurveVertexCountsAttr([4])
    hair.CreatePointsAttr([Gf.Vec3f(2.5, 0.0, 2.5), Gf.Vec3f(2.5, 0.3, 2.5), Gf.Vec3f(2.6, 0.6, 2.5),
                           Gf.Vec3f(2.7, 0.9, 2.5)])
    hair.CreateWidthsAttr([0.01])
    stage.GetRootLayer().Save()
    return scene
