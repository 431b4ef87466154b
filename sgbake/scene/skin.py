"""Meshes skinned by a UsdSkel skeleton: the binding read through USD's API, the posing in numpy.

:func:`find_skinned` reads every skinned ``UsdGeom.Mesh`` of a stage once (``UsdSkel.Cache``,
``Populate`` and ``ComputeSkelBindings`` under each ``SkelRoot``, instance proxies included) into
a :class:`Skinning`: the mesh's points through its ``geomBindTransform`` (the bind pose in
skeleton space), and per point ``K`` joint indices (in the skeleton's joint order, after the
mesh's ``skel:joints`` mapper) and weights, normalised per point. Every frame,
:func:`skinning_transforms` asks USD for the skeleton's skinning transforms at a time code
(``UsdSkel.SkeletonQuery.ComputeSkinningTransforms``: joint skeleton-space transform times the
inverse bind transform, the animation interpolated by USD) and the skeleton's local-to-world;
:func:`skin_points` poses the points by linear blend skinning (Magnenat-Thalmann et al. 1988;
the UsdSkel documentation, "Skinning a Point"):

    p_world = S (sum_k w_k T_{j_k}) b + S (1 - sum_k w_k) b

with ``b`` the bind point, ``T_j`` joint ``j``'s skinning transform and ``S`` the skeleton's
local-to-world, all column-vector 4x4 (``p' = M p``, the transpose of USD's ``GfMatrix4d``). For
normalised weights the second term is zero and this is UsdSkel's ``classicLinear`` skinning; a
point whose weights are all zero stays at its bind point in skeleton space (UsdSkel would move
it to the skeleton's origin). The mesh's own transform is not used: UsdSkel poses skinned points
in skeleton space and carries them with the skeleton. Against USD's own skinning
(``UsdSkel.SkinningQuery.ComputeSkinnedPoints`` and ``UsdSkel.BakeSkinning``), the posed points
agree within 1.1e-7 of the mesh's extent (47 time codes on and between samples, four bindings:
the float32 rounding of USD's points; tests/scene/test_skin.py holds 1e-5).

Occluder spheres of a skinned mesh are fitted once to its bind pose (skeleton space) and each
follows one joint (:func:`sphere_joints`; :func:`sgbake.occluders.pose.pose_joint_spheres` poses
them). docs/skinning.md has the formulas and measured bounds, docs/decisions/092 the choice of
joint.

Bad bindings raise :class:`~sgbake.errors.InputError` naming ``<layer>:<prim>`` in one line.
"""

from __future__ import annotations

import dataclasses

import numba
import numpy as np

from sgbake.errors import InputError

#: Negative weights down to this are rounding in an exporter's normalisation, clamped to zero;
#: below it a weight is an error (a blend with negative weights leaves the joints' hull).
WEIGHT_ROUNDING = 1e-6
#: A 3x3 part whose |det| is below this times its largest singular value cubed is singular (a
#: flattened mesh, or a bind transform with no inverse): float64 rounding of a rotation-scale
#: product stays near 1e-16 of it.
SINGULAR = 1e-9
#: Rays per sphere that find the surface it stands for (sphere_joints): 4 pi / 32 sr each.
JOINT_RAYS = 32


@dataclasses.dataclass(frozen=True, eq=False)
class Skinning:
    """How one mesh is skinned; plain arrays, picklable, no pxr objects.

    Attributes
    ----------
    mesh_path, skeleton_path : str
        Prim paths of the mesh and of its ``UsdSkel.Skeleton``.
    joints : tuple of str
        The skeleton's joint order (``joints`` attribute); indices below are into it.
    bind_points : ndarray of shape (P, 3), float64
        The mesh's points through its ``geomBindTransform``: skeleton space at the bind pose,
        where the mesh's occluder spheres live.
    indices : ndarray of shape (P, K), int32
        Joint of each of a point's ``K`` influences (a constant, rigid binding is repeated for
        every point).
    weights : ndarray of shape (P, K), float64
        Influence weights, normalised per point (all zero where the authored ones sum to zero).
    rigid : bool
        The binding has constant interpolation (one set of influences for the whole mesh).
    time_varying : bool
        The animation or the skeleton's transform (or an ancestor's) has time samples.
    sample_times : tuple of float
        The time codes of those samples, sorted.
    geom_bind : ndarray of shape (4, 4), float64
        The ``geomBindTransform``, column-vector form.
    faces : ndarray of shape (F, 3), int64
        The prim's polygons fan-triangulated over ``bind_points`` (as authored, before any UV
        split); :func:`sphere_joints` casts rays at them.
    source : str
        ``<layer>:<mesh prim>`` for messages.
    """

    mesh_path: str
    skeleton_path: str
    joints: tuple
    bind_points: np.ndarray
    indices: np.ndarray
    weights: np.ndarray
    rigid: bool = False
    time_varying: bool = False
    sample_times: tuple = ()
    geom_bind: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(4))
    faces: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 3), np.int64))
    source: str = ""

    @property
    def joint_count(self) -> int:
        return len(self.joints)

    @property
    def influences(self) -> int:
        """``K``, influences per point."""
        return int(self.indices.shape[1])


@dataclasses.dataclass(frozen=True)
class _Skeleton:
    """What :func:`find_skinned` needs of one validated skeleton."""

    path: str
    joints: tuple
    time_varying: bool
    sample_times: tuple


# --------------------------------------------------------------------------------------------
# posing (arrays only: numpy and numba, no pxr)
# --------------------------------------------------------------------------------------------

def skin_points(skinning: Skinning, transforms, skel_to_world) -> np.ndarray:
    """World positions ``(P, 3)`` float64 of ``skinning``'s bind points by linear blend skinning.

    ``transforms (J, 4, 4)`` are the skeleton's skinning transforms and ``skel_to_world (4, 4)``
    its local-to-world, column-vector form (:func:`skinning_transforms`). Computes
    ``S (sum_k w_k T_k) b + S (1 - sum_k w_k) b`` (module docstring) in a numba loop over the
    points: 10 000 points of 4 influences in 0.3 ms, as fast as USD's ``ComputeSkinnedPoints``
    (numpy's gathers took 4-9 ms; medians, load average 5 on the shared 2-core machine).
    """
    t = np.asarray(transforms, np.float64)
    s = np.asarray(skel_to_world, np.float64)
    j = skinning.joint_count
    if t.shape != (j, 4, 4) or not np.isfinite(t).all():
        raise InputError(f"skinning transforms must be {j} finite 4x4 matrices, got shape {t.shape}",
                         skinning.source)
    if s.shape != (4, 4) or not np.isfinite(s).all():
        raise InputError(f"skeleton-to-world must be a finite 4x4 matrix, got shape {s.shape}", skinning.source)
    world = np.ascontiguousarray(s[:3, :] @ t)  # (J, 3, 4): S T_j, rows of the world position
    return _blend_points(world, np.ascontiguousarray(s[:3, :]), np.ascontiguousarray(skinning.indices),
                         np.ascontiguousarray(skinning.weights, np.float64),
                         np.ascontiguousarray(skinning.bind_points, np.float64))


@numba.njit(cache=True)
def _blend_points(world, still, indices, weights, bind):
    """``sum_k w_k world[j_k] b + (1 - sum_k w_k) still b`` per point (3x4 matrices, b
    homogeneous)."""
    n, k_count = weights.shape
    out = np.empty((n, 3))
    for p in range(n):
        b0, b1, b2 = bind[p, 0], bind[p, 1], bind[p, 2]
        for r in range(3):
            rest = 1.0
            x = 0.0
            for k in range(k_count):
                w = weights[p, k]
                if w != 0.0:
                    j = indices[p, k]
                    rest -= w
                    x += w * (world[j, r, 0] * b0 + world[j, r, 1] * b1 + world[j, r, 2] * b2 + world[j, r, 3])
            out[p, r] = x + rest * (still[r, 0] * b0 + still[r, 1] * b1 + still[r, 2] * b2 + still[r, 3])
    return out


def sphere_joints(spheres, skinning: Skinning) -> np.ndarray:
    """The joint ``(M,)`` int32 each of ``spheres (M, 4)`` (fitted to the bind pose,
    ``skinning.bind_points``, skeleton space) follows.

    From each centre, :data:`JOINT_RAYS` rays in spherical-Fibonacci directions hit the bind-pose
    surface (Embree, ``skinning.faces``); each hit votes its barycentrically interpolated weights
    with weight ``1 / distance^2``, and the joint of the largest total wins. A sphere's centre lies
    inside the part of the mesh it stands for, so its rays meet that part's surface first, however
    the mesh is tessellated and whatever lies beyond it. Where no ray hits (no faces, an open
    mesh), the dominant joint of the nearest bind point. docs/decisions/092-skinned-occluders.md
    has the measurements against the nearest point and a vote of the points near the sphere.
    """
    from scipy.spatial import cKDTree

    s = np.asarray(spheres, np.float64).reshape(-1, 4)
    if s.size and not np.isfinite(s).all():
        raise InputError("occluder spheres contain NaN or infinite values", skinning.source)
    totals = np.zeros((len(s), skinning.joint_count))
    if len(s) and len(skinning.faces):
        _vote_by_rays(s[:, :3], skinning, totals)
    out = totals.argmax(axis=1).astype(np.int32)
    missed = totals.sum(axis=1) <= 0.0
    if missed.any():
        _, i = cKDTree(skinning.bind_points).query(s[missed, :3])
        out[missed] = skinning.indices[i, skinning.weights[i].argmax(axis=1)]
    return out


def _vote_by_rays(centres, skinning: Skinning, totals):
    """Add each centre's ray votes (sphere_joints) into ``totals (M, J)``."""
    from sgbake.io.meshes import Mesh
    from sgbake.sphere import fibonacci_directions
    from sgbake.visibility.rays import RayScene

    p, faces = skinning.bind_points, skinning.faces
    scene = RayScene([Mesh(p, faces, np.zeros_like(p))])
    d = np.tile(fibonacci_directions(JOINT_RAYS), (len(centres), 1))
    o = np.repeat(centres, JOINT_RAYS, axis=0)
    geom, prim, dist = scene.first_hit(o, d)
    hit = (geom >= 0) & np.isfinite(dist) & (dist > 0.0)
    tri = faces[prim[hit]]
    x = o[hit] + dist[hit, None] * d[hit]
    a, b, c = p[tri[:, 0]], p[tri[:, 1]], p[tri[:, 2]]
    n = np.cross(b - a, c - a)
    area2 = np.maximum((n * n).sum(axis=1), 1e-300)
    bary = np.stack([(np.cross(c - b, x - b) * n).sum(axis=1), (np.cross(a - c, x - c) * n).sum(axis=1),
                     (np.cross(b - a, x - a) * n).sum(axis=1)], axis=1) / area2[:, None]
    bary = np.clip(bary, 0.0, 1.0)  # float32 hits land a rounding outside their triangle
    vote = 1.0 / dist[hit] ** 2
    rows = np.repeat(np.arange(len(centres)), JOINT_RAYS)[hit]
    for corner in range(3):
        v = tri[:, corner]
        for k in range(skinning.influences):
            np.add.at(totals, (rows, skinning.indices[v, k]), vote * bary[:, corner] * skinning.weights[v, k])


# --------------------------------------------------------------------------------------------
# USD: reading the bindings, posing at a time code
# --------------------------------------------------------------------------------------------

def _layer(stage) -> str:
    layer = stage.GetRootLayer()
    return layer.realPath or layer.identifier


def _when(time):
    """A ``Usd.TimeCode``: None is the earliest time (the first sample, else the default)."""
    from pxr import Usd

    if time is None:
        return Usd.TimeCode.EarliestTime()
    return time if isinstance(time, Usd.TimeCode) else Usd.TimeCode(float(time))


def find_skinned(stage) -> dict:
    """Mesh prim path -> :class:`Skinning` of every ``UsdGeom.Mesh`` a skeleton skins.

    Skinning follows UsdSkel: meshes under a ``SkelRoot`` (instance proxies included) bound to
    a ``Skeleton`` by ``skel:skeleton`` (on the mesh or an ancestor) with joint influences; a
    mesh bound only to blend shapes is not listed, and blend shapes are not applied.

    Raises
    ------
    InputError
        ``<layer>:<prim>: ...`` for a binding or skeleton that cannot be skinned: a relationship
        to nothing, missing or mis-sized ``bindTransforms`` / ``restTransforms``, influences of
        the wrong length or element size, joint indices past the joint order, NaN/Inf weights,
        bind transforms or animation samples, a singular ``geomBindTransform``, dual-quaternion
        skinning.
    """
    from pxr import Usd, UsdGeom, UsdSkel

    from sgbake.usd.diagnostics import capture

    layer = _layer(stage)
    predicate = Usd.TraverseInstanceProxies()
    out = {}
    skeletons = {}
    for prim in stage.Traverse(predicate):
        if not prim.IsA(UsdSkel.Root):
            continue
        _check_targets(prim, predicate, layer)
        root = UsdSkel.Root(prim)
        cache = UsdSkel.Cache()
        with capture():
            cache.Populate(root, predicate)
            bindings = cache.ComputeSkelBindings(root, predicate)
        for binding in bindings:
            skel = binding.GetSkeleton()
            path = str(skel.GetPrim().GetPath())
            if path not in skeletons:
                skeletons[path] = _read_skeleton(skel, cache.GetSkelQuery(skel), layer)
            for query in binding.GetSkinningTargets():
                mesh = query.GetPrim()
                if mesh.IsA(UsdGeom.Mesh) and str(mesh.GetPath()) not in out:
                    skinning = _read_mesh(mesh, query, skeletons[path], layer)
                    if skinning is not None:
                        out[skinning.mesh_path] = skinning
    return out


def _check_targets(root, predicate, layer):
    """``skel:skeleton`` to a prim that is no Skeleton, ``skel:animationSource`` to one that is
    no SkelAnimation (USD warns and skins nothing, or poses the rest pose)."""
    from pxr import Usd, UsdSkel

    wanted = (("skel:skeleton", UsdSkel.Skeleton, "Skeleton"),
              ("skel:animationSource", UsdSkel.Animation, "SkelAnimation"))
    stage = root.GetStage()
    for prim in Usd.PrimRange(root, predicate):
        for name, schema, what in wanted:
            rel = prim.GetRelationship(name)
            if not rel:
                continue
            for target in rel.GetTargets():
                found = stage.GetPrimAtPath(target)
                if not (found and found.IsA(schema)):
                    raise InputError(f"{name} targets {target}, which is not a {what}",
                                     f"{layer}:{prim.GetPath()}")


def _read_skeleton(skel, query, layer) -> _Skeleton:
    """Validate one skeleton (joints, bind and rest transforms, its animation) for skinning.
    ``skel`` is the binding's skeleton (an instance proxy under an instance: its transform is the
    instance's), ``query`` its skeleton query (shared by instances: its skeleton may be the
    prototype's)."""
    from pxr import UsdSkel

    where = f"{layer}:{skel.GetPrim().GetPath()}"
    joints = tuple(str(j) for j in (skel.GetJointsAttr().Get() or ()))
    if not joints:
        raise InputError("Skeleton has no joints", where)
    ok, reason = UsdSkel.Topology(list(joints)).Validate()
    if not ok:
        raise InputError(f"joints do not form a hierarchy: {reason}", where)
    bind = _matrices(skel.GetBindTransformsAttr(), len(joints), "bindTransforms", where, required=True)
    for j, m in enumerate(bind):
        if _singular(m[:3, :3]):
            raise InputError(f"bindTransforms[{j}] ({joints[j]}) is singular (no inverse)", where)
    rest = _matrices(skel.GetRestTransformsAttr(), len(joints), "restTransforms", where, required=False)
    anim = query.GetAnimQuery()
    covered = set()
    if anim:
        covered = _check_animation(anim.GetPrim(), layer)
    if rest is None and not set(joints) <= covered:
        missing = next(j for j in joints if j not in covered)
        raise InputError(f"no restTransforms, and no animation poses joint {missing}", where)
    moving, times = _transform_samples(skel.GetPrim())
    times.update(float(t) for t in (anim.GetJointTransformTimeSamples() if anim else ()))
    varying = moving or (bool(anim) and anim.JointTransformsMightBeTimeVarying())
    return _Skeleton(str(skel.GetPrim().GetPath()), joints, bool(varying), tuple(sorted(times)))


def _transform_samples(prim):
    """``(might vary, time samples)`` of the xformOps of ``prim`` and its ancestors: what moves
    the skeleton's local-to-world."""
    from pxr import UsdGeom

    varying, times = False, set()
    while prim and not prim.IsPseudoRoot():
        xformable = UsdGeom.Xformable(prim)
        if xformable:
            varying = varying or xformable.TransformMightBeTimeVarying()
            times.update(float(t) for t in xformable.GetTimeSamples())
        prim = prim.GetParent()
    return varying, times


def _matrices(attr, count, name, where, *, required):
    """An attribute's ``(count, 4, 4)`` matrices (row-vector, as authored), checked; None when
    unauthored and not ``required``."""
    value = attr.Get() if attr else None
    if value is None:
        if required:
            raise InputError(f"Skeleton has no {name} (UsdSkel needs them to skin)", where)
        return None
    m = np.asarray(value, np.float64).reshape(-1, 4, 4)
    if len(m) != count:
        raise InputError(f"{name} has {len(m)} matrices for {count} joints", where)
    if not np.isfinite(m).all():
        bad = int(np.flatnonzero(~np.isfinite(m).reshape(len(m), -1).all(axis=1))[0])
        raise InputError(f"{name}[{bad}] has NaN or infinite values", where)
    return m


def _singular(a) -> bool:
    sigma = np.linalg.svd(a, compute_uv=False)
    return not sigma[0] > 0.0 or abs(np.linalg.det(a)) <= SINGULAR * sigma[0] ** 3


def _check_animation(prim, layer) -> set:
    """Check a SkelAnimation's translations, rotations and scales at every time sample (sized to
    its joints, finite, non-zero quaternions); returns the names of the joints it poses."""
    from pxr import UsdSkel

    where = f"{layer}:{prim.GetPath()}"
    anim = UsdSkel.Animation(prim)
    if not anim:
        return set()
    joints = [str(j) for j in (anim.GetJointsAttr().Get() or ())]
    for attr in (anim.GetTranslationsAttr(), anim.GetRotationsAttr(), anim.GetScalesAttr()):
        name = attr.GetName()
        times = list(attr.GetTimeSamples())
        if not times and not attr.HasAuthoredValue():
            raise InputError(f"{name} is not authored (UsdSkel composes joint transforms from "
                             f"translations, rotations and scales)", where)
        for when in times or [None]:
            value = attr.Get() if when is None else attr.Get(when)
            n = 0 if value is None else len(value)
            at = "" if when is None else f" at time {when:g}"
            if n != len(joints):
                raise InputError(f"{name}{at} has {n} values for {len(joints)} joints", where)
            v = np.asarray(value, np.float64).reshape(n, -1) if n else np.zeros((0, 3))
            if not np.isfinite(v).all():
                raise InputError(f"{name}{at} has NaN or infinite values", where)
            if name == "rotations" and (np.linalg.norm(v, axis=1) == 0.0).any():
                raise InputError(f"{name}{at} has a zero quaternion", where)
    return set(joints)


def _single_sample(attr, where):
    """Fail for a binding attribute with several time samples (sgbake reads the binding once)."""
    if attr and attr.GetNumTimeSamples() > 1:
        raise InputError(f"{attr.GetName()} is time-sampled ({attr.GetNumTimeSamples()} samples); "
                         f"sgbake skins a fixed binding and follows the skeleton's animation only", where)


def _read_mesh(prim, query, skeleton: _Skeleton, layer):
    """One mesh's :class:`Skinning` (None when it has no joint influences: blend shapes only)."""
    from pxr import Usd, UsdGeom, UsdSkel

    where = f"{layer}:{prim.GetPath()}"
    indices_pv, weights_pv = query.GetJointIndicesPrimvar(), query.GetJointWeightsPrimvar()
    if not indices_pv.IsDefined() and not weights_pv.IsDefined():
        return None
    if query.GetSkinningMethod() != UsdSkel.Tokens.classicLinear:
        raise InputError(f"skel:skinningMethod is {query.GetSkinningMethod()}; sgbake skins with "
                         f"classicLinear (linear blend) only", where)
    points_attr = UsdGeom.Mesh(prim).GetPointsAttr()
    for attr in (points_attr, indices_pv.GetAttr(), weights_pv.GetAttr(), query.GetGeomBindTransformAttr()):
        _single_sample(attr, where)
    first = Usd.TimeCode.EarliestTime()
    points = points_attr.Get(first)
    if points is None or len(points) == 0:
        raise InputError("mesh has no points", where)
    points = np.asarray(points, np.float64).reshape(-1, 3)
    if not np.isfinite(points).all():
        raise InputError("points have NaN or infinite coordinates", where)
    indices, weights, rigid = _influences(query, indices_pv, weights_pv, len(points), first, where)
    local = query.GetJointOrder()
    if local is not None:
        names = [str(j) for j in local]
        missing = [j for j in names if j not in skeleton.joints]
        if missing:
            raise InputError(f"skel:joints names {missing[0]}, not a joint of {skeleton.path}", where)
        mapping = np.array([skeleton.joints.index(j) for j in names], np.int32)
    else:
        mapping = np.arange(len(skeleton.joints), dtype=np.int32)
    if indices.size and (indices.min() < 0 or indices.max() >= len(mapping)):
        bad = int(indices.max()) if indices.max() >= len(mapping) else int(indices.min())
        raise InputError(f"jointIndices has {bad}, out of range for {len(mapping)} joints", where)
    geom_bind = _geom_bind(query, first, where)
    bind_points = points @ geom_bind[:3, :3].T + geom_bind[:3, 3]
    return Skinning(str(prim.GetPath()), skeleton.path, skeleton.joints, bind_points,
                    mapping[indices].astype(np.int32), weights, rigid, skeleton.time_varying,
                    skeleton.sample_times, geom_bind, _triangles(prim, len(points), first, where), where)


def _triangles(prim, n_points, when, where):
    """The mesh's polygons fan-triangulated, ``(F, 3)`` int64 over its points, checked."""
    from pxr import UsdGeom

    from sgbake.io.meshes import _fan_triangulate

    mesh = UsdGeom.Mesh(prim)
    counts = mesh.GetFaceVertexCountsAttr().Get(when)
    indices = mesh.GetFaceVertexIndicesAttr().Get(when)
    if not counts or not indices:
        raise InputError("mesh has no faces", where)
    corners = np.asarray(indices, np.int64)
    if corners.min() < 0 or corners.max() >= n_points:
        raise InputError(f"faceVertexIndices reach {int(corners.max())}, out of range for {n_points} points", where)
    faces, _ = _fan_triangulate(counts, corners, where)
    return faces


def _influences(query, indices_pv, weights_pv, n_points, when, where):
    """``(indices (P, K) int, weights (P, K) float64 normalised, rigid)`` of a binding, checked."""
    from pxr import UsdGeom

    if not (indices_pv.IsDefined() and weights_pv.IsDefined()):
        have, lack = ("jointIndices", "jointWeights") if indices_pv.IsDefined() else ("jointWeights", "jointIndices")
        raise InputError(f"primvars:skel:{have} is authored but primvars:skel:{lack} is not", where)
    size, size_w = indices_pv.GetElementSize(), weights_pv.GetElementSize()
    if size != size_w or size < 1:
        raise InputError(f"jointIndices elementSize {size} and jointWeights elementSize {size_w} "
                         f"must be equal and at least 1", where)
    interp, interp_w = indices_pv.GetInterpolation(), weights_pv.GetInterpolation()
    if interp != interp_w or interp not in (UsdGeom.Tokens.constant, UsdGeom.Tokens.vertex):
        raise InputError(f"jointIndices ({interp}) and jointWeights ({interp_w}) interpolation must "
                         f"both be vertex or both constant", where)
    indices = np.asarray(indices_pv.ComputeFlattened(when) or [], np.int64)
    weights = np.asarray(weights_pv.ComputeFlattened(when) or [], np.float64)
    rigid = interp == UsdGeom.Tokens.constant
    expected = size if rigid else size * n_points
    for name, values in (("jointIndices", indices), ("jointWeights", weights)):
        if values.size != expected:
            per = f"elementSize {size}" if rigid else f"{n_points} points x elementSize {size}"
            raise InputError(f"{name} has {values.size} values, expected {expected} ({per})", where)
    if not np.isfinite(weights).all():
        raise InputError(f"jointWeights has {int((~np.isfinite(weights)).sum())} NaN or infinite values", where)
    if weights.min() < -WEIGHT_ROUNDING:
        raise InputError(f"jointWeights has negative values (down to {weights.min():g})", where)
    weights = np.maximum(weights, 0.0).reshape(-1, size)
    indices = indices.reshape(-1, size)
    if rigid:
        indices = np.repeat(indices, n_points, axis=0)
        weights = np.repeat(weights, n_points, axis=0)
    total = weights.sum(axis=1, keepdims=True)
    weights = np.divide(weights, total, out=np.zeros_like(weights), where=total > 0.0)
    return indices, weights, rigid


def _geom_bind(query, when, where) -> np.ndarray:
    """The ``geomBindTransform`` in column-vector form, finite and invertible."""
    m = np.array(query.GetGeomBindTransform(when), np.float64).T
    if not np.isfinite(m).all():
        raise InputError("skel:geomBindTransform has NaN or infinite values", where)
    if _singular(m[:3, :3]):
        raise InputError("skel:geomBindTransform is singular (it flattens the mesh)", where)
    return m


def skinning_transforms(prim, skinning: Skinning, time=None):
    """``(transforms (J, 4, 4), skel_to_world (4, 4))``, float64 column-vector form, of the
    skeleton skinning ``skinning``'s mesh at ``time`` (a ``Usd.TimeCode`` or number; None: the
    earliest time); ``prim`` is any prim of the stage (the mesh's). USD interpolates the
    animation (``ComputeSkinningTransforms``, about 50 us with the query built here)."""
    from pxr import UsdGeom, UsdSkel

    from sgbake.usd.diagnostics import capture

    when = _when(time)
    stage = prim.GetStage()
    where = f"{_layer(stage)}:{skinning.skeleton_path}"
    skel = UsdSkel.Skeleton(stage.GetPrimAtPath(skinning.skeleton_path))
    if not skel:
        raise InputError("no Skeleton at this path", where)
    with capture() as diagnostics:
        xforms = UsdSkel.Cache().GetSkelQuery(skel).ComputeSkinningTransforms(when)
    t = np.array(xforms, np.float64).reshape(-1, 4, 4)
    problems = diagnostics.warnings()
    if len(t) != skinning.joint_count or problems or not np.isfinite(t).all():
        detail = problems[0].message if problems else f"{len(t)} finite transforms for {skinning.joint_count} joints"
        raise InputError(f"cannot pose the skeleton at time {when.GetValue():g}: {detail}", where)
    to_world = np.array(UsdGeom.Xformable(skel.GetPrim()).ComputeLocalToWorldTransform(when), np.float64).T
    return np.ascontiguousarray(t.transpose(0, 2, 1)), to_world


def posed_points(prim, skinning: Skinning, time=None):
    """``(points (P, 3) world, skel_to_world (4, 4))`` of the skinned mesh ``prim`` at ``time``:
    :func:`skinning_transforms` then :func:`skin_points`."""
    transforms, to_world = skinning_transforms(prim, skinning, time)
    return skin_points(skinning, transforms, to_world), to_world


def mirrored(skinning: Skinning, transforms, skel_to_world) -> bool:
    """Whether the map from the authored points to the posed ones reverses orientation at most
    points (sign of ``det(S (sum_k w_k T_k + (1 - sum_k w_k) I) G)`` per point, ``G`` the
    geomBindTransform): a mirror in the skeleton's transform, the geomBindTransform or a
    negatively scaled joint."""
    t = np.asarray(transforms, np.float64)[:, :3, :3]
    w = skinning.weights
    blend = (1.0 - w.sum(axis=1))[:, None, None] * np.eye(3)
    for k in range(w.shape[1]):
        blend = blend + w[:, k, None, None] * t[skinning.indices[:, k]]
    det = np.linalg.det(blend) * np.linalg.det(np.asarray(skel_to_world, np.float64)[:3, :3]) \
        * np.linalg.det(skinning.geom_bind[:3, :3])
    return bool((det < 0.0).sum() * 2 > det.size)


def posed_mesh(prim, skinning: Skinning, time=None):
    """The skinned mesh ``prim`` at ``time`` as a world-space :class:`sgbake.io.meshes.Mesh`:
    :func:`sgbake.io.meshes.mesh_from_usd` of the :func:`posed_points`, its winding reversed
    (and normals negated) when the pose is :func:`mirrored`, so triangles stay
    counter-clockwise about the outward normal. Normals come from the posed faces."""
    from sgbake.io.meshes import Mesh, mesh_from_usd

    transforms, to_world = skinning_transforms(prim, skinning, time)
    points = skin_points(skinning, transforms, to_world)
    mesh = mesh_from_usd(prim, _when(time), world_points=points)
    if not mirrored(skinning, transforms, to_world):
        return mesh
    # area-weighted vertex normals of the reversed faces are exactly the negated ones
    return Mesh(mesh.positions, mesh.faces[:, ::-1].copy(), -mesh.normals, mesh.uvs, mesh.name,
                mesh.source, mesh.normals_from_source)
