"""Animated scenes: which prims move and why, posing at any time against USD's own transforms and
skinning, the plan's dynamic stages, and skipping when only time samples change.

The scenes are written with plain pxr here (not by sgbake); the reference for every pose is USD
(``ComputeLocalToWorldTransform`` at the time code, ``UsdSkel``'s ``ComputeSkinnedPoints``).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sgbake.errors import InputError, UsageError
from sgbake.scene.animation import ScenePoser, Timeline
from sgbake.scene.plan import make_plan
from sgbake.scene.read import read_scene

from .conftest import tiny_options

MOVER = "/World/Pivot/Arm/Box"
CUBE = np.array([[x, y, z] for x in (-0.3, 0.3) for y in (-0.3, 0.3) for z in (-0.3, 0.3)], np.float64)
CUBE_FACES = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]


def write_orbit(folder, *, end_angle=180.0, reach=1.5, extra_sample=None, nan_at=None, rise=None, pop=False):
    """A floor, a static post and a box carried round a pivot (rotateY sampled at frames 1 and 9,
    the arm's translate static, or rising to ``rise = (frame, height)``) under a dome; frames 1..9
    at 24 per second; ``pop``: the box grows from nothing (a scale sampled 0 at frame 1, 1 at 9)."""
    from pxr import Gf, Sdf, Usd, UsdGeom, UsdLux, Vt

    from sgbake.io.images import write_exr
    from sgbake.scene.procedural import sky_map

    write_exr(folder / "sky.exr", sky_map(32, 16), {})
    stage = Usd.Stage.CreateNew(str(folder / "scene.usda"))
    stage.SetStartTimeCode(1)
    stage.SetEndTimeCode(9)
    stage.SetTimeCodesPerSecond(24)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    dome = UsdLux.DomeLight.Define(stage, "/World/Dome")
    dome.CreateTextureFileAttr(Sdf.AssetPath("./sky.exr"))
    floor = UsdGeom.Mesh.Define(stage, "/World/Floor")
    n = 5
    grid = np.array([[x, 0.0, z] for z in np.linspace(-3, 3, n) for x in np.linspace(-3, 3, n)])
    quads = [[r * n + c, (r + 1) * n + c, (r + 1) * n + c + 1, r * n + c + 1] for r in range(n - 1) for c in range(n - 1)]
    floor.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(grid.astype(np.float32)))
    floor.CreateFaceVertexCountsAttr([4] * len(quads))
    floor.CreateFaceVertexIndicesAttr(sum(quads, []))
    post = UsdGeom.Mesh.Define(stage, "/World/Post")
    post.AddTranslateOp().Set(Gf.Vec3d(-1.5, 0.3, 0.0))
    for mesh in (post,):
        mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(CUBE.astype(np.float32)))
        mesh.CreateFaceVertexCountsAttr([4] * 6)
        mesh.CreateFaceVertexIndicesAttr(sum(CUBE_FACES, []))
    pivot = UsdGeom.Xform.Define(stage, "/World/Pivot")
    spin = pivot.AddRotateYOp()
    spin.Set(0.0, 1)
    spin.Set(end_angle, 9)
    if extra_sample is not None:
        spin.Set(extra_sample[1], extra_sample[0])
    arm = UsdGeom.Xform.Define(stage, "/World/Pivot/Arm")
    lift = arm.AddTranslateOp()
    lift.Set(Gf.Vec3d(reach, 1.0, 0.0))
    if nan_at is not None:
        lift.Set(Gf.Vec3d(reach, 1.0, 0.0), 1)
        lift.Set(Gf.Vec3d(math.nan, 1.0, 0.0), nan_at)
    if rise is not None:
        lift.Set(Gf.Vec3d(reach, 1.0, 0.0), 1)
        lift.Set(Gf.Vec3d(reach, rise[1], 0.0), rise[0])
    box = UsdGeom.Mesh.Define(stage, MOVER)
    if pop:
        grow = box.AddScaleOp()
        grow.Set(Gf.Vec3f(0.0, 0.0, 0.0), 1)
        grow.Set(Gf.Vec3f(1.0, 1.0, 1.0), 9)
    box.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(CUBE.astype(np.float32)))
    box.CreateFaceVertexCountsAttr([4] * 6)
    box.CreateFaceVertexIndicesAttr(sum(CUBE_FACES, []))
    stage.GetRootLayer().Save()
    return folder / "scene.usda"


def usd_world_points(scene_path, prim_path, time):
    """The prim's authored points through USD's own local-to-world at ``time``."""
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(scene_path))
    prim = stage.GetPrimAtPath(prim_path)
    m = np.array(UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(Usd.TimeCode(time)), np.float64)
    points = np.array(UsdGeom.Mesh(prim).GetPointsAttr().Get(), np.float64)
    return points @ m[:3, :3] + m[3, :3]


@pytest.fixture()
def orbit(tmp_path):
    return write_orbit(tmp_path)


def test_animated_transform_makes_the_prim_dynamic(orbit):
    scene = read_scene(orbit)
    by_path = {m.path: m for m in scene.meshes}
    assert by_path[MOVER].dynamic and by_path[MOVER].motion == "transform /World/Pivot"
    assert not by_path["/World/Floor"].dynamic and not by_path["/World/Post"].motion
    assert scene.timeline == Timeline(1.0, 9.0, 24.0, True, True) and scene.time == 1.0
    # read at the start time code: the box sits at the arm's reach on +X
    np.testing.assert_allclose(by_path[MOVER].mesh.positions, usd_world_points(orbit, MOVER, 1.0), atol=1e-6)
    plan = make_plan(scene, tiny_options(), occlusion=lambda m, i: True)
    stage = plan.by_name(f"occluders:{MOVER}")
    assert stage.action == "bake" and "animated transform (time samples on /World/Pivot)" in stage.reason
    assert plan.by_name(f"visibility:{MOVER}").space == "local"
    volume = plan.by_name("visibility:scene-volume")
    # the static scene's volume spans where the box goes: round the pivot, reach 1.5 + the box
    assert volume.box[0][2] <= -1.8 and volume.box[1][2] >= 1.8 and volume.box[1][1] >= 1.3


@pytest.mark.parametrize("time", [1.0, 3.25, 5.0, 9.0])
def test_poser_matches_usd_at_any_time(orbit, time):
    from pxr import Usd

    scene = read_scene(orbit)
    poser = ScenePoser(Usd.Stage.Open(str(orbit)), scene)
    posed = {m.path: m for m in poser.meshes(time)}
    reference = usd_world_points(orbit, MOVER, time)
    assert np.abs(posed[MOVER].mesh.positions - reference).max() <= 1e-5 * np.ptp(reference, axis=0).max() + 1e-6
    # normals stay unit and outward (the box is centred on its prim's origin)
    centre = reference.mean(axis=0)
    normals = posed[MOVER].mesh.normals
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-9)
    assert (np.sum(normals * (posed[MOVER].mesh.positions - centre), axis=1) > 0).all()
    # still prims are the objects read
    assert posed["/World/Floor"] is next(m for m in scene.meshes if m.path == "/World/Floor")


def test_still_scene_reads_its_default_values(example_scenes):
    """A scene without time samples reads exactly what the default time code gives (so its stage
    keys and assets are those of a bake before animation was read)."""
    from pxr import Usd, UsdGeom

    from sgbake.io.meshes import mesh_from_usd

    scene = read_scene(example_scenes["studio"])
    assert not scene.timeline.animated and scene.time is None
    stage = Usd.Stage.Open(str(example_scenes["studio"]))
    for item in scene.meshes:
        assert not item.motion and item.rest is None and item.sweep is None
        default = mesh_from_usd(stage.GetPrimAtPath(item.path), Usd.TimeCode.Default())
        assert np.array_equal(item.mesh.positions, default.positions) and np.array_equal(item.mesh.faces, default.faces)
        m = np.array(UsdGeom.Xformable(stage.GetPrimAtPath(item.path)).ComputeLocalToWorldTransform(
            Usd.TimeCode.Default()), np.float64).T
        assert np.array_equal(item.to_world, m)


def test_non_finite_time_sample_is_one_line(tmp_path):
    scene = write_orbit(tmp_path, nan_at=5)
    with pytest.raises(InputError) as err:
        read_scene(scene)
    message = str(err.value)
    assert "/World/Pivot/Arm" in message and "non-finite time sample at 5" in message and "\n" not in message


@settings(max_examples=60, deadline=None)
@given(start=st.floats(-1e4, 1e4), length=st.floats(0.0, 1e4), time=st.floats(-1e5, 1e5))
def test_timeline_holds_times_inside_the_range(start, length, time):
    line = Timeline(start, start + length, 24.0, True, True)
    held, warning = line.clamp(time)
    assert line.start <= held <= line.end
    assert (warning is None) == (line.start <= time <= line.end)
    if warning is None:
        assert held == time
    else:
        assert "outside the stage's time codes" in warning


def test_timeline_refuses_non_finite_times():
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(UsageError, match="finite"):
            Timeline(1.0, 9.0, 24.0, True, True).clamp(bad)
    # a still scene renders any finite time as given
    assert Timeline().clamp(1e6) == (1e6, None)


def _keys(scene_path):
    plan = make_plan(read_scene(scene_path), tiny_options(occluder_spheres=4), occlusion=lambda m, i: True)
    return {s.name: s.key for s in plan.stages}


def test_editing_time_samples_rekeys_only_what_depends_on_them(tmp_path):
    """The box's own-frame stages (occluder spheres, self-occlusion) never depend on its motion;
    the static scene's volume depends on where it goes, snapped to 1/16 of the scene's extent."""
    def scene(name, **kw):
        (tmp_path / name).mkdir()
        return write_orbit(tmp_path / name, **kw)

    base = _keys(scene("a"))
    # a sample on the path it already took (90 degrees half-way): nothing changes
    assert _keys(scene("b", extra_sample=(5, 90.0))) == base
    # nor one that swings it the other way first, over the floor (inside the volume's box)
    assert _keys(scene("c", extra_sample=(3, -120.0))) == base
    # samples that lift it above where it went: its sweep grows, only the volume is re-keyed
    wider = _keys(scene("d", rise=(5, 3.0)))
    changed = {name for name in base if base[name] != wider[name]}
    assert changed == {"visibility:scene-volume"}


def test_skinned_mesh_plans_joint_spheres_and_poses_as_usd(tmp_path):
    """A skinned arm written with plain pxr: dynamic by its skeleton, spheres fitted in the bind
    pose, no baked self-occlusion, and the reader's posed points equal to USD's own skinning."""
    from pxr import Usd

    from .test_skin import extent, usd_posed, write_arm

    path = write_arm(tmp_path / "arm.usda")
    scene = read_scene(path)
    (item,) = scene.meshes
    assert item.dynamic and item.motion == "skinned /World/Arm/Skel" and item.skinning is not None
    np.testing.assert_allclose(item.rest.positions, item.skinning.bind_points[: len(item.rest.positions)], atol=1e-9)
    stage = Usd.Stage.Open(str(path))
    poser = ScenePoser(stage, scene)
    for time in (1.0, 7.5, 24.0):
        (posed,) = poser.meshes(time)
        reference = usd_posed(stage, item.path, time)
        assert np.abs(posed.mesh.positions - reference).max() <= 1e-5 * extent(reference)
    assert scene.timeline.start == 1.0 and scene.timeline.end == 24.0


def test_a_prim_that_grows_from_nothing(tmp_path):
    """Scaled to zero at the start (a pop-in): read, planned from its rest mesh, posed finite at
    the start and as USD at the end, its world-to-local matrix finite."""
    from pxr import Usd

    from sgbake.render.scene_input import _inverse

    path = write_orbit(tmp_path, pop=True)
    scene = read_scene(path)
    item = next(m for m in scene.meshes if m.path == MOVER)
    assert item.motion == "transform /World/Pivot/Arm/Box" and np.ptp(item.rest.positions, axis=0).min() > 0.5
    plan = make_plan(scene, tiny_options(occluder_spheres=4), occlusion=lambda m, i: True)
    assert plan.by_name(f"occluders:{MOVER}").action == "bake"
    poser = ScenePoser(Usd.Stage.Open(str(path)), scene)
    start = {m.path: m for m in poser.meshes(1.0)}[MOVER]
    assert np.isfinite(start.mesh.positions).all() and np.isfinite(start.mesh.normals).all()
    assert np.isfinite(_inverse(start.to_world)).all()
    end = {m.path: m for m in poser.meshes(9.0)}[MOVER]
    np.testing.assert_allclose(end.mesh.positions, usd_world_points(path, MOVER, 9.0), atol=1e-6)


@settings(max_examples=80, deadline=None)
@given(extent=st.tuples(*[st.floats(0.0, 1e4)] * 3), probes=st.integers(8, 4096))
def test_volume_grid_stays_near_its_probe_budget(extent, probes):
    """Any box, flat and thin ones included (a floor alone), gets a grid of at least 2 probes an
    axis and within the rounding-up factor (2.5 an axis) of the budget."""
    from sgbake.visibility.samples import default_volume_dims

    dims = default_volume_dims([(0.0, 0.0, 0.0), extent], probes)
    assert (dims >= 2).all() and int(np.prod(dims)) <= max(8, 2.5 ** 3 * probes)


@settings(max_examples=60, deadline=None)
@given(angles=st.tuples(*[st.floats(-360.0, 360.0)] * 3), scale=st.tuples(*[st.floats(-4.0, 4.0)] * 3),
       shift=st.tuples(*[st.floats(-100.0, 100.0)] * 3))
def test_moved_mesh_is_usd_transform_of_the_rest_mesh(angles, scale, shift):
    """``moved_mesh`` against ``Gf.Matrix4d`` built by USD from the same rotation, scale and
    translation: points equal, normals finite and unit (or zero for a flattened prim), winding
    reversed exactly when the matrix mirrors."""
    from pxr import Gf

    from sgbake.io.meshes import Mesh, vertex_normals
    from sgbake.scene.animation import moved_mesh

    faces = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
                      [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]])
    rest = Mesh(CUBE, faces, vertex_normals(CUBE, faces))
    m = (Gf.Matrix4d().SetScale(Gf.Vec3d(*scale)) * Gf.Matrix4d().SetRotate(
        Gf.Rotation(Gf.Vec3d(1, 0, 0), angles[0]) * Gf.Rotation(Gf.Vec3d(0, 1, 0), angles[1])
        * Gf.Rotation(Gf.Vec3d(0, 0, 1), angles[2])) * Gf.Matrix4d().SetTranslate(Gf.Vec3d(*shift)))
    row = np.array(m, np.float64)
    moved = moved_mesh(rest, row.T)
    np.testing.assert_allclose(moved.positions, CUBE @ row[:3, :3] + row[3, :3], atol=1e-9 * (1 + np.abs(shift).max()))
    assert np.isfinite(moved.normals).all()
    length = np.linalg.norm(moved.normals, axis=1)
    assert np.all((np.abs(length - 1.0) < 1e-9) | (length < 1e-9))
    a = row[:3, :3]
    mirrored = float(np.dot(a[0], np.cross(a[1], a[2]))) < 0.0  # the determinant, without numpy's warnings
    assert np.array_equal(moved.faces, faces[:, ::-1]) == mirrored
