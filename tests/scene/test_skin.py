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
              along=40, world_scale=(1.5, 1.5, 1.5)):
    """The arm as a USD file: /World (translated, rotated, scaled) / Arm (SkelRoot) / Skel
    (translated) with Anim (elbow and wrist rotations sampled on frames 1..24), and Mesh
    (its own transform, ignored by UsdSkel) bound with ``element_size`` influences (``rigid``:
    one constant influence, the elbow; ``world_scale`` negative somewhere: a mirror). Returns the
    path."""
    stage = Usd.Stage.CreateNew(str(path))
    stage.SetStartTimeCode(1)
    stage.SetEndTimeCode(24)
    world = UsdGeom.Xform.Define(stage, "/World")
    world.AddTranslateOp().Set(Gf.Vec3d(1.0, 0.5, -2.0))
    world.AddRotateYOp().Set(30.0)
    world.AddScaleOp().Set(Gf.Vec3f(*map(float, world_scale)))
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


def test_skinning_pickles_without_pxr(arm):
    """A Skinning crosses to worker processes: plain arrays, no pxr objects."""
    import pickle

    _, skinning = arm
    copy = pickle.loads(pickle.dumps(skinning))
    for name in ("bind_points", "indices", "weights", "geom_bind", "faces"):
        np.testing.assert_array_equal(getattr(copy, name), getattr(skinning, name))
    assert copy.joints == skinning.joints and copy.sample_times == skinning.sample_times
    assert "pxr" not in pickle.dumps(skinning).decode("latin-1")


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


def _signed_volume(mesh):
    p = mesh.positions[mesh.faces]
    return np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2])).sum() / 6.0


def test_mirrored_skeleton_keeps_outward_winding(tmp_path):
    """A mirror above the SkelRoot (scale -1.5 in x): posed_mesh reverses the winding, so the
    signed volume stays positive, and its normals point outward (away from the arm's axis)."""
    stage = Usd.Stage.Open(str(write_arm(tmp_path / "mirror.usda", world_scale=(-1.5, 1.5, 1.5))))
    skinning = skin.find_skinned(stage)["/World/Arm/Mesh"]
    prim = stage.GetPrimAtPath(skinning.mesh_path)
    transforms, to_world = skin.skinning_transforms(prim, skinning, 9.0)
    assert skin.mirrored(skinning, transforms, to_world)
    mesh = skin.posed_mesh(prim, skinning, 9.0)
    cylinder = np.pi * RADIUS ** 2 * LENGTH * 1.5 ** 3
    assert 0.9 * cylinder < _signed_volume(mesh) < 1.02 * cylinder
    # normals of points on the upper arm (bind x < 0.3, rigid on the shoulder) point away from it
    upper = (skinning.bind_points[:, 0] > 0.05) & (skinning.bind_points[:, 0] < 0.3)
    m = to_world @ transforms[0]
    axis_points = (skinning.bind_points[upper] * [1, 0, 0]) @ m[:3, :3].T + m[:3, 3]
    outward = mesh.positions[upper] - axis_points
    assert (np.einsum("ij,ij->i", outward, mesh.normals[upper]) > 0).all()


# --------------------------------------------------------------------------------------------
# linear blend skinning over random inputs, against USD's UsdSkel.SkinPointsLBS
# --------------------------------------------------------------------------------------------

def _transform(quat, scale, shift):
    """Column-vector ``translate @ rotate @ scale``, from a (non-zero) quaternion (w, x, y, z)."""
    w, x, y, z = np.asarray(quat, float) / np.linalg.norm(quat)
    r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                  [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                  [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    m = np.eye(4)
    m[:3, :3] = r * np.asarray(scale, float)
    m[:3, 3] = shift
    return m


_quats = st.tuples(*[st.floats(-1, 1)] * 4).filter(lambda q: np.linalg.norm(q) > 0.1)
_scales = st.tuples(*[st.floats(0.01, 50.0)] * 3)
_shifts = st.tuples(*[st.floats(-1000.0, 1000.0)] * 3)
_xforms = st.builds(_transform, _quats, _scales, _shifts)


@st.composite
def skinning_cases(draw):
    joints = draw(st.integers(1, 6))
    k = draw(st.integers(1, 4))
    p = draw(st.integers(1, 40))
    seed = draw(st.integers(0, 2 ** 32 - 1))
    rng = np.random.default_rng(seed)
    weights = rng.uniform(0.0, 5.0, (p, k)) * (rng.random((p, k)) < draw(st.floats(0.3, 1.0)))
    transforms = np.stack([draw(_xforms) for _ in range(joints)])
    return (rng.uniform(-10, 10, (p, 3)), rng.integers(0, joints, (p, k)), weights, transforms,
            draw(_xforms))


def _skinning(points, indices, weights, joints):
    total = weights.sum(1, keepdims=True)
    normalised = np.divide(weights, total, out=np.zeros_like(weights), where=total > 0)
    return skin.Skinning("/M", "/S", tuple(f"j{i}" for i in range(joints)), np.asarray(points, float),
                         indices.astype(np.int32), normalised)


@settings(max_examples=80, deadline=None)
@given(skinning_cases())
def test_skin_points_match_usd_lbs(case):
    points, indices, weights, transforms, to_world = case
    skinning = _skinning(points, indices, weights, len(transforms))
    posed = skin.skin_points(skinning, transforms, to_world)
    assert posed.shape == points.shape and np.isfinite(posed).all()
    # USD: float32 points and weights, row-vector matrices, skeleton space; then S in float64
    usd = Vt.Vec3fArray.FromNumpy(points.astype(np.float32))
    xforms = Vt.Matrix4dArray([Gf.Matrix4d(*m.T.ravel().tolist()) for m in transforms])
    assert UsdSkel.SkinPointsLBS(Gf.Matrix4d(1), xforms, Vt.IntArray(indices.ravel().tolist()),
                                 Vt.FloatArray(skinning.weights.ravel().tolist()), indices.shape[1], usd)
    reference = np.array(usd, np.float64) @ to_world[:3, :3].T + to_world[:3, 3]
    # where every weight is zero, sgbake keeps the bind point (USD sends it to the origin)
    still = weights.sum(1) == 0
    reference[still] = points[still] @ to_world[:3, :3].T + to_world[:3, 3]
    # float32 rounding of USD's points and weights, relative to the largest intermediate: over 400
    # examples the error reached 0.25 of this bound (median 0.05)
    scale = (np.abs(transforms[:, :3, :3]).sum(2).max() * np.abs(points).max() + np.abs(transforms[:, :3, 3]).max())
    bound = 4e-7 * (scale * np.abs(to_world[:3, :3]).sum(1).max() + np.abs(to_world[:3, 3]).max() + 1.0)
    assert np.abs(posed - reference).max() <= bound


@settings(max_examples=40, deadline=None)
@given(skinning_cases())
def test_skin_points_match_a_per_point_loop(case):
    """The formula of the module docstring, point by point, for any weights (not normalised)."""
    points, indices, weights, transforms, to_world = case
    skinning = skin.Skinning("/M", "/S", tuple(f"j{i}" for i in range(len(transforms))), points,
                             indices.astype(np.int32), weights)
    posed = skin.skin_points(skinning, transforms, to_world)
    for i, b in enumerate(np.c_[points, np.ones(len(points))]):
        blend = sum(w * transforms[j] for j, w in zip(indices[i], weights[i])) + (1 - weights[i].sum()) * np.eye(4)
        expected = (to_world @ blend @ b)[:3]
        assert np.allclose(posed[i], expected, rtol=1e-9, atol=1e-9 * np.abs(expected).max() + 1e-9)


def test_skin_points_rejects_non_finite_transforms(arm):
    _, skinning = arm
    transforms = np.tile(np.eye(4), (3, 1, 1))
    transforms[1, 0, 3] = np.nan
    with pytest.raises(InputError, match="finite"):
        skin.skin_points(skinning, transforms, np.eye(4))
    with pytest.raises(InputError, match="3 finite"):
        skin.skin_points(skinning, transforms[:2], np.eye(4))


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2 ** 32 - 1), zero_rows=st.integers(0, 5))
def test_unnormalised_weights_pose_as_usd_normalised(tmp_path_factory, seed, zero_rows):
    """Authored weights scaled per point (exporters that skip UsdSkelNormalizeWeights): sgbake
    normalises them; USD's ComputeSkinnedPoints on the same weights normalised by USD's own
    UsdSkel.NormalizeWeights is the reference."""
    rng = np.random.default_rng(seed)
    path = write_arm(tmp_path_factory.mktemp("norm") / "arm.usda", element_size=3)
    stage = Usd.Stage.Open(str(path))
    weights_attr = UsdSkel.BindingAPI(stage.GetPrimAtPath("/World/Arm/Mesh")).GetJointWeightsPrimvar().GetAttr()
    w = np.array(weights_attr.Get(), np.float64).reshape(-1, 3)
    w = w * rng.uniform(0.05, 20.0, (len(w), 1))
    w[:, 2] = rng.uniform(0, 1, len(w)) * (rng.random(len(w)) < 0.3)  # a third influence (on the shoulder)
    w[rng.choice(len(w), zero_rows, replace=False)] = 0.0
    weights_attr.Set(Vt.FloatArray(w.ravel().tolist()))
    skinning = skin.find_skinned(stage)["/World/Arm/Mesh"]
    normalised = Vt.FloatArray(w.ravel().tolist())
    assert UsdSkel.NormalizeWeights(normalised, 3)
    weights_attr.Set(normalised)
    prim = stage.GetPrimAtPath(skinning.mesh_path)
    for time in (6.0, 18.5):
        posed, to_world = skin.posed_points(prim, skinning, time)
        reference = usd_posed(stage, skinning.mesh_path, time)
        still = w.sum(1) == 0
        reference[still] = skinning.bind_points[still] @ to_world[:3, :3].T + to_world[:3, 3]
        assert np.abs(posed - reference).max() <= POSE_TOLERANCE * extent(reference)


# --------------------------------------------------------------------------------------------
# bad input: one line naming <layer>:<prim>
# --------------------------------------------------------------------------------------------

MESH, SKEL, ANIM = "/World/Arm/Mesh", "/World/Arm/Skel", "/World/Arm/Skel/Anim"


def _binding(stage):
    return UsdSkel.BindingAPI(stage.GetPrimAtPath(MESH))


def _set_index(stage, value):
    attr = _binding(stage).GetJointIndicesPrimvar().GetAttr()
    v = list(attr.Get())
    v[7] = value
    attr.Set(Vt.IntArray(v))


def _set_weight(stage, value):
    attr = _binding(stage).GetJointWeightsPrimvar().GetAttr()
    v = list(attr.Get())
    v[3] = value
    attr.Set(Vt.FloatArray(v))


def _truncate(attr, n=2):
    attr.Set(type(attr.Get())(list(attr.Get())[:n]))


def _skeleton(stage):
    return UsdSkel.Skeleton(stage.GetPrimAtPath(SKEL))


def _animation(stage):
    return UsdSkel.Animation(stage.GetPrimAtPath(ANIM))


def _no_animation(stage):
    UsdSkel.BindingAPI(stage.GetPrimAtPath(SKEL)).GetAnimationSourceRel().ClearTargets(True)


def _bind_nan(stage):
    m = list(_skeleton(stage).GetBindTransformsAttr().Get())
    m[1] = Gf.Matrix4d(1).SetTranslate(Gf.Vec3d(float("nan"), 0, 0))
    _skeleton(stage).GetBindTransformsAttr().Set(Vt.Matrix4dArray(m))


def _anim_sample(name, value, time=5.0):
    def edit(stage):
        attr = _animation(stage).GetPrim().GetAttribute(name)
        v = list(attr.Get(time))
        v[1] = value
        attr.Set(type(attr.Get(time))(v), time)
    return edit


def _translations_sampled_nan(stage):
    attr = _animation(stage).GetTranslationsAttr()
    v = list(attr.Get())
    attr.Set(Vt.Vec3fArray(v), 2.0)
    v[2] = Gf.Vec3f(0, float("nan"), 0)
    attr.Set(Vt.Vec3fArray(v), 3.0)


def _weights_sampled(stage):
    attr = _binding(stage).GetJointWeightsPrimvar().GetAttr()
    for time in (3.0, 4.0):
        attr.Set(attr.Get(), time)


BAD = {
    "joint index past the joint order": (lambda s: _set_index(s, 7), MESH,
                                         "jointIndices has 7, out of range for 3 joints"),
    "negative joint index": (lambda s: _set_index(s, -1), MESH, "jointIndices has -1"),
    "bindTransforms missing": (lambda s: _skeleton(s).GetPrim().RemoveProperty("bindTransforms"), SKEL,
                               "no bindTransforms"),
    "bindTransforms wrong length": (lambda s: _truncate(_skeleton(s).GetBindTransformsAttr()), SKEL,
                                    "bindTransforms has 2 matrices for 3 joints"),
    "bindTransforms NaN": (_bind_nan, SKEL, r"bindTransforms\[1\] has NaN"),
    "bindTransforms singular": (lambda s: _skeleton(s).GetBindTransformsAttr().Set(
        Vt.Matrix4dArray([Gf.Matrix4d(1), Gf.Matrix4d(0.0), Gf.Matrix4d(1)])), SKEL, r"bindTransforms\[1\].*singular"),
    "restTransforms wrong length": (lambda s: _truncate(_skeleton(s).GetRestTransformsAttr()), SKEL,
                                    "restTransforms has 2 matrices for 3 joints"),
    "restTransforms missing, no animation": (
        lambda s: (_no_animation(s), _skeleton(s).GetPrim().RemoveProperty("restTransforms")), SKEL,
        "no restTransforms, and no animation poses joint shoulder"),
    "jointIndices wrong length": (lambda s: _truncate(_binding(s).GetJointIndicesPrimvar().GetAttr(), 10), MESH,
                                  "jointIndices has 10 values, expected"),
    "jointWeights wrong length": (lambda s: _truncate(_binding(s).GetJointWeightsPrimvar().GetAttr(), 10), MESH,
                                  "jointWeights has 10 values, expected"),
    "elementSize mismatch": (lambda s: _binding(s).GetJointWeightsPrimvar().SetElementSize(3), MESH,
                             "elementSize 2 and jointWeights elementSize 3"),
    "interpolation mismatch": (lambda s: _binding(s).GetJointWeightsPrimvar().SetInterpolation("constant"), MESH,
                               "interpolation must"),
    "jointWeights missing": (lambda s: s.GetPrimAtPath(MESH).RemoveProperty("primvars:skel:jointWeights"), MESH,
                             "jointWeights is not"),
    "weight NaN": (lambda s: _set_weight(s, float("nan")), MESH, "jointWeights has 1 NaN or infinite"),
    "weight Inf": (lambda s: _set_weight(s, float("inf")), MESH, "jointWeights has 1 NaN or infinite"),
    "weight negative": (lambda s: _set_weight(s, -0.5), MESH, "negative"),
    "geomBindTransform singular": (lambda s: _binding(s).GetGeomBindTransformAttr().Set(
        Gf.Matrix4d(1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1)), MESH, "geomBindTransform is singular"),
    "geomBindTransform NaN": (lambda s: _binding(s).GetGeomBindTransformAttr().Set(
        Gf.Matrix4d(1).SetTranslate(Gf.Vec3d(0, float("inf"), 0))), MESH, "geomBindTransform has NaN"),
    "skel:skeleton to nothing": (lambda s: _binding(s).GetSkeletonRel().SetTargets(["/World/Nothing"]), MESH,
                                 "skel:skeleton targets /World/Nothing, which is not a Skeleton"),
    "skel:animationSource to nothing": (
        lambda s: UsdSkel.BindingAPI(s.GetPrimAtPath(SKEL)).GetAnimationSourceRel().SetTargets(["/World/Arm"]), SKEL,
        "skel:animationSource targets /World/Arm, which is not a SkelAnimation"),
    "skel:joints names a missing joint": (lambda s: _binding(s).CreateJointsAttr(["shoulder", "knee", "wrist"]), MESH,
                                          "skel:joints names knee"),
    "dual-quaternion skinning": (lambda s: _binding(s).CreateSkinningMethodAttr("dualQuaternion"), MESH,
                                 "classicLinear"),
    "animation rotation NaN": (_anim_sample("rotations", Gf.Quatf(float("nan"), 0, 0, 0)), ANIM,
                               "rotations at time 5 has NaN"),
    "animation rotation zero": (_anim_sample("rotations", Gf.Quatf(0, 0, 0, 0)), ANIM, "zero quaternion"),
    "animation translation NaN": (_translations_sampled_nan, ANIM, "translations at time 3 has NaN"),
    "animation scale Inf": (lambda s: _animation(s).GetScalesAttr().Set(
        Vt.Vec3hArray([Gf.Vec3h(1, 1, 1), Gf.Vec3h(float("inf"), 1, 1), Gf.Vec3h(1, 1, 1)])), ANIM,
        "scales has NaN or infinite"),
    "animation translations wrong length": (lambda s: _truncate(_animation(s).GetTranslationsAttr()), ANIM,
                                            "translations has 2 values for 3 joints"),
    "animation rotations missing": (lambda s: _animation(s).GetPrim().RemoveProperty("rotations"), ANIM,
                                    "rotations is not authored"),
    "time-sampled weights": (_weights_sampled, MESH, "jointWeights is time-sampled"),
}


@pytest.fixture(scope="module")
def arm_file(tmp_path_factory):
    return write_arm(tmp_path_factory.mktemp("bad") / "arm.usda")


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_bindings_raise_one_line(arm_file, tmp_path, case):
    edit, prim, message = BAD[case]
    path = tmp_path / "bad.usda"
    path.write_bytes(arm_file.read_bytes())  # a layer of its own: the registry shares open layers
    bad = Usd.Stage.Open(str(path))
    edit(bad)
    with pytest.raises(InputError, match=message) as info:
        skin.find_skinned(bad)
    text = str(info.value)
    assert "\n" not in text
    assert info.value.path == f"{bad.GetRootLayer().realPath}:{prim}"


def test_the_unedited_arm_file_reads(arm_file):
    """The bad cases' starting point is good (so each error above is its edit's)."""
    assert list(skin.find_skinned(Usd.Stage.Open(str(arm_file)))) == [MESH]


# --------------------------------------------------------------------------------------------
# occluder spheres: fitted in the bind pose, following their joints
# --------------------------------------------------------------------------------------------

#: Fit and evaluation settings of the sphere tests (a few seconds; docs/decisions/092 used the
#: defaults and a denser arm).
FIT = dict(count=16, method="optimized", samples=20000, rays=8000, iterations=40, seed=0)
EVALUATE = dict(seed=2, points=96, directions=512, volume_samples=60000, surface_samples_count=40000)
#: Measured at frames 1, 13 and 24 (elbow 0, 60, 115 degrees), 16 spheres: visibility error mean
#: 0.0060 / 0.0062 / 0.0101, uncovered volume 0.038 / 0.037 / 0.034 (decision 092, a denser arm
#: and the default settings: 0.0032 / 0.0063 / 0.0106). Bounds: 1.5x the worst.
VISIBILITY_BOUND = 0.015
UNCOVERED_BOUND = 0.06
#: All spheres on the shoulder (no joint following): 0.130 at 60 degrees, 0.265 at 115.
RIGID_FLOOR = 0.1


@pytest.fixture(scope="module")
def arm_spheres(arm):
    from sgbake.io.meshes import mesh_from_usd
    from sgbake.occluders.fit import fit_spheres
    from sgbake.occluders.params import SphereFitParams

    pytest.importorskip("embreex")
    stage, skinning = arm
    prim = stage.GetPrimAtPath(skinning.mesh_path)
    bind = mesh_from_usd(prim, 1.0, world_points=skinning.bind_points)
    fitted = fit_spheres(bind, SphereFitParams(**FIT), evaluate=False)
    return fitted.spheres, skin.sphere_joints(fitted.spheres, skinning)


def test_sphere_joints_follow_the_segment_they_sit_on(arm, arm_spheres):
    """Spheres on the upper arm (x < 0.35) follow the shoulder, on the forearm (0.65 < x < 0.85)
    the elbow, on the hand (x > 1.15) the wrist: the dominant joint of the weights there."""
    _, skinning = arm
    spheres, joints = arm_spheres
    assert joints.dtype == np.int32 and joints.shape == (len(spheres),)
    x = spheres[:, 0]
    for lo, hi, joint in ((-1, 0.35, 0), (0.65, 0.85, 1), (1.15, 9, 2)):
        inside = (x > lo) & (x < hi)
        assert inside.any() and (joints[inside] == joint).all()


@pytest.mark.parametrize("frame", [1, 13, 24])
def test_posed_spheres_stand_in_for_the_posed_mesh(arm, arm_spheres, frame):
    from sgbake.occluders.metrics import evaluate_spheres

    stage, skinning = arm
    spheres, joints = arm_spheres
    prim = stage.GetPrimAtPath(skinning.mesh_path)
    transforms, to_world = skin.skinning_transforms(prim, skinning, frame)
    posed = skin.posed_mesh(prim, skinning, frame)
    report = evaluate_spheres(posed, pose_joint_spheres(spheres, joints, transforms, to_world), **EVALUATE)
    assert report["visibility_error_mean"] <= VISIBILITY_BOUND
    assert report["volume_uncovered"] <= UNCOVERED_BOUND
    if frame == 24:
        rigid = pose_joint_spheres(spheres, np.zeros_like(joints), transforms, to_world)
        assert evaluate_spheres(posed, rigid, **EVALUATE)["visibility_error_mean"] >= RIGID_FLOOR


@settings(max_examples=60, deadline=None)
@given(st.lists(_xforms, min_size=1, max_size=4), _xforms, st.integers(0, 2 ** 32 - 1))
def test_pose_joint_spheres_is_pose_spheres_per_joint(transforms, to_world, seed):
    """Each sphere posed as :func:`pose_spheres` poses it under its joint's full matrix; the
    posed sphere encloses the transformed sphere's surface (exact for uniform scales)."""
    from sgbake.occluders.pose import pose_spheres

    rng = np.random.default_rng(seed)
    transforms = np.stack(transforms)
    spheres = np.c_[rng.uniform(-5, 5, (6, 3)), rng.uniform(0.01, 2.0, 6)]
    joints = rng.integers(0, len(transforms), 6)
    posed = pose_joint_spheres(spheres, joints, transforms, to_world)
    d = rng.normal(size=(200, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    for i, (sphere, joint) in enumerate(zip(spheres, joints)):
        m = to_world @ transforms[joint]
        np.testing.assert_allclose(posed[i], pose_spheres(sphere[None], m)[0], rtol=1e-12, atol=1e-9)
        surface = (sphere[:3] + sphere[3] * d) @ m[:3, :3].T + m[:3, 3]
        assert (np.linalg.norm(surface - posed[i, :3], axis=1) <= posed[i, 3] * (1 + 1e-9) + 1e-9).all()


def test_pose_joint_spheres_rejects_bad_joints():
    from sgbake.errors import UsageError

    with pytest.raises(UsageError, match="joints must be 1 indices into 2"):
        pose_joint_spheres(np.zeros((1, 4)), [2], np.tile(np.eye(4), (2, 1, 1)), np.eye(4))
    with pytest.raises(UsageError, match="finite"):
        pose_joint_spheres(np.zeros((1, 4)), [0], np.full((1, 4, 4), np.nan), np.eye(4))


def _tube(radius, y0, pitch, around, base=0):
    """A capped tube along +X from 0 to 1 at height ``y0``: rings every ``pitch``; ``(points,
    triangles + base)``."""
    x = np.arange(0.0, 1.0 + 1e-9, pitch)
    a = np.linspace(0.0, 2.0 * np.pi, around, endpoint=False)
    xx, aa = np.meshgrid(x, a, indexing="ij")
    points = np.stack([xx, y0 + radius * np.cos(aa), radius * np.sin(aa)], -1).reshape(-1, 3)
    points = np.concatenate([points, [[0.0, y0, 0.0], [x[-1], y0, 0.0]]])
    i, j = np.meshgrid(np.arange(len(x) - 1), np.arange(around), indexing="ij")
    a0 = (i * around + j).ravel()
    a1 = (i * around + (j + 1) % around).ravel()
    k = np.arange(around)
    last = (len(x) - 1) * around
    faces = np.concatenate([np.stack([a0, a1, a1 + around], 1), np.stack([a0, a1 + around, a0 + around], 1),
                            np.stack([np.full(around, len(points) - 2), (k + 1) % around, k], 1),
                            np.stack([np.full(around, len(points) - 1), last + k, last + (k + 1) % around], 1)])
    return points, faces + base


@pytest.mark.parametrize("gap, pitch", [(0.01, 0.15), (0.01, 0.3), (0.03, 0.3)])
def test_sphere_joints_ignore_a_finely_tessellated_neighbour(gap, pitch):
    """A coarse arm (rings every ``pitch``, radius 0.1, joint 0) beside a finely tessellated
    torso (joint 1) ``gap`` away: spheres inscribed in the arm follow the arm. The bind vertex
    nearest the centre is often the torso's (decision 092: 13-27 of these 50 spheres), a vote of
    the points within 1.5 radii worse (20-50); the rays see only the arm."""
    pytest.importorskip("embreex")
    from scipy.spatial import cKDTree

    arm, arm_faces = _tube(0.1, 0.0, pitch, 8)
    torso, torso_faces = _tube(0.3, -(0.1 + gap + 0.3), 0.02, 64, base=len(arm))
    points = np.concatenate([arm, torso])
    indices = np.r_[np.zeros(len(arm)), np.ones(len(torso))].astype(np.int32)[:, None]
    skinning = skin.Skinning("/M", "/S", ("arm", "torso"), points, indices, np.ones((len(points), 1)),
                             faces=np.concatenate([arm_faces, torso_faces]))
    spheres = np.c_[np.linspace(0.05, 0.95, 50), np.zeros((50, 2)), np.full(50, 0.09)]
    assert (skin.sphere_joints(spheres, skinning) == 0).all()
    _, nearest = cKDTree(points).query(spheres[:, :3])
    assert (indices[nearest, 0] == 1).sum() >= 10  # the alternative this rule replaced fails here


def test_instanced_skel_roots_are_skinned_per_instance(arm_file, tmp_path):
    """Two instanceable references to the arm's SkelRoot: both instance-proxy meshes are found
    (Usd.TraverseInstanceProxies) and each poses as USD poses it, under its own transform."""
    stage = Usd.Stage.CreateNew(str(tmp_path / "instances.usda"))
    for name, shift in (("A", (0.0, 0.0, 0.0)), ("B", (3.0, 0.0, 1.0))):
        holder = UsdGeom.Xform.Define(stage, f"/{name}")
        holder.AddTranslateOp().Set(Gf.Vec3d(*shift))
        inner = stage.DefinePrim(f"/{name}/Arm")
        inner.GetReferences().AddReference(str(arm_file), "/World/Arm")
        inner.SetInstanceable(True)
    stage.GetRootLayer().Save()
    found = skin.find_skinned(stage)
    assert sorted(found) == ["/A/Arm/Mesh", "/B/Arm/Mesh"]
    posed = {}
    for path, skinning in found.items():
        prim = stage.GetPrimAtPath(path)
        assert prim.IsInstanceProxy()
        posed[path], _ = skin.posed_points(prim, skinning, 16.0)
        reference = usd_posed(stage, path, 16.0)
        assert np.abs(posed[path] - reference).max() <= POSE_TOLERANCE * extent(reference)
    shift = posed["/B/Arm/Mesh"] - posed["/A/Arm/Mesh"]
    np.testing.assert_allclose(shift, np.broadcast_to([3.0, 0.0, 1.0], shift.shape), atol=1e-9)


def test_a_stage_without_skel_roots_has_no_skinned_meshes(tmp_path):
    stage = Usd.Stage.CreateNew(str(tmp_path / "plain.usda"))
    UsdGeom.Mesh.Define(stage, "/Mesh").CreatePointsAttr([(0, 0, 0), (1, 0, 0), (0, 1, 0)])
    assert skin.find_skinned(stage) == {}
