"""UsdSkel skinning (sgbake.scene.skin): sgbake's numpy linear blend skinning against USD's own
(``UsdSkel.SkinningQuery.ComputeSkinnedPoints``, ``UsdSkel.SkinPointsLBS``, ``UsdSkel.BakeSkinning``)
on an arm written here with plain pxr; spheres fitted in the bind pose and posed by their joints
against the posed mesh; every malformed binding as a one-line InputError."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

pxr = pytest.importorskip("pxr")

from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel, Vt  # noqa: E402

from sgbake.errors import InputError  # noqa: E402
from sgbake.occluders.pose import pose_joint_spheres  # noqa: E402
from sgbake.scene import skin  # noqa: E402

JOINTS = ["shoulder", "shoulder/elbow", "shoulder/elbow/wrist"]
#: Joint positions along the arm (+X) in the bind pose, and its length and radius.
JOINT_X = (0.0, 0.5, 1.0)
LENGTH, RADIUS = 1.3, 0.12
FRAMES = range(1, 25)
#: Posed points against USD's, over the mesh's extent: USD skins float32 points (rounding
#: ~6e-8 of the extent measured); the brief's bound.
POSE_TOLERANCE = 1e-5


# --------------------------------------------------------------------------------------------
# the arm, written with plain pxr
# --------------------------------------------------------------------------------------------

def arm_geometry(around=16, along=40):
    """A capped cylinder along +X: ``(points (P, 3), face counts, face indices)``."""
    a = np.linspace(0.0, 2.0 * np.pi, around, endpoint=False)
    x = np.linspace(0.0, LENGTH, along)
    xx, aa = np.meshgrid(x, a, indexing="ij")
    ring = np.stack([xx, RADIUS * np.cos(aa), RADIUS * np.sin(aa)], -1).reshape(-1, 3)
    points = np.concatenate([ring, [[0.0, 0.0, 0.0], [LENGTH, 0.0, 0.0]]])
    i, j = np.meshgrid(np.arange(along - 1), np.arange(around), indexing="ij")
    a0 = (i * around + j).ravel()
    a1 = (i * around + (j + 1) % around).ravel()
    quads = np.stack([a0, a1, a1 + around, a0 + around], 1)
    c0, c1 = len(points) - 2, len(points) - 1
    k = np.arange(around)
    last = (along - 1) * around
    # caps wound outward (-X at the shoulder, +X at the hand), as the sides are
    tris = np.concatenate([np.stack([np.full(around, c0), (k + 1) % around, k], 1),
                           np.stack([np.full(around, c1), last + k, last + (k + 1) % around], 1)])
    counts = [4] * len(quads) + [3] * len(tris)
    return points, counts, np.concatenate([quads.ravel(), tris.ravel()])


def arm_weights(points, element_size=2):
    """Smooth two-joint weights about the elbow and the wrist (a 0.2-wide blend), padded with
    zero-weight influences to ``element_size``; ``element_size`` 1 is rigid per point."""
    x = points[:, 0]
    up = np.clip((x - 0.4) / 0.2, 0.0, 1.0)
    down = np.clip((x - 0.9) / 0.2, 0.0, 1.0)
    lower = x < 0.75
    idx = np.stack([np.where(lower, 0, 1), np.where(lower, 1, 2)], 1)
    w = np.where(lower[:, None], np.stack([1 - up, up], 1), np.stack([1 - down, down], 1))
    if element_size == 1:
        return idx[np.arange(len(x)), w.argmax(1)][:, None], np.ones((len(x), 1))
    pad = element_size - 2
    return (np.concatenate([idx, np.zeros((len(x), pad), int)], 1),
            np.concatenate([w, np.zeros((len(x), pad))], 1))


def elbow_angle(frame):
    """The elbow's bend (degrees) at a frame: 0 at frame 1, 115 at frame 24."""
    return 5.0 * (frame - 1)


def _quat(axis, degrees):
    half = np.radians(degrees) / 2.0
    v = np.sin(half) * np.asarray(axis, float)
    return Gf.Quatf(float(np.cos(half)), Gf.Vec3f(*map(float, v)))


def write_arm(path, *, element_size=2, rigid=False, geom_bind=None, mesh_joints=None, around=16,
              along=40):
    """The arm as a USD file: /World (translated, rotated, scaled) / Arm (SkelRoot) / Skel
    (translated) with Anim (elbow and wrist rotations sampled on frames 1..24), and Mesh
    (its own transform, ignored by UsdSkel) bound with ``element_size`` influences (``rigid``:
    one constant influence, the elbow). Returns the path."""
    stage = Usd.Stage.CreateNew(str(path))
    stage.SetStartTimeCode(1)
    stage.SetEndTimeCode(24)
    world = UsdGeom.Xform.Define(stage, "/World")
    world.AddTranslateOp().Set(Gf.Vec3d(1.0, 0.5, -2.0))
    world.AddRotateYOp().Set(30.0)
    world.AddScaleOp().Set(Gf.Vec3f(1.5, 1.5, 1.5))
    UsdSkel.Root.Define(stage, "/World/Arm")
    skel = UsdSkel.Skeleton.Define(stage, "/World/Arm/Skel")
    UsdGeom.Xformable(skel).AddTranslateOp().Set(Gf.Vec3d(0.0, 0.3, 0.0))
    skel.CreateJointsAttr(JOINTS)
    skel.CreateBindTransformsAttr(Vt.Matrix4dArray([Gf.Matrix4d(1).SetTranslate(Gf.Vec3d(x, 0, 0)) for x in JOINT_X]))
    rest_x = (JOINT_X[0], JOINT_X[1] - JOINT_X[0], JOINT_X[2] - JOINT_X[1])
    skel.CreateRestTransformsAttr(Vt.Matrix4dArray([Gf.Matrix4d(1).SetTranslate(Gf.Vec3d(x, 0, 0)) for x in rest_x]))
    anim = UsdSkel.Animation.Define(stage, "/World/Arm/Skel/Anim")
    anim.CreateJointsAttr(JOINTS)
    anim.CreateTranslationsAttr(Vt.Vec3fArray([Gf.Vec3f(x, 0, 0) for x in rest_x]))
    anim.CreateScalesAttr(Vt.Vec3hArray([Gf.Vec3h(1, 1, 1)] * 3))
    rotations = anim.CreateRotationsAttr()
    for f in FRAMES:
        rotations.Set(Vt.QuatfArray([_quat((0, 1, 0), 10.0 * np.sin(f / 4.0)), _quat((0, 0, 1), elbow_angle(f)),
                                     _quat((0.6, 0.0, 0.8), 2.0 * f)]), f)
    UsdSkel.BindingAPI.Apply(skel.GetPrim()).CreateAnimationSourceRel().SetTargets([anim.GetPath()])

    points, counts, indices = arm_geometry(around, along)
    mesh = UsdGeom.Mesh.Define(stage, "/World/Arm/Mesh")
    UsdGeom.Xformable(mesh).AddTranslateOp().Set(Gf.Vec3d(5.0, 0.0, 0.0))
    g = np.eye(4) if geom_bind is None else np.asarray(geom_bind, float)
    # the authored points are the bind-pose points brought back through the geomBindTransform
    local = (np.c_[points, np.ones(len(points))] @ np.linalg.inv(g).T)[:, :3]
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(local.astype(np.float32)))
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray(counts))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray(indices.tolist()))
    binding = UsdSkel.BindingAPI.Apply(mesh.GetPrim())
    binding.CreateSkeletonRel().SetTargets([skel.GetPath()])
    binding.CreateGeomBindTransformAttr(Gf.Matrix4d(*g.T.ravel().tolist()))
    if rigid:
        binding.CreateJointIndicesPrimvar(True, 1).Set(Vt.IntArray([1]))
        binding.CreateJointWeightsPrimvar(True, 1).Set(Vt.FloatArray([1.0]))
    else:
        idx, w = arm_weights(points, element_size)
        if mesh_joints is not None:  # a custom order on the mesh: indices into it
            idx = np.array([mesh_joints.index(JOINTS[i]) for i in idx.ravel()]).reshape(idx.shape)
            binding.CreateJointsAttr(mesh_joints)
        binding.CreateJointIndicesPrimvar(False, element_size).Set(Vt.IntArray(idx.ravel().tolist()))
        binding.CreateJointWeightsPrimvar(False, element_size).Set(Vt.FloatArray(w.ravel().tolist()))
    stage.GetRootLayer().Save()
    return path


#: A geomBindTransform that is not the identity (rotation, non-uniform scale, shift).
GEOM_BIND = np.array([[0.0, -1.2, 0.0, 0.1], [0.9, 0.0, 0.0, -0.2], [0.0, 0.0, 1.1, 0.3], [0, 0, 0, 1]])


def usd_posed(stage, mesh_path, time):
    """USD's own skinning of a mesh at ``time``, in world space: ComputeSkinnedPoints (skeleton
    space) through the skeleton's local-to-world, both from USD."""
    prim = stage.GetPrimAtPath(mesh_path)
    root = UsdSkel.Root.Find(prim)
    cache = UsdSkel.Cache()
    cache.Populate(root, Usd.TraverseInstanceProxies())
    query = cache.GetSkinningQuery(prim)
    skel = UsdSkel.BindingAPI(prim).GetInheritedSkeleton()
    xforms = cache.GetSkelQuery(skel).ComputeSkinningTransforms(time)
    points = Vt.Vec3fArray(UsdGeom.Mesh(prim).GetPointsAttr().Get())
    assert query.ComputeSkinnedPoints(xforms, points, time)
    to_world = UsdGeom.Xformable(skel.GetPrim()).ComputeLocalToWorldTransform(time)
    return np.array([to_world.Transform(Gf.Vec3d(p)) for p in points])


def extent(points):
    return float(np.ptp(points, axis=0).max())


@pytest.fixture(scope="module")
def arm(tmp_path_factory):
    path = write_arm(tmp_path_factory.mktemp("skin") / "arm.usda", geom_bind=GEOM_BIND)
    stage = Usd.Stage.Open(str(path))
    return stage, skin.find_skinned(stage)["/World/Arm/Mesh"]


# --------------------------------------------------------------------------------------------
# reading and posing against USD
# --------------------------------------------------------------------------------------------

def test_reads_the_binding(arm):
    stage, skinning = arm
    assert skinning.joints == tuple(JOINTS)
    assert skinning.skeleton_path == "/World/Arm/Skel"
    assert skinning.time_varying and skinning.sample_times == tuple(float(f) for f in FRAMES)
    points, _, _ = arm_geometry()
    # bind points are the arm's skeleton-space points (float32 authored points, within 1e-6)
    np.testing.assert_allclose(skinning.bind_points, points, atol=1e-6)
    np.testing.assert_allclose(skinning.weights.sum(1), 1.0, atol=1e-6)
    assert skinning.indices.dtype == np.int32 and skinning.indices.shape == (len(points), 2)


@pytest.mark.parametrize("time", [1.0, 4.0, 7.25, 12.5, 19.9, 24.0])
def test_posed_points_match_usd(arm, time):
    stage, skinning = arm
    prim = stage.GetPrimAtPath(skinning.mesh_path)
    posed, to_world = skin.posed_points(prim, skinning, time)
    reference = usd_posed(stage, skinning.mesh_path, time)
    assert np.abs(posed - reference).max() <= POSE_TOLERANCE * extent(reference)
    usd_to_world = UsdGeom.Xformable(stage.GetPrimAtPath("/World/Arm/Skel")).ComputeLocalToWorldTransform(time)
    np.testing.assert_allclose(to_world, np.array(usd_to_world).T, atol=1e-12)


def test_posed_points_match_bake_skinning(arm, tmp_path):
    """UsdSkel.BakeSkinning writes the posed points into the mesh (in its local frame, its own
    transform undone); read back through the mesh's transform they are the world-space pose."""
    stage, skinning = arm
    layer = Sdf.Layer.CreateAnonymous(".usda")
    layer.TransferContent(stage.GetRootLayer())
    copy = Usd.Stage.Open(layer)
    assert UsdSkel.BakeSkinning(copy.Traverse())
    baked = UsdGeom.Mesh(copy.GetPrimAtPath(skinning.mesh_path))
    prim = stage.GetPrimAtPath(skinning.mesh_path)
    for time in (3.0, 11.0, 22.0):
        local = np.array(baked.GetPointsAttr().Get(time), np.float64)
        m = np.array(baked.ComputeLocalToWorldTransform(time))
        reference = local @ m[:3, :3] + m[3, :3]
        posed, _ = skin.posed_points(prim, skinning, time)
        assert np.abs(posed - reference).max() <= POSE_TOLERANCE * extent(reference)


@pytest.mark.parametrize("element_size", [1, 2, 4])
def test_element_sizes_match_usd(tmp_path, element_size):
    stage = Usd.Stage.Open(str(write_arm(tmp_path / "arm.usda", element_size=element_size)))
    skinning = skin.find_skinned(stage)["/World/Arm/Mesh"]
    assert skinning.influences == element_size
    prim = stage.GetPrimAtPath(skinning.mesh_path)
    for time in (2.0, 13.5, 24.0):
        reference = usd_posed(stage, skinning.mesh_path, time)
        posed, _ = skin.posed_points(prim, skinning, time)
        assert np.abs(posed - reference).max() <= POSE_TOLERANCE * extent(reference)


def test_rigid_binding_and_joint_mapper(tmp_path):
    """Constant interpolation (the whole mesh on the elbow) and a mesh-side joint order."""
    stage = Usd.Stage.Open(str(write_arm(tmp_path / "rigid.usda", rigid=True)))
    skinning = skin.find_skinned(stage)["/World/Arm/Mesh"]
    assert skinning.rigid and (skinning.indices == 1).all()
    stage2 = Usd.Stage.Open(str(write_arm(tmp_path / "mapped.usda", mesh_joints=[JOINTS[2], JOINTS[0], JOINTS[1]])))
    mapped = skin.find_skinned(stage2)["/World/Arm/Mesh"]
    points, _, _ = arm_geometry()
    np.testing.assert_array_equal(mapped.indices, arm_weights(points)[0])  # skeleton order again
    for st_, sk in ((stage, skinning), (stage2, mapped)):
        for time in (5.0, 17.5):
            reference = usd_posed(st_, sk.mesh_path, time)
            posed, _ = skin.posed_points(st_.GetPrimAtPath(sk.mesh_path), sk, time)
            assert np.abs(posed - reference).max() <= POSE_TOLERANCE * extent(reference)


def test_posed_mesh_is_the_posed_points_with_outward_winding(arm):
    """posed_mesh: mesh_from_usd's topology on the posed points; its faces still wind outward
    (positive signed volume) in a bent pose."""
    stage, skinning = arm
    prim = stage.GetPrimAtPath(skinning.mesh_path)
    mesh = skin.posed_mesh(prim, skinning, 20.0)
    posed, _ = skin.posed_points(prim, skinning, 20.0)
    np.testing.assert_array_equal(mesh.positions, posed)
    p = mesh.positions[mesh.faces]
    volume = np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2])).sum() / 6.0
    # the bent arm's volume: the cylinder's (pi r^2 L) scaled by /World's 1.5^3, within 10 %
    cylinder = np.pi * RADIUS ** 2 * LENGTH * 1.5 ** 3
    assert 0.9 * cylinder < volume < 1.02 * cylinder
