"""Read a USD scene into plain Python: the DomeLight, the meshes in world space, their
UsdPreviewSurface materials and a camera.

:func:`read_scene` is the one place sgbake interprets a scene; the baker, the planner, the
validator and the preview renderer all use it, so they agree on what a scene contains. Field names
are part of the team's internal contract (docs/architecture.md): keep them stable.

Matrices are float64 4x4 in **column-vector** form (``p_world = M @ p_local``), the transpose of
USD's row-vector ``GfMatrix4d``.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import NamedTuple

import numpy as np

import sgbake.usd  # noqa: F401  (registers the schemas before the first stage opens)
from sgbake.errors import InputError, UsageError
from sgbake.render.shade import PREVIEW_SURFACE_FALLBACKS, preview_surface_terms
from sgbake.scene.lights import Dome, read_lights
from sgbake.usd.layer import open_stage


#: Material field -> UsdPreviewSurface input name (the fallbacks are
#: :data:`sgbake.render.shade.PREVIEW_SURFACE_FALLBACKS`).
PREVIEW_SURFACE_INPUTS = {
    "diffuse_color": "diffuseColor", "specular_color": "specularColor", "metallic": "metallic",
    "roughness": "roughness", "ior": "ior", "opacity": "opacity", "clearcoat": "clearcoat",
    "clearcoat_roughness": "clearcoatRoughness", "use_specular_workflow": "useSpecularWorkflow",
}


def _fallback(field: str):
    value = PREVIEW_SURFACE_FALLBACKS[PREVIEW_SURFACE_INPUTS[field]]
    if isinstance(value, tuple):
        return dataclasses.field(default_factory=lambda: np.array(value, np.float64))
    return dataclasses.field(default=bool(value) if field == "use_specular_workflow" else float(value))


@dataclasses.dataclass
class Material:
    """UsdPreviewSurface parameters of one Material; an input not authored has the specification's
    fallback (:data:`sgbake.render.shade.PREVIEW_SURFACE_FALLBACKS`).

    The shading terms come from one rule, :func:`sgbake.render.shade.preview_surface_terms` (the
    twin of shade.glsl's ``sgMaterialFromPreviewSurface``): the planner, the GL preview and the
    Monte Carlo reference all ask this object.

    Attributes
    ----------
    path : str
        Material prim path.
    diffuse_color, specular_color : ndarray of shape (3,)
    metallic, roughness, ior, opacity, clearcoat, clearcoat_roughness : float
    use_specular_workflow : bool
    """

    path: str
    diffuse_color: np.ndarray = _fallback("diffuse_color")
    specular_color: np.ndarray = _fallback("specular_color")
    metallic: float = _fallback("metallic")
    roughness: float = _fallback("roughness")
    ior: float = _fallback("ior")
    opacity: float = _fallback("opacity")
    clearcoat: float = _fallback("clearcoat")
    clearcoat_roughness: float = _fallback("clearcoat_roughness")
    use_specular_workflow: bool = _fallback("use_specular_workflow")

    def preview_surface_inputs(self) -> dict:
        """Every UsdPreviewSurface input sgbake reads, by its USD name, as plain Python (tuples
        for colours, ``useSpecularWorkflow`` as 0/1): what the GL preview binds as uniforms."""
        out = {}
        for field, name in PREVIEW_SURFACE_INPUTS.items():
            value = getattr(self, field)
            if isinstance(PREVIEW_SURFACE_FALLBACKS[name], tuple):
                out[name] = tuple(float(v) for v in np.broadcast_to(np.asarray(value, np.float64), 3))
            elif field == "use_specular_workflow":
                out[name] = int(bool(value))
            else:
                out[name] = float(value)
        return out

    def terms(self):
        """``(kd (3,), f0 (3,), roughness)`` float64 (:func:`sgbake.render.shade.preview_surface_terms`)."""
        return preview_surface_terms(self.preview_surface_inputs())

    @property
    def f0(self) -> np.ndarray:
        """Normal-incidence reflectance (3,) float64 (see :meth:`terms`)."""
        return self.terms()[1]

    @property
    def is_specular(self) -> bool:
        """True when the material reflects anything specularly (non-zero F0 or a clearcoat): the
        planner bakes a BRDF table for it and the preview shades its specular term."""
        return bool(np.max(self.f0) > 0.0 or self.clearcoat > 0.0)


class SceneMesh(NamedTuple):
    """One mesh of the scene: its prim path, the :class:`sgbake.io.meshes.Mesh` in world space
    (at the time the scene was read), the bound material's prim path (None when unbound), whether
    the prim is dynamic (``sgbake:dynamic = true`` on it or an ancestor, or animated: it moves, so
    it gets occluder spheres and visibility in its own frame), its local-to-world matrix (4, 4),
    column-vector form, ``motion`` (why it moves when it is animated: ``"transform /World/Orbit"``,
    ``"skinned /World/Arm/Skel"``, ``"points"``; empty for a still prim) and, for a mesh skinned by
    a UsdSkel skeleton, its :class:`sgbake.scene.skin.Skinning` (the bind pose, joints and weights;
    ``to_world`` is then the skeleton's local-to-world). ``rest`` is a dynamic mesh in its own
    frame, read from its points as authored (time-independent: editing time samples leaves it, and
    every stage keyed by it, unchanged); for a skinned mesh its bind pose in skeleton space.
    ``sweep`` (2, 3) is an animated mesh's world bounds over all its time samples (None when it
    does not move): the static scene's probe volume spans where the moving prims go.
    ``prototype`` is, for an instance (an instance proxy of an instanceable prim, or one
    PointInstancer instance), a key shared by every instance of the same prototype mesh (empty
    for a mesh that is not instanced): work that belongs to the prototype is done once per key."""

    path: str
    mesh: object
    material: str | None
    dynamic: bool = False
    to_world: np.ndarray | None = None
    motion: str = ""
    skinning: object = None
    rest: object = None
    sweep: np.ndarray | None = None
    prototype: str = ""


def is_marked_dynamic(prim) -> bool:
    """True when ``prim`` or one of its ancestors authors ``sgbake:dynamic = true``."""
    from sgbake.usd._spec import DYNAMIC

    while prim and prim.GetPath().pathString != "/":
        attr = prim.GetAttribute(DYNAMIC)
        if attr and attr.HasAuthoredValue():
            return bool(attr.Get())
        prim = prim.GetParent()
    return False


@dataclasses.dataclass
class CameraInfo:
    """The scene camera.

    Attributes
    ----------
    path : str
    to_world : ndarray of shape (4, 4), float64
        Camera-to-world, column-vector form (pass to ``sgbake.render.camera.Camera.from_matrix``).
    fov_y : float
        Full vertical field of view, radians (from the vertical aperture and focal length).
    aspect : float
        Horizontal / vertical aperture.
    near, far : float
        Clipping range, scene units.
    """

    path: str
    to_world: np.ndarray
    fov_y: float
    aspect: float
    near: float
    far: float


@dataclasses.dataclass
class Scene:
    """Everything sgbake reads from a scene file.

    Attributes
    ----------
    path : Path
        The scene file (absolute).
    dome : Dome or None
    meshes : list of SceneMesh
    materials : dict of str to Material
        Every Material bound to a mesh, by prim path.
    camera : CameraInfo or None
    up_axis : str
    meters_per_unit : float
    timeline : sgbake.scene.animation.Timeline
        The stage's time codes and whether anything moves.
    time : float or None
        The time code the scene was read at (None: the earliest time, for a stage with no range).
    lights : list
        Analytic lights besides the dome (:mod:`sgbake.scene.lights`), in the order traversed.
    skipped : list of (str, str)
        ``(prim path, reason)`` for every prim the reader did not turn into a mesh or a light
        (unsupported type, guide or proxy purpose, invisible, inactive): nothing is dropped silently.
    """

    path: Path
    dome: Dome | None
    meshes: list
    materials: dict
    camera: CameraInfo | None
    up_axis: str = "Y"
    meters_per_unit: float = 1.0
    timeline: object = None
    time: float | None = None
    lights: list = dataclasses.field(default_factory=list)
    skipped: list = dataclasses.field(default_factory=list)


def _matrix(prim, time=None) -> np.ndarray:
    from pxr import Usd, UsdGeom

    m = UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(Usd.TimeCode.Default() if time is None else time)
    out = np.array(m, dtype=np.float64).T
    if not np.all(np.isfinite(out)):
        layer = prim.GetStage().GetRootLayer()
        raise InputError("the prim's transform is not finite", f"{layer.realPath or layer.identifier}:{prim.GetPath()}")
    return out


def _input(shader, name):
    """The value of a UsdPreviewSurface input, following connections to an upstream value (e.g. a
    NodeGraph interface input); None when unauthored."""
    inp = shader.GetInput(name)
    if not inp:
        return None
    source = inp.GetValueProducingAttributes()
    return source[0].Get() if source else None


def _material(prim) -> Material:
    from pxr import UsdShade

    mat = UsdShade.Material(prim)
    out = Material(path=str(prim.GetPath()))
    surface = mat.ComputeSurfaceSource()[0]
    if not surface or surface.GetIdAttr().Get() != "UsdPreviewSurface":
        return out  # not a preview surface: read with the spec's fallbacks
    for field, name in PREVIEW_SURFACE_INPUTS.items():
        value = _input(surface, name)
        if value is None:
            continue
        if isinstance(PREVIEW_SURFACE_FALLBACKS[name], tuple):
            value = np.array(value, np.float64)
        elif field == "use_specular_workflow":
            value = bool(value)
        else:
            value = float(value)
        setattr(out, field, value)
    return out


def _camera(stage, explicit=None, time=None):
    from pxr import Usd, UsdGeom

    if explicit:
        prim = stage.GetPrimAtPath(str(explicit)) if str(explicit).startswith("/") else None
        if not prim or not prim.IsA(UsdGeom.Camera):
            raise UsageError(f"camera {explicit!r} is not a UsdGeom.Camera prim of "
                             f"{stage.GetRootLayer().realPath or stage.GetRootLayer().identifier}")
    else:
        cams = [p for p in stage.Traverse() if p.IsA(UsdGeom.Camera)]
        if not cams:
            return None
        prim = cams[0]
    time = Usd.TimeCode.Default() if time is None else time
    cam = UsdGeom.Camera(prim).GetCamera(time)
    vfov = 2.0 * math.atan(0.5 * cam.verticalAperture / cam.focalLength)
    clip = cam.clippingRange
    return CameraInfo(path=str(prim.GetPath()), to_world=_matrix(prim, time), fov_y=vfov,
                      aspect=float(cam.horizontalAperture / cam.verticalAperture),
                      near=float(clip.min), far=float(clip.max))


def read_scene(path, *, meshes: bool = True, camera: str | None = None, stage=None, time=None) -> Scene:
    """Read a USD scene.

    Parameters
    ----------
    path : str or Path
        A ``.usd``/``.usda``/``.usdc`` file (a baked layer works too: it sublayers its input).
    meshes : bool
        Load mesh geometry (``False`` skips it, for callers that need only the light and materials).
    camera : str, optional
        Prim path of the camera to use; by default the first camera found.
    stage : pxr.Usd.Stage, optional
        The stage of ``path`` when the caller has it open already (the render path opens a baked
        layer once, :func:`sgbake.usd.layer.read_baked`).
    time : float, optional
        The time code to read at; by default :func:`sgbake.scene.animation.read_time` (the
        stage's start, or the earliest time when it authors no range).

    Returns
    -------
    Scene

    Raises
    ------
    InputError
        Missing or unreadable file, more than one DomeLight, a missing dome texture, a tilted dome,
        a mesh with bad geometry (see :func:`sgbake.io.meshes.mesh_from_usd`), a non-finite
        transform or time sample, a malformed skeleton binding (:mod:`sgbake.scene.skin`).
    UsageError
        ``camera`` is not a camera prim of the stage.
    """
    from pxr import Usd, UsdGeom, UsdShade

    from sgbake.scene import animation

    path = Path(path).resolve()
    stage = open_stage(path) if stage is None else stage
    when = animation.read_time(stage) if time is None else Usd.TimeCode(float(time))
    dome, lights, skipped = read_lights(stage, path, when)
    scene_meshes, materials, samples, memo = [], {}, set(), {}
    skinned = _skinned(stage)
    for prim in stage.Traverse():
        if not prim.IsA(UsdGeom.Mesh):
            continue
        if UsdGeom.Imageable(prim).ComputeVisibility(when) == UsdGeom.Tokens.invisible:
            continue
        bound = UsdShade.MaterialBindingAPI(prim).ComputeBoundMaterial()[0]
        mat_path = str(bound.GetPath()) if bound else None
        if bound and mat_path not in materials:
            materials[mat_path] = _material(bound.GetPrim())
        item = _scene_mesh(prim, mat_path, when, skinned.get(str(prim.GetPath())), meshes, samples, memo)
        scene_meshes.append(item)
    return Scene(path=path, dome=dome, meshes=scene_meshes, materials=materials,
                 camera=_camera(stage, camera, when), up_axis=str(UsdGeom.GetStageUpAxis(stage)),
                 meters_per_unit=float(UsdGeom.GetStageMetersPerUnit(stage)),
                 timeline=animation.timeline_of(stage, samples),
                 time=None if when.IsEarliestTime() else float(when.GetValue()),
                 lights=lights, skipped=skipped)


def _skinned(stage) -> dict:
    """Mesh prim path -> :class:`sgbake.scene.skin.Skinning` of every skinned mesh (empty when
    the stage has no UsdSkel skeleton, without importing the skinning module)."""
    from pxr import UsdSkel

    if not any(p.IsA(UsdSkel.Root) for p in stage.Traverse()):
        return {}
    from sgbake.scene.skin import find_skinned

    return find_skinned(stage)


def _scene_mesh(prim, material, when, skinning, load: bool, samples: set, memo: dict) -> SceneMesh:
    """One :class:`SceneMesh`, with why it moves; adds the time samples of what moves to
    ``samples`` (``memo``: :func:`sgbake.scene.animation.transform_samples`' of this read)."""
    from sgbake.io.meshes import mesh_from_usd
    from sgbake.scene import animation

    motion, to_world, times = "", _matrix(prim, when), []
    if skinning is not None and skinning.time_varying:
        motion, times = f"skinned {skinning.skeleton_path}", list(skinning.sample_times)
    elif (moving := animation.transform_motion(prim)) is not None:
        motion, times = f"transform {moving}", animation.transform_samples(prim, memo)
    elif animation.points_motion(prim):
        from pxr import UsdGeom

        motion, times = "points", [float(t) for t in UsdGeom.Mesh(prim).GetPointsAttr().GetTimeSamples()]
    samples.update(times)
    dynamic = bool(motion) or is_marked_dynamic(prim)
    mesh = rest = sweep = None
    if load:
        if skinning is not None:
            from sgbake.scene.skin import posed_mesh, skinning_transforms

            mesh, to_world = posed_mesh(prim, skinning, when), skinning_transforms(prim, skinning, when)[1]
        else:
            mesh = mesh_from_usd(prim, when)
        if dynamic:
            rest = _rest_mesh(prim, when, skinning)
        if motion:
            sweep = animation.swept_bounds(prim, mesh, motion, skinning, times)
    return SceneMesh(str(prim.GetPath()), mesh, material, dynamic, to_world, motion, skinning, rest, sweep)


def _rest_mesh(prim, when, skinning):
    """A dynamic mesh in its own frame: its authored points and normals (a skinned mesh's bind
    pose in skeleton space, normals from its faces), triangulated and split as
    :func:`sgbake.io.meshes.mesh_from_usd` does."""
    from sgbake.io.meshes import mesh_from_usd

    if skinning is not None:
        return mesh_from_usd(prim, when, world_points=skinning.bind_points)
    return mesh_from_usd(prim, when, local=True)
