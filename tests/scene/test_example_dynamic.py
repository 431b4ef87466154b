"""The ``dynamic`` example against USD's own evaluation: xform time samples (UsdGeom.XformCache),
linear blend skinning (UsdSkel.Cache), the camera's frustum (Gf.Camera) and UsdValidation; the
shadow test takes the sun's direction from the written map, not from the example's constant."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import sgbake.usd  # noqa: F401  (schemas before the first stage)
from sgbake.io.images import read_image
from sgbake.scene import animated
from sgbake.scene.examples import BLOCK_SIZE, ORBIT_HEIGHT, ORBIT_RADIUS, ORBITER_RADIUS, build_example

ORBITER = "/World/Geometry/Orbit/Orbiter"
BLOCK = "/World/Geometry/Block"
ROOT = "/World/Geometry/ArmRig"
ARM = ROOT + "/Arm"


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    return build_example("dynamic", tmp_path_factory.mktemp("dynamic"), detail=0.5)


@pytest.fixture(scope="module")
def stage(scene):
    from pxr import Usd

    return Usd.Stage.Open(str(scene))


def _world_points(stage, path, time):
    from pxr import UsdGeom

    prim = stage.GetPrimAtPath(path)
    local = np.asarray(UsdGeom.Mesh(prim).GetPointsAttr().Get(time), np.float64)
    m = np.asarray(UsdGeom.XformCache(time).GetLocalToWorldTransform(prim), np.float64)
    return local @ m[:3, :3] + m[3, :3]  # USD matrices act on row vectors


def _skinned(stage, time):
    """The arm's points at ``time`` skinned by UsdSkel itself (in the SkelRoot's frame, which is
    the world frame here: the root has no transform)."""
    from pxr import Usd, UsdGeom, UsdSkel

    cache = UsdSkel.Cache()
    cache.Populate(UsdSkel.Root(stage.GetPrimAtPath(ROOT)), Usd.PrimDefaultPredicate)
    skel = cache.GetSkelQuery(UsdSkel.Skeleton(stage.GetPrimAtPath(ROOT + "/Skeleton")))
    skinning = cache.GetSkinningQuery(stage.GetPrimAtPath(ARM))
    points = UsdGeom.Mesh(stage.GetPrimAtPath(ARM)).GetPointsAttr().Get(time)
    assert skinning.ComputeSkinnedPoints(skel.ComputeSkinningTransforms(time), points, time)
    return np.asarray(points, np.float64)


def test_the_stage_is_valid_usd_with_a_frame_range(stage):
    from pxr import UsdGeom, UsdValidation

    registry = UsdValidation.ValidationRegistry()
    context = UsdValidation.ValidationContext(registry.GetOrLoadAllValidators())
    errors = [f"{e.GetName()}: {e.GetMessage()}" for e in context.Validate(stage)
              if e.GetType() == UsdValidation.ValidationErrorType.Error]
    assert errors == []
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode(), stage.GetTimeCodesPerSecond()) == (1, 48, 24)
    # nothing is marked by hand: the motion is only in time samples
    assert not any(a.GetName().startswith("sgbake:") for p in stage.Traverse() for a in p.GetAttributes())
    pivot = UsdGeom.Xformable(stage.GetPrimAtPath("/World/Geometry/Orbit"))
    assert pivot.TransformMightBeTimeVarying()
    assert not UsdGeom.Xformable(stage.GetPrimAtPath(BLOCK)).TransformMightBeTimeVarying()


@pytest.mark.parametrize("time", [1.0, 7.5, 13.0, 25.0, 48.0])
def test_the_orbiter_circles_the_axis_one_turn_in_48_frames(stage, time):
    from pxr import UsdGeom

    m = np.asarray(UsdGeom.XformCache(time).GetLocalToWorldTransform(stage.GetPrimAtPath(ORBITER)))
    centre = m[3, :3]  # the image of the local origin
    theta = np.radians(7.5 * (time - 1.0))  # rotateY: +X turns towards -Z
    expected = (ORBIT_RADIUS * np.cos(theta), ORBIT_HEIGHT, -ORBIT_RADIUS * np.sin(theta))
    np.testing.assert_allclose(centre, expected, atol=1e-6)
    # and the local origin is the sphere's centre: every point ORBITER_RADIUS from it
    points = _world_points(stage, ORBITER, time)
    np.testing.assert_allclose(np.linalg.norm(points - centre, axis=1), ORBITER_RADIUS, rtol=1e-5)


def _sun_from_map(scene):
    """Radiance-weighted mean direction of the texels brighter than the sky (the sun disk)."""
    from sgbake import sphere

    pixels, _ = read_image(scene.parent / "sky.exr")
    h, w = pixels.shape[:2]
    lum = pixels[..., 1].astype(np.float64)
    weight = np.where(lum > 0.05 * lum.max(), lum, 0.0) * sphere.latlong_solid_angles(w, h)
    d = np.einsum("hw,hwc->c", weight, sphere.latlong_directions(w, h))
    return d / np.linalg.norm(d)


def _shadow_hit(origin, sun, box_lo, box_hi):
    """Where the ray from ``origin`` away from the sun first meets the block or the floor:
    ``("block" | "floor", point)`` (slab test against the block's box)."""
    direction = -sun
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (box_lo - origin) / direction, (box_hi - origin) / direction
    near, far = np.nanmax(np.minimum(t1, t2)), np.nanmin(np.maximum(t1, t2))
    if near <= far and far > 0:
        return "block", origin + near * direction
    return "floor", origin + (origin[1] / sun[1]) * direction


def test_the_orbiters_shadow_sweeps_the_floor_and_crosses_the_block(scene, stage):
    from pxr import UsdGeom

    dome = stage.GetPrimAtPath("/World/Lights/Environment")
    assert not UsdGeom.Xformable(dome).GetOrderedXformOps()  # map directions are world directions
    sun = _sun_from_map(scene)
    assert np.degrees(np.arcsin(sun[1])) > 55  # high: short, clear shadows
    block = _world_points(stage, BLOCK, 1.0)
    lo, hi = block.min(axis=0), block.max(axis=0)
    np.testing.assert_allclose(hi - lo, BLOCK_SIZE, atol=1e-6)
    hits = {}
    for time in range(1, 49):
        centre = np.asarray(UsdGeom.XformCache(time).GetLocalToWorldTransform(stage.GetPrimAtPath(ORBITER)))[3, :3]
        hits[time] = _shadow_hit(centre, sun, lo, hi)
        # the whole shadow on the 6 m floor: its ellipse reaches r / sin(elevation) from its centre
        assert np.all(np.abs(hits[time][1][[0, 2]]) < 3.0 - ORBITER_RADIUS / sun[1])
    assert hits[1][0] == hits[13][0] == "floor" and hits[25][0] == "block"
    assert hits[25][1][1] == pytest.approx(BLOCK_SIZE)  # on the block's top face
    assert np.linalg.norm(hits[1][1] - hits[13][1]) > 1.5  # it sweeps
    on_block = [t for t, (what, _) in hits.items() if what == "block"]
    assert 2 <= len(on_block) <= 8 and on_block == list(range(on_block[0], on_block[-1] + 1))


def _forward_kinematics(rest, arm, time):
    """Points rigidly attached to the wrist, posed by the chain of +Z rotations (numpy).

    Rotations are sampled once a frame; between frames USD slerps the quaternions, which for
    rotations about one axis is the linear interpolation of the angles."""
    heights = np.asarray(arm.joint_heights)
    lo, hi = np.floor(time), np.ceil(time)
    f = time - lo
    angles = np.radians((1 - f) * arm.joint_angles_degrees(lo) + f * arm.joint_angles_degrees(hi))
    q = rest - [0.0, heights[2], 0.0]
    for j in (2, 1, 0):
        c, s = np.cos(angles[j]), np.sin(angles[j])
        q = q @ np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
        q = q + [0.0, heights[j] - (heights[j - 1] if j else 0.0), 0.0]
    return q


def test_usdskel_bends_the_arm_as_the_joint_chain_says(stage):
    from pxr import UsdGeom

    arm = animated.Arm()
    rest = np.asarray(UsdGeom.Mesh(stage.GetPrimAtPath(ARM)).GetPointsAttr().Get(), np.float64)
    np.testing.assert_allclose(_skinned(stage, 1.0), rest, atol=1e-6)  # frame 1 is the bind pose
    # points above the wrist's blend band follow the wrist alone
    tip = rest[:, 1] > arm.joint_heights[2] + arm.blend
    assert tip.sum() > 10
    for time in (13.0, 25.0, 31.5):
        posed = _skinned(stage, time)
        np.testing.assert_allclose(posed[tip], _forward_kinematics(rest[tip], arm, time), atol=2e-5)
        assert np.all(np.isfinite(posed)) and posed[:, 1].min() > -1e-4  # stands on the floor
    top = _skinned(stage, 25.0)[np.argmax(rest[:, 1])]
    assert top[0] < -0.5  # at half a turn the arm is curled over by 90 degrees towards -X
    for time in np.arange(1.0, 49.0, 2.0):
        assert _skinned(stage, time)[:, 1].min() > -1e-4


def test_the_camera_sees_every_object_and_the_shadow_at_every_frame(scene, stage):
    from pxr import Gf, UsdGeom

    camera = UsdGeom.Camera(stage.GetPrimAtPath("/World/Camera"))
    sun = _sun_from_map(scene)
    block = _world_points(stage, BLOCK, 1.0)
    for time in np.arange(1.0, 49.0, 3.0):
        frustum = camera.GetCamera(time).frustum
        to_ndc = frustum.ComputeViewMatrix() * frustum.ComputeProjectionMatrix()
        orbiter = _world_points(stage, ORBITER, time)
        centre = 0.5 * (orbiter.min(axis=0) + orbiter.max(axis=0))
        shadow = _shadow_hit(centre, sun, block.min(axis=0), block.max(axis=0))[1]
        points = np.concatenate([orbiter, block, _skinned(stage, time), shadow[None]])
        ndc = np.array([to_ndc.Transform(Gf.Vec3d(*p)) for p in points[::7]])
        assert np.all(np.abs(ndc[:, :2]) < 0.9), time  # framed with a margin (measured: 0.84)


def test_detail_scales_the_tessellation(tmp_path, stage):
    from pxr import Usd, UsdGeom

    coarse = Usd.Stage.Open(str(build_example("dynamic", tmp_path, detail=0.25)))
    for path in ("/World/Geometry/Floor", ORBITER, ARM):
        n_fine = len(UsdGeom.Mesh(stage.GetPrimAtPath(path)).GetPointsAttr().Get())
        n_coarse = len(UsdGeom.Mesh(coarse.GetPrimAtPath(path)).GetPointsAttr().Get())
        assert 2.0 < n_fine / n_coarse < 5.0, path
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene.usda", "sky.exr"]  # no temporary left


def test_the_arm_is_a_closed_outward_capsule():
    from sgbake.scene import procedural as proc

    arm = animated.Arm()
    mesh = arm.mesh(proc.uv_sphere(1.0, 32, 24))
    p, f, n = mesh.positions, mesh.faces, mesh.normals
    r, length = arm.radius, arm.length
    # every point is r from the axis segment between the two hemisphere centres
    y = np.clip(p[:, 1], r, r + length)
    np.testing.assert_allclose(np.linalg.norm(p - np.stack([0 * y, y, 0 * y], 1), axis=1), r, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    fn = np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]])
    assert np.all(np.sum(fn * n[f].mean(axis=1), axis=1) > 0)  # counter-clockwise about the normal
    volume = np.sum(np.einsum("ij,ij->i", p[f[:, 0]], np.cross(p[f[:, 1]], p[f[:, 2]]))) / 6.0
    exact = np.pi * r * r * length + 4.0 / 3.0 * np.pi * r ** 3
    assert volume == pytest.approx(exact, rel=0.02)  # inscribed: 1.6 % low (a 24-gon alone: 1.1 %)
    assert p[:, 1].min() == pytest.approx(0.0, abs=1e-12)  # it stands on the floor


@given(heights=st.lists(st.floats(-0.2, 1.5), min_size=1, max_size=50))
def test_skin_weights_are_a_partition_of_unity(heights):
    arm = animated.Arm()
    points = np.stack([np.zeros(len(heights)), heights, np.zeros(len(heights))], 1)
    indices, weights = arm.weights(points)
    assert indices.dtype == np.int32 and weights.dtype == np.float32
    assert np.all((indices >= 0) & (indices < len(arm.joints))) and np.all(indices[:, 1] == indices[:, 0] + 1)
    assert np.all(np.isfinite(weights)) and np.all((weights >= 0) & (weights <= 1))
    np.testing.assert_allclose(weights.sum(axis=1), 1.0, atol=1e-6)
    # below the elbow's band only the base moves a point; above the wrist's only the wrist
    y = np.asarray(heights)
    low, high = y < arm.joint_heights[1] - arm.blend, y > arm.joint_heights[2] + arm.blend
    assert np.all(weights[low, 0] == 1) and np.all(indices[low, 0] == 0)
    assert np.all(weights[high, 1] == 1) and np.all(indices[high, 1] == 2)
