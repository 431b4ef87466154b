"""Animated scenes: the stage's time codes, which prims move and why, and the scene posed at a time.

A prim moves when its transform or an ancestor's has time samples (``xformOp`` samples,
``UsdGeom.Xformable.TransformMightBeTimeVarying``), when its points are time sampled, or when it
is skinned by a UsdSkel skeleton (:mod:`sgbake.scene.skin`). The bake reads every prim once, at
the stage's start time code (its first sample when the stage authors no range), and bakes nothing
that depends on the time: a moving prim's self-occlusion and occluder spheres live in its own frame
(docs/animation.md). :class:`ScenePoser` then poses the meshes read once at any time code, which
is what ``sgbake render --time`` / ``--frames`` does per frame.

Times outside the stage's range are clamped, as USD holds the first and last samples there, with
a warning (:meth:`Timeline.clamp`).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from sgbake.errors import InputError, UsageError


@dataclasses.dataclass(frozen=True)
class Timeline:
    """The stage's time codes.

    Attributes
    ----------
    start, end : float
        ``startTimeCode`` / ``endTimeCode`` when authored, else the first and last time sample of
        what moves (0, 0 for a still scene).
    per_second : float
        ``timeCodesPerSecond`` (USD's fallback 24).
    authored : bool
        Whether the root layer authors the range.
    animated : bool
        Whether anything read from the scene moves.
    """

    start: float = 0.0
    end: float = 0.0
    per_second: float = 24.0
    authored: bool = False
    animated: bool = False

    def clamp(self, time: float):
        """``(time, warning)``: ``time`` held inside ``[start, end]`` as USD holds the end samples;
        ``warning`` says so when it moved (None otherwise). NaN or infinite times are a
        :class:`UsageError`."""
        time = float(time)
        if not math.isfinite(time):
            raise UsageError(f"--time must be a finite time code, got {time}")
        if not self.animated or self.start <= time <= self.end:
            return time, None
        held = min(max(time, self.start), self.end)
        return held, (f"time {time:g} is outside the stage's time codes {self.start:g}..{self.end:g}; "
                      f"rendering {held:g} (USD holds the first and last samples)")

    def to_json(self) -> dict:
        return dataclasses.asdict(self)


def _sample_range(samples) -> tuple:
    return (min(samples), max(samples)) if samples else (0.0, 0.0)


def transform_motion(prim):
    """The path of ``prim`` or the nearest ancestor whose transform is time sampled (None when
    the prim's world transform holds still)."""
    from pxr import UsdGeom

    while prim and prim.GetPath().pathString != "/":
        xformable = UsdGeom.Xformable(prim)
        if xformable and xformable.TransformMightBeTimeVarying():
            return str(prim.GetPath())
        prim = prim.GetParent()
    return None


def transform_samples(prim, memo: dict | None = None) -> list:
    """Every time sample of the xformOps of ``prim`` and its ancestors, checked finite.
    ``memo`` (prim path -> its samples and its ancestors') keeps what one read has checked, so
    meshes under one animated ancestor read its samples once.

    Raises
    ------
    InputError
        A sample holds NaN or infinity (named by layer, prim and op).
    """
    from pxr import UsdGeom

    memo = {} if memo is None else memo
    if not prim or prim.GetPath().pathString == "/":
        return []
    key = str(prim.GetPath())
    if key not in memo:
        times = set(transform_samples(prim.GetParent(), memo))
        xformable = UsdGeom.Xformable(prim)
        for op in (xformable.GetOrderedXformOps() if xformable else []):
            attr = op.GetAttr()
            for t in attr.GetTimeSamples():
                if not np.all(np.isfinite(np.asarray(attr.Get(t), np.float64))):
                    layer = prim.GetStage().GetRootLayer()
                    raise InputError(f"{attr.GetName()} has a non-finite time sample at {t:g}",
                                     f"{layer.realPath or layer.identifier}:{prim.GetPath()}")
                times.add(float(t))
        memo[key] = sorted(times)
    return memo[key]


def points_motion(prim) -> bool:
    """True when the mesh's ``points`` are time sampled (vertex animation without a skeleton)."""
    from pxr import UsdGeom

    return bool(UsdGeom.Mesh(prim).GetPointsAttr().ValueMightBeTimeVarying())


def read_time(stage):
    """The time code the bake reads a stage at: its ``startTimeCode`` when the root layer authors
    a range, else the earliest time (the first sample of each attribute, its default when it has
    none), so a scene whose prims only carry samples is read where they are, and a still scene
    reads exactly its default values."""
    from pxr import Usd

    if stage.HasAuthoredTimeCodeRange():
        return Usd.TimeCode(stage.GetStartTimeCode())
    return Usd.TimeCode.EarliestTime()


def timeline_of(stage, sample_times=()) -> Timeline:
    """The :class:`Timeline` of ``stage``; ``sample_times`` are the time samples of what moves
    (they give the range when the stage authors none)."""
    animated = bool(sample_times)
    per_second = float(stage.GetTimeCodesPerSecond())
    if stage.HasAuthoredTimeCodeRange():
        return Timeline(float(stage.GetStartTimeCode()), float(stage.GetEndTimeCode()), per_second, True, animated)
    start, end = _sample_range(list(sample_times))
    return Timeline(start, end, per_second, False, animated)


def moved_mesh(rest, to_world):
    """A rigid prim's ``rest`` mesh (its own frame, :attr:`sgbake.scene.read.SceneMesh.rest`)
    through ``to_world`` (4, 4): points through the matrix, normals through the inverse transpose
    of its 3x3 part (its cofactors: a prim scaled to nothing at this time keeps finite normals and
    is drawn as nothing), renormalised; the winding reversed under a mirror, as
    :func:`sgbake.io.meshes.mesh_from_usd` does, so triangles stay counter-clockwise about the
    outward normal."""
    from sgbake.io.meshes import Mesh

    m = np.asarray(to_world, np.float64)
    lin, trans = m[:3, :3], m[:3, 3]
    positions = rest.positions @ lin.T + trans
    # The inverse transpose is the cofactor matrix over the determinant; only its direction
    # matters, so the cofactors (cross products of the columns) times the determinant's sign
    # carry the normals with no division: finite for any finite matrix, singular ones included.
    c0, c1, c2 = lin[:, 0], lin[:, 1], lin[:, 2]
    cofactors = np.stack([np.cross(c1, c2), np.cross(c2, c0), np.cross(c0, c1)], axis=1)
    det = float(np.dot(c0, np.cross(c1, c2)))
    normals = (rest.normals @ cofactors.T) * (-1.0 if det < 0.0 else 1.0)
    peak = np.abs(normals).max(axis=1, keepdims=True)  # to at most 1 first: no overflow in the squares
    normals = normals / np.where(peak > 0.0, peak, 1.0)
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = normals / np.where(length > 0.0, length, 1.0)
    faces = rest.faces[:, ::-1].copy() if det < 0.0 else rest.faces
    return Mesh(positions, faces, normals, rest.uvs, rest.name, rest.source, rest.normals_from_source)


#: At most this many time samples are visited to bound a moving prim's sweep (evenly chosen).
SWEEP_SAMPLES = 256


def swept_bounds(prim, mesh, motion: str, skinning, times) -> np.ndarray:
    """World bounds ``(2, 3)`` of a moving mesh over its time samples (at most
    :data:`SWEEP_SAMPLES` of them, evenly chosen, plus the mesh as read): a rigid prim's bounding
    box corners through its transform at each sample and midway between samples (USD interpolates
    each op's values linearly, so a rotation sweeps an arc: between visits a box corner can leave
    the bounds by at most ``r (1 - cos(dtheta / 4))`` for a step of ``dtheta``, 0.8 % of the
    radius at 30 degrees), a skinned or points-animated mesh's posed points at each sample."""
    from pxr import Usd, UsdGeom

    lo, hi = mesh.positions.min(axis=0), mesh.positions.max(axis=0)
    times = list(times)
    if len(times) > SWEEP_SAMPLES:
        times = [times[int(i)] for i in np.linspace(0, len(times) - 1, SWEEP_SAMPLES)]
    if motion.startswith("transform "):
        from sgbake.scene.read import _matrix

        points = np.asarray(UsdGeom.Mesh(prim).GetPointsAttr().Get(Usd.TimeCode.EarliestTime()), np.float64)
        corners = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], np.float64)
        box = points.min(axis=0) + corners * (points.max(axis=0) - points.min(axis=0))
        # the midpoints too: an interpolated rotation's arc bulges most between two samples
        visits = sorted(set(times) | {0.5 * (a + b) for a, b in zip(times, times[1:])})
        posed = []
        for t in visits:
            m = _matrix(prim, Usd.TimeCode(t))
            posed.append(box @ m[:3, :3].T + m[:3, 3])
    elif skinning is not None:
        from sgbake.scene.skin import posed_points

        posed = [posed_points(prim, skinning, Usd.TimeCode(t))[0] for t in times]
    else:
        from sgbake.scene.read import _matrix

        posed = []
        for t in times:
            m = _matrix(prim, Usd.TimeCode(t))
            points = np.asarray(UsdGeom.Mesh(prim).GetPointsAttr().Get(Usd.TimeCode(t)), np.float64)
            posed.append(points @ m[:3, :3].T + m[:3, 3])
    for p in posed:
        if not np.all(np.isfinite(p)):
            raise InputError("the animated mesh's posed points are not finite", str(prim.GetPath()))
        lo, hi = np.minimum(lo, p.min(axis=0)), np.maximum(hi, p.max(axis=0))
    return np.stack([lo, hi])


class ScenePoser:
    """The meshes of a :class:`sgbake.scene.read.Scene`, read once, posed at any time code.

    A still mesh is returned as read; a rigidly moving one is its rest mesh carried by its
    transform at the new time (:func:`moved_mesh`, no re-read); a skinned one is re-posed by linear blend skinning
    of its bind pose (:func:`sgbake.scene.skin.posed_points`) and a points-animated one re-read.
    The camera follows its own transform and lens at the new time.
    """

    def __init__(self, stage, scene, camera_path=None):
        self.stage = stage
        self.scene = scene
        self.camera_path = camera_path if camera_path is not None else (scene.camera.path if scene.camera else None)

    def clamp(self, time: float):
        """``(time, warning)`` of :meth:`Timeline.clamp`."""
        return (self.scene.timeline or Timeline()).clamp(time)

    def meshes(self, time: float) -> list:
        """The scene's :class:`~sgbake.scene.read.SceneMesh` list at ``time`` (same order)."""
        from pxr import Usd

        from sgbake.io.meshes import mesh_from_usd
        from sgbake.scene.read import _matrix

        when = Usd.TimeCode(float(time))
        out = []
        for item in self.scene.meshes:
            if not item.motion:
                out.append(item)
                continue
            prim = self.stage.GetPrimAtPath(item.path)
            if item.skinning is not None:
                from sgbake.scene.skin import posed_mesh, skinning_transforms

                mesh = posed_mesh(prim, item.skinning, when)
                to_world = skinning_transforms(prim, item.skinning, when)[1]
            elif item.motion == "points":
                to_world, mesh = _matrix(prim, when), mesh_from_usd(prim, when)
            else:
                to_world = _matrix(prim, when)
                mesh = moved_mesh(item.rest, to_world)
            out.append(item._replace(mesh=mesh, to_world=to_world))
        return out

    def camera(self, time: float):
        """The scene camera (:class:`~sgbake.scene.read.CameraInfo`) at ``time``; None without one."""
        from pxr import Usd

        from sgbake.scene.read import _camera

        if self.camera_path is None:
            return None
        return _camera(self.stage, self.camera_path, Usd.TimeCode(float(time)))
