"""The animated parts of the ``dynamic`` example, authored with plain pxr.

:func:`sgbake.scene.compose.write_scene` writes the static scene (map, floor, block, materials,
camera) with the moving meshes as ordinary meshes; :func:`animate` then gives them their motion in
the same file, as any USD tool would author it:

* the orbiter (a rigid mesh) is reparented under a pivot ``Xform`` whose ``xformOp:rotateY`` is
  sampled every frame, one turn over the frame range; its own ``xformOp:translate`` (radius,
  height) is static, so its centre runs a horizontal circle;
* the arm (one capsule) is reparented under a ``SkelRoot`` with a ``Skeleton`` of three joints in a
  chain and a ``SkelAnimation`` of per-frame joint rotations about +Z, bound by
  ``UsdSkelBindingAPI`` with two influences per point (linear blend skinning; Magnenat-Thalmann et
  al. 1988, and the UsdSkel specification, "Skinning" in the OpenUSD documentation).

Every animated attribute also holds a default value equal to its first frame, so a reader that
ignores time sees the first frame. Nothing is marked ``sgbake:dynamic``: the reader detects the
time samples.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from sgbake.io.meshes import Mesh

#: Frame range and rate of the example's stage (``startTimeCode``, ``endTimeCode``,
#: ``timeCodesPerSecond``): two seconds at 24 frames per second.
START_FRAME, END_FRAME, FPS = 1, 48, 24.0


@dataclasses.dataclass(frozen=True)
class Orbit:
    """A rigid mesh circling the +Y axis: ``angle(t) = 360 deg * (t - start) / period``.

    ``prim`` names the mesh :func:`write_scene` wrote under ``/World/Geometry`` (translated to
    ``(radius, height, 0)``); the pivot ``/World/Geometry/<pivot>`` at the origin turns it.
    """

    prim: str = "Orbiter"
    pivot: str = "Orbit"
    period: float = 48.0

    def angle_degrees(self, t):
        """Rotation about +Y at frame ``t``, degrees (USD ``rotateY``: +X turns towards -Z)."""
        return 360.0 * (np.asarray(t, np.float64) - START_FRAME) / self.period


@dataclasses.dataclass(frozen=True)
class Arm:
    """A capsule of ``radius`` standing on the floor, skinned to a chain of three joints.

    The joints sit on the capsule's axis at ``joint_heights`` (the base at the centre of the
    bottom hemisphere, so bending at the base rolls that hemisphere on itself and the arm stays on
    the floor). Each joint bends about +Z by ``amplitudes[j] * wave_j(u)``, ``u = (t - start) /
    period``: the base sways (``sin 2 pi u``), elbow and wrist curl (``sin^2 pi u``); all are zero
    at the first frame, so frame 1 is the bind pose.
    """

    prim: str = "Arm"
    root: str = "ArmRig"
    radius: float = 0.12
    length: float = 1.0
    joint_heights: tuple = (0.12, 0.52, 0.87)
    amplitudes: tuple = (20.0, 55.0, 35.0)
    period: float = 48.0
    #: half width of the band about the elbow and the wrist over which two joints share a point
    blend: float = 0.08

    joints = ("Base", "Base/Elbow", "Base/Elbow/Wrist")

    def joint_angles_degrees(self, t):
        """Local rotation about +Z of each joint at frame(s) ``t``: ``(..., 3)`` degrees."""
        u = (np.asarray(t, np.float64) - START_FRAME) / self.period
        waves = np.stack([np.sin(2 * np.pi * u), np.sin(np.pi * u) ** 2, np.sin(np.pi * u) ** 2], -1)
        return waves * np.asarray(self.amplitudes, np.float64)

    def mesh(self, sphere: Mesh) -> Mesh:
        """The capsule, from a unit UV sphere's topology (``proc.uv_sphere(1, rings, segments)``).

        Each ring of the sphere at polar angle ``theta`` goes to arc length ``s = theta / pi * S``
        along the capsule's profile (top pole to bottom pole, ``S = pi r + length``), so rings are
        evenly spaced along the arm and the skinned body bends smoothly; seam, poles, UVs and the
        counter-clockwise order are the sphere's (the map is monotone).
        """
        r, length = self.radius, self.length
        d = sphere.positions / np.linalg.norm(sphere.positions, axis=1, keepdims=True)
        theta = np.arccos(np.clip(d[:, 1], -1.0, 1.0))
        phi = np.arctan2(d[:, 0], d[:, 2])
        s = theta / np.pi * (np.pi * r + length)
        cap = 0.5 * np.pi * r
        # polar angle of the normal from +Y: caps are quarter circles, the body is vertical
        alpha = np.where(s < cap, s / r, np.where(s <= cap + length, 0.5 * np.pi, 0.5 * np.pi + (s - cap - length) / r))
        centre_y = np.where(s < cap, r + length, np.where(s <= cap + length, r + length - (s - cap), r))
        normals = np.stack([np.sin(alpha) * np.sin(phi), np.cos(alpha), np.sin(alpha) * np.cos(phi)], -1)
        positions = normals * r + np.stack([np.zeros_like(s), centre_y, np.zeros_like(s)], -1)
        return Mesh(positions, sphere.faces, normals, sphere.uvs, name=self.prim, source="procedural:capsule",
                    normals_from_source=True)

    def weights(self, positions):
        """Two influences per point: ``(indices (V, 2) int32, weights (V, 2) float32)``.

        A point takes the joint below it, except within ``blend`` of the elbow or the wrist, where a
        smoothstep hands it from the lower joint to the upper one (weights sum to 1).
        """
        y = np.asarray(positions, np.float64)[:, 1]
        upper = np.asarray(self.joint_heights[1:], np.float64)
        nearest = np.argmin(np.abs(y[:, None] - upper[None, :]), axis=1)  # 0: elbow, 1: wrist
        x = np.clip((y - upper[nearest] + self.blend) / (2.0 * self.blend), 0.0, 1.0)
        share = x * x * (3.0 - 2.0 * x)
        indices = np.stack([nearest, nearest + 1], -1).astype(np.int32)
        return indices, np.stack([1.0 - share, share], -1).astype(np.float32)


def animate(path, orbit: Orbit, arm: Arm) -> Path:
    """Give the orbiter and the arm of the scene at ``path`` their motion; rewrites ``path``.

    ``path`` is a scene :func:`sgbake.scene.compose.write_scene` wrote (the caller passes a
    temporary file and renames it, so nothing partial is published). Sets the stage's frame range
    and rate.
    """
    from pxr import Sdf, Usd

    path = Path(path)
    layer = Sdf.Layer.OpenAsAnonymous(str(path))
    stage = Usd.Stage.Open(layer)
    stage.SetStartTimeCode(START_FRAME)
    stage.SetEndTimeCode(END_FRAME)
    stage.SetTimeCodesPerSecond(FPS)
    stage.SetFramesPerSecond(FPS)
    _author_orbit(stage, orbit)
    _author_arm(stage, arm)
    layer.Export(str(path))
    return path


def _frames():
    return range(START_FRAME, END_FRAME + 1)


def _reparent(stage, prim_path: str, parent_path: str):
    from pxr import Usd

    editor = Usd.NamespaceEditor(stage)
    if not (editor.ReparentPrim(stage.GetPrimAtPath(prim_path), stage.GetPrimAtPath(parent_path))
            and editor.ApplyEdits()):
        raise RuntimeError(f"cannot move {prim_path} under {parent_path}")


def _author_orbit(stage, orbit: Orbit):
    """``/World/Geometry/<pivot>``: rotateY sampled every frame; the orbiter moves under it."""
    from pxr import UsdGeom

    pivot = UsdGeom.Xform.Define(stage, f"/World/Geometry/{orbit.pivot}")
    op = pivot.AddRotateYOp()
    op.Set(float(orbit.angle_degrees(START_FRAME)))
    for t in _frames():
        op.Set(float(orbit.angle_degrees(t)), t)
    _reparent(stage, f"/World/Geometry/{orbit.prim}", str(pivot.GetPath()))


def _author_arm(stage, arm: Arm):
    """SkelRoot, Skeleton (bind and rest transforms), SkelAnimation, and the arm mesh bound to
    them (joint indices and weights as constant-size primvars, identity geomBindTransform)."""
    from pxr import Gf, UsdSkel, Vt

    root_path = f"/World/Geometry/{arm.root}"
    UsdSkel.Root.Define(stage, root_path)
    _reparent(stage, f"/World/Geometry/{arm.prim}", root_path)

    heights = np.asarray(arm.joint_heights, np.float64)
    local = np.diff(heights, prepend=0.0)  # each joint's offset from its parent
    skeleton = UsdSkel.Skeleton.Define(stage, f"{root_path}/Skeleton")
    skeleton.CreateJointsAttr(list(arm.joints))
    skeleton.CreateBindTransformsAttr(Vt.Matrix4dArray([_translation(0.0, y, 0.0) for y in heights]))
    skeleton.CreateRestTransformsAttr(Vt.Matrix4dArray([_translation(0.0, y, 0.0) for y in local]))

    anim = UsdSkel.Animation.Define(stage, f"{root_path}/Motion")
    anim.CreateJointsAttr(list(arm.joints))
    anim.CreateTranslationsAttr(Vt.Vec3fArray([Gf.Vec3f(0.0, float(y), 0.0) for y in local]))
    anim.CreateScalesAttr(Vt.Vec3hArray([Gf.Vec3h(1.0, 1.0, 1.0)] * len(arm.joints)))
    rotations = anim.CreateRotationsAttr()
    rotations.Set(_z_rotations(arm.joint_angles_degrees(START_FRAME)))
    for t in _frames():
        rotations.Set(_z_rotations(arm.joint_angles_degrees(t)), t)
    UsdSkel.BindingAPI.Apply(skeleton.GetPrim()).CreateAnimationSourceRel().SetTargets([anim.GetPath()])

    mesh_prim = stage.GetPrimAtPath(f"{root_path}/{arm.prim}")
    points = np.asarray(mesh_prim.GetAttribute("points").Get(), np.float64)
    indices, weights = arm.weights(points)
    binding = UsdSkel.BindingAPI.Apply(mesh_prim)
    binding.CreateSkeletonRel().SetTargets([skeleton.GetPath()])
    binding.CreateJointIndicesPrimvar(False, 2).Set(Vt.IntArray.FromNumpy(indices.reshape(-1)))
    binding.CreateJointWeightsPrimvar(False, 2).Set(Vt.FloatArray.FromNumpy(weights.reshape(-1)))
    binding.CreateGeomBindTransformAttr(Gf.Matrix4d(1.0))


def _translation(x, y, z):
    from pxr import Gf

    return Gf.Matrix4d(1.0).SetTranslate(Gf.Vec3d(float(x), float(y), float(z)))


def _z_rotations(degrees):
    """Unit quaternions ``(cos a/2, 0, 0, sin a/2)`` of rotations by ``degrees`` about +Z."""
    from pxr import Gf, Vt

    half = np.radians(np.asarray(degrees, np.float64)) * 0.5
    return Vt.QuatfArray([Gf.Quatf(float(math.cos(h)), 0.0, 0.0, float(math.sin(h))) for h in half])
