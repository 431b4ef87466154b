"""Issue #26 end to end, on scenes written with plain pxr and baked by ``bake_scene``: a Z-up,
centimetre stage renders (GL preview) as its Y-up, metre twin; a dome tilted about X and a dome
with a DistantLight sun render within 5 % of the Monte Carlo reference, whose light is the dome's
own map turned by its rotation plus the sun sampled as a cone of its angle (not through the map
the bake splats it into); the sun's shadow shows where the reference puts it; the planner keys
follow the sun and ``--dry-run`` names it."""

from __future__ import annotations

import math

import numpy as np
import pytest

import sgbake.usd  # noqa: F401  (registers the schemas before a stage opens)
from render_helpers import grid_quad, uv_sphere
from sgbake.render.camera import Camera
from sgbake.render.metrics import relative_rmse

SIZE = 64
EYE, TARGET, FOV = (0.0, 3.0, 4.2), (0.0, 0.25, 0.0), 42.0


def _sky(height=64):
    """A smooth sky brighter toward +Y and one side (no sun in it, no kink at the horizon)."""
    from sgbake import sphere

    d = sphere.latlong_directions(2 * height, height)
    a = np.array([0.4, 0.7, 0.6]) / np.linalg.norm([0.4, 0.7, 0.6])
    v = 0.2 + 0.2 * (1.0 + d[..., 1]) + 3.0 * np.exp(6.0 * (d @ a - 1.0))
    return np.stack([v, 0.9 * v, 0.8 * v + 0.05], -1).astype(np.float32)


def _mesh(stage, path, verts, normals, faces, material):
    from pxr import UsdGeom, UsdShade, Vt

    mesh = UsdGeom.Mesh.Define(stage, path)
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(np.asarray(verts, np.float32)))
    mesh.CreateNormalsAttr(Vt.Vec3fArray.FromNumpy(np.asarray(normals, np.float32)))
    mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
    mesh.CreateFaceVertexCountsAttr([3] * len(faces))
    mesh.CreateFaceVertexIndicesAttr([int(i) for i in np.asarray(faces).ravel()])
    mesh.CreateSubdivisionSchemeAttr("none")
    UsdShade.MaterialBindingAPI.Apply(mesh.GetPrim()).Bind(material)


def _material(stage, path, colour, roughness=0.6, metallic=0.0, specular=False):
    from pxr import Gf, Sdf, UsdShade

    mat = UsdShade.Material.Define(stage, path)
    shader = UsdShade.Shader.Define(stage, path + "/Surface")
    shader.CreateIdAttr("UsdPreviewSurface")
    shader.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).Set(Gf.Vec3f(*colour))
    shader.CreateInput("roughness", Sdf.ValueTypeNames.Float).Set(float(roughness))
    shader.CreateInput("metallic", Sdf.ValueTypeNames.Float).Set(float(metallic))
    if not specular:
        shader.CreateInput("useSpecularWorkflow", Sdf.ValueTypeNames.Int).Set(1)
        shader.CreateInput("specularColor", Sdf.ValueTypeNames.Color3f).Set(Gf.Vec3f(0, 0, 0))
    mat.CreateSurfaceOutput().ConnectToSource(shader.ConnectableAPI(), "surface")
    return mat


def _look(direction):
    """Column-vector local-to-world of a light whose local +Z points along ``direction``."""
    z = np.asarray(direction, float) / np.linalg.norm(direction)
    x = np.cross([0.0, 1.0, 0.0], z) if abs(z[1]) < 0.99 else np.array([1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    m = np.eye(4)
    m[:3, :3] = np.stack([x, np.cross(z, x), z], axis=1)
    return m


def _set_matrix(prim, m):
    from pxr import Gf, UsdGeom

    UsdGeom.Xformable(prim).AddTransformOp().Set(Gf.Matrix4d(np.asarray(m, float).T.tolist()))


def author(folder, *, z_up=False, tilt=0.0, sun=None, glossy=False):
    """The test scene: a 4 x 4 floor and a ball of radius 0.6 on it under ``/World``, a DomeLight (turned
    ``tilt`` degrees about X), a camera and optionally a DistantLight ``sun`` (dict: direction,
    intensity, angle, normalize). ``z_up``: the same scene as a Z-up exporter writes it, in
    centimetres (root turned +90 deg about X and scaled 100; every child unchanged)."""
    from pxr import Sdf, Usd, UsdGeom, UsdLux

    from sgbake.io.images import write_exr

    folder.mkdir(parents=True, exist_ok=True)
    write_exr(folder / "sky.exr", _sky())
    stage = Usd.Stage.CreateNew(str(folder / "scene.usda"))
    UsdGeom.SetStageUpAxis(stage, "Z" if z_up else "Y")
    UsdGeom.SetStageMetersPerUnit(stage, 0.01 if z_up else 1.0)
    root = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(root.GetPrim())
    if z_up:
        root.AddRotateXOp().Set(90.0)
        root.AddScaleOp().Set((100.0, 100.0, 100.0))
    dome = UsdLux.DomeLight.Define(stage, "/World/Dome")
    dome.CreateTextureFileAttr(Sdf.AssetPath("./sky.exr"))
    dome.CreateTextureFormatAttr("latlong")
    if tilt:
        UsdGeom.Xformable(dome.GetPrim()).AddRotateXOp().Set(float(tilt))
    floor_mat = _material(stage, "/World/Looks/Floor", (0.7, 0.7, 0.7))
    box_mat = (_material(stage, "/World/Looks/Ball", (0.9, 0.7, 0.4), 0.35, 1.0, True) if glossy
               else _material(stage, "/World/Looks/Ball", (0.8, 0.5, 0.3)))
    _mesh(stage, "/World/Floor", *grid_quad(4.0, 24), floor_mat)
    _mesh(stage, "/World/Ball", *uv_sphere((0.0, 0.6, 0.0), 0.6, 24, 48), box_mat)
    cam = UsdGeom.Camera.Define(stage, "/World/Camera")
    c = Camera.look_at(EYE, TARGET, fov_y_degrees=FOV)
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = c.to_world, c.eye
    _set_matrix(cam.GetPrim(), m)
    cam.CreateHorizontalApertureAttr(24.0)
    cam.CreateVerticalApertureAttr(24.0)
    cam.CreateFocalLengthAttr(12.0 / math.tan(math.radians(FOV) / 2))
    cam.CreateClippingRangeAttr((10.0, 10000.0) if z_up else (0.1, 100.0))
    if sun is not None:
        light = UsdLux.DistantLight.Define(stage, "/World/Sun")
        light.CreateIntensityAttr(float(sun["intensity"]))
        light.CreateAngleAttr(float(sun["angle"]))
        UsdLux.LightAPI(light.GetPrim()).CreateNormalizeAttr(bool(sun.get("normalize", False)))
        _set_matrix(light.GetPrim(), _look(sun["direction"]))
    stage.GetRootLayer().Save()
    return folder / "scene.usda"


def bake(scene, out, **options):
    from sgbake.scene.bake import bake_scene
    from sgbake.scene.plan import BakeOptions

    settings = dict(lobes=12, base_size=64, brdf_resolution=(16, 16), brdf_lobes=3, ssdf_resolution=32,
                    visibility="auto")
    settings.update(options)
    bake_scene(scene, out, BakeOptions(**settings), jobs=1)
    return next(out.glob("*.sgbake.usda"))


def preview(layer):
    from sgbake.render.gl import GLRenderer
    from sgbake.render.scene_input import load_inputs, preview_lighting, preview_lut, preview_visibility

    inputs = load_inputs(layer)
    light = preview_lighting(inputs)
    gl = GLRenderer(None, max_lobes=len(light.sharpness))
    try:
        image, _ = gl.render(inputs.meshes, inputs.materials, light, preview_lut(inputs, light), inputs.camera,
                             SIZE, SIZE, visibility=preview_visibility(inputs))
    finally:
        gl.release()
    return image, inputs


def reference(inputs, spp=96, seeds=(1, 2), suns=True):
    from sgbake.render.reference import Materials, TriangleScene, render_reference
    from sgbake.render.scene_input import reference_environment

    env = reference_environment(inputs)
    if not suns:
        env = type(env)(**{**env.__dict__, "suns": ()})
    scene = TriangleScene.from_meshes(inputs.meshes, Materials.from_preview_surfaces(inputs.materials))
    return [render_reference(scene, env, inputs.camera, SIZE, SIZE, spp=spp, seed=s) for s in seeds]


def corrected_error(image, refs):
    """Relative RMSE of ``image`` against the mean of two reference renders, less their noise
    (``relative_rmse(a, b) / sqrt(2)`` is one render's; the mean's is that over sqrt(2))."""
    a, b = refs
    mean = (a + b) / 2
    noise = relative_rmse(a, b) / math.sqrt(2) / math.sqrt(2)
    err = relative_rmse(image, mean)
    return float(math.sqrt(max(0.0, err ** 2 - noise ** 2))), noise


@pytest.fixture(scope="module")
def gl_ok(gl):
    return gl


def test_z_up_centimetre_twin_renders_as_its_y_up_metre_twin(gl_ok, tmp_path):
    """Issue #26's done criterion: within 1 % (measured 0.64 %: the lobes and the chain are the
    same turned exactly, the SSDFs are sampled in each scene's world frame, decision 004)."""
    y_up = preview(bake(author(tmp_path / "y", glossy=True), tmp_path / "y-out"))[0]
    z_up, inputs = preview(bake(author(tmp_path / "z", z_up=True, glossy=True), tmp_path / "z-out"))
    assert np.allclose(inputs.dome_to_world, [[1, 0, 0], [0, 0, -1], [0, 1, 0]], atol=1e-6)
    assert np.array_equal(y_up[..., 3] > 0, z_up[..., 3] > 0) or np.mean((y_up[..., 3] > 0) != (z_up[..., 3] > 0)) < 0.002
    err = relative_rmse(z_up, y_up)
    print(f"z-up cm vs y-up m: {err:.5f}")
    assert err < 0.01, err


#: The tilted dome (-30 deg about X: the sky's bright lobe stays well above the horizon).
#: Measured: 3.0 % against the reference (noise 1.5 %), 0.24 % from the untilted dome with the
#: map turned in the file. At +50 deg the lobe sits on the horizon and the error is 10.0 %, the
#: same as the untilted dome with that turned map (9.7 %): the method's error for grazing light,
#: not the rotation's (decision 004).
TILT = -30.0


def test_tilted_dome_matches_reference(gl_ok, tmp_path):
    from sgbake.io.images import write_exr
    from sgbake.lighting.environment import rotate_map

    image, inputs = preview(bake(author(tmp_path / "t", tilt=TILT, glossy=True), tmp_path / "t-out"))
    c, s = math.cos(math.radians(TILT)), math.sin(math.radians(TILT))
    assert np.allclose(inputs.dome_to_world, [[1, 0, 0], [0, c, -s], [0, s, c]], atol=1e-6)
    err, noise = corrected_error(image, reference(inputs))
    print(f"tilted dome vs reference: {err:.4f} (noise {noise:.4f})")
    assert err < 0.05, (err, noise)
    # the same light as an untilted dome whose file holds the turned map (4 x 4 cells per texel)
    twin = author(tmp_path / "p", glossy=True)
    write_exr(twin.parent / "sky.exr", rotate_map(_sky(), inputs.dome_to_world, sub=4).astype(np.float32))
    turned, _ = preview(bake(twin, tmp_path / "p-out"))
    assert relative_rmse(image, turned) < 0.01


SUN = dict(direction=(0.45, 0.8, 0.35), intensity=50000.0, angle=0.53)


def test_sun_matches_reference_and_casts_its_shadow(gl_ok, tmp_path):
    # intensity 50000 at 0.53 deg (issue #26's sun): irradiance 50000 * 6.7e-5 sr = 3.4, about
    # twice the sky's on the floor
    scene = author(tmp_path / "s", sun=SUN)
    image, inputs = preview(bake(scene, tmp_path / "s-out", lobes=16, ssdf_resolution=48))
    assert len(inputs.suns) == 1
    refs = reference(inputs)
    err, noise = corrected_error(image, refs)
    print(f"dome + sun vs reference: {err:.4f} (noise {noise:.4f})")
    assert err < 0.05, (err, noise)
    # the shadow: floor pixels the reference's sun does not reach are darker in the preview too
    dome_only = reference(inputs, seeds=(1,), suns=False)[0]
    lit = (refs[0] + refs[1]) / 2
    sun_part = (lit - dome_only)[..., :3].mean(-1)
    covered = (lit[..., 3] > 0) & (image[..., 3] > 0)
    strong = sun_part[covered].max()
    shadow = covered & (sun_part < 0.05 * strong)
    sunny = covered & (sun_part > 0.6 * strong)
    print(f"shadow pixels {shadow.sum()}, sunlit {sunny.sum()}")
    assert shadow.sum() > 20 and sunny.sum() > 20
    g = image[..., :3].mean(-1)
    assert g[shadow].mean() < 0.5 * g[sunny].mean()
    # and the preview is not simply dark there: within 15 % of the reference in the shadow
    r = lit[..., :3].mean(-1)
    assert abs(g[shadow].mean() / r[shadow].mean() - 1.0) < 0.15


def test_plan_keys_follow_the_sun_and_dry_run_names_it(tmp_path):
    from pxr import Usd, UsdLux

    from sgbake.scene.plan import BakeOptions, make_plan
    from sgbake.scene.read import read_scene

    scene = author(tmp_path / "k", sun=SUN, glossy=True)

    def keys():
        plan = make_plan(read_scene(scene), BakeOptions(lobes=4), occlusion=lambda meshes, i: True)
        return plan.by_name("lighting").key, plan.by_name("prefiltered").key, plan.by_name("lighting").reason

    base = keys()
    assert "sun /World/Sun (DistantLight, angle 0.53 deg" in base[2]
    stage = Usd.Stage.Open(str(scene))
    light = UsdLux.DistantLight(stage.GetPrimAtPath("/World/Sun"))
    seen = {base[:2]}
    for change in (lambda: light.GetIntensityAttr().Set(40000.0), lambda: light.GetAngleAttr().Set(2.0),
                   lambda: _set_dir(light.GetPrim(), (0.2, 0.9, -0.3))):
        change()
        stage.GetRootLayer().Save()
        now = keys()[:2]
        assert now[0] not in {k[0] for k in seen} and now[1] not in {k[1] for k in seen}
        seen.add(now)
    from click.testing import CliRunner

    from sgbake.cli import cli

    res = CliRunner().invoke(cli, ["bake", str(scene), "-o", str(tmp_path / "k-out"), "--dry-run", "--lobes", "4"],
                             prog_name="sgbake")
    assert res.exit_code == 0, res.output
    assert "sun /World/Sun (DistantLight" in res.output


def _set_dir(prim, direction):
    from pxr import Gf, UsdGeom

    op = UsdGeom.Xformable(prim).GetOrderedXformOps()[0]
    op.Set(Gf.Matrix4d(_look(direction).T.tolist()))


@pytest.mark.parametrize("half_deg, tilt_deg", [(0.0, 30.0), (0.265, 50.0), (10.0, 80.0), (30.0, 75.0)])
def test_reference_cone_sampling_is_unbiased(half_deg, tilt_deg):
    """The reference's sun estimator on an unoccluded diffuse point under a black sky: the mean
    of its samples equals kd/pi times the cone's irradiance on the point (closed form, or
    quadrature where the horizon cuts the cone), within 4 sigma of the samples' spread."""
    from render_helpers import quad, scene_of
    from sgbake import sphere
    from sgbake.render.reference import Environment, Materials, shade_points

    half, tilt = math.radians(half_deg), math.radians(tilt_deg)
    d = np.array([math.sin(tilt), math.cos(tilt), 0.0])
    energy = np.array([2.0, 1.0, 0.5])
    mats = Materials.single(kd=(0.8, 0.6, 0.4), roughness=1.0)
    env = Environment.from_latlong(np.zeros((8, 16, 3)), suns=[(d, half, energy)])
    scene = scene_of(quad(4.0), materials=mats)
    n = 400
    p = np.zeros((n, 3))
    up = np.tile([0.0, 1.0, 0.0], (n, 1))
    view = np.tile([0.0, 0.6, 0.8], (n, 1))
    got = shade_points(scene, env, p + [0, 1e-3, 0], up, up, view, np.zeros(n, np.int64), spp=16, seed=3)
    # a cap wholly above the horizon: L pi sin^2(half) cos(tilt), exact (its projected solid
    # angle); a cap cut by the horizon: quadrature over Fibonacci directions inside it
    if half == 0.0:
        irr = energy * max(d[1], 0.0)
    elif tilt + half < math.pi / 2:
        irr = energy / (2 * math.pi * (1 - math.cos(half))) * math.pi * math.sin(half) ** 2 * math.cos(tilt)
    else:
        w = sphere.fibonacci_directions(400000)
        inside = w @ d >= math.cos(half)
        omega = 2 * math.pi * (1 - math.cos(half))
        irr = energy / omega * (4 * math.pi / len(w)) * np.sum(np.maximum(w[inside, 1], 0.0))
    expect = np.array([0.8, 0.6, 0.4]) / math.pi * irr
    sigma = got.std(axis=0) / math.sqrt(n) + 1e-12
    assert np.all(np.abs(got.mean(axis=0) - expect) <= 4 * sigma + 2e-3 * expect), (got.mean(0), expect)
