"""Read a USD scene into plain Python: the DomeLight, the meshes in world space, their
UsdPreviewSurface materials and a camera.

:func:`read_scene` is the one place sgbake interprets a scene; the baker, the planner, the
validator and the preview renderer all use it, so they agree on what a scene contains. Field names
are part of the team's internal contract (docs/architecture.md): keep them stable.

The traversal draws what a renderer asked for the render purpose draws (docs/usd-input.md):
meshes and implicit gprims (:mod:`sgbake.scene.gprims`) that are visible with the ``default`` or
``render`` purpose, through instanceable references (instance proxies), PointInstancer
instances, payloads and variant selections as composed; every other prim it meets is listed in
:attr:`Scene.skipped` with the reason.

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
    textures: dict = dataclasses.field(default_factory=dict)
    opacity_threshold: float = 0.0

    def preview_surface_inputs(self) -> dict:
        """Every UsdPreviewSurface input sgbake reads, by its USD name, as plain Python (tuples
        for colours, ``useSpecularWorkflow`` as 0/1): what the GL preview binds as uniforms.
        A material with textures adds ``"textures"`` (input name -> :class:`sgbake.scene.materials.Texture`,
        which replaces that input's constant), and one with textures or a cut-out
        (``opacityThreshold > 0``) ``"opacityThreshold"``."""
        out = {}
        for field, name in PREVIEW_SURFACE_INPUTS.items():
            value = getattr(self, field)
            if isinstance(PREVIEW_SURFACE_FALLBACKS[name], tuple):
                out[name] = tuple(float(v) for v in np.broadcast_to(np.asarray(value, np.float64), 3))
            elif field == "use_specular_workflow":
                out[name] = int(bool(value))
            else:
                out[name] = float(value)
        if self.textures:
            out["textures"] = dict(self.textures)
        if self.textures or self.opacity_threshold > 0.0:
            out["opacityThreshold"] = float(self.opacity_threshold)
        return out

    def input_range(self, name: str) -> tuple:
        """``(min, max)`` of a scalar input over the values it takes: its texture's texels (after
        scale and bias), or its constant twice."""
        if name in self.textures:
            return self.textures[name].range
        value = float(getattr(self, {v: k for k, v in PREVIEW_SURFACE_INPUTS.items()}[name]))
        return value, value

    def roughness_range(self) -> tuple:
        """``(min, max)`` of the roughness used, clamped to [0, 1] as the shading rule clamps it."""
        lo, hi = self.input_range("roughness")
        return float(np.clip(lo, 0.0, 1.0)), float(np.clip(hi, 0.0, 1.0))

    def terms(self):
        """``(kd (3,), f0 (3,), roughness)`` float64 (:func:`sgbake.render.shade.preview_surface_terms`)."""
        return preview_surface_terms(self.preview_surface_inputs())

    @property
    def f0(self) -> np.ndarray:
        """Normal-incidence reflectance (3,) float64 (see :meth:`terms`; the constants, textures aside)."""
        return self.terms()[1]

    @property
    def is_specular(self) -> bool:
        """True when the material reflects anything specularly (non-zero F0 somewhere, or a
        clearcoat): the planner bakes a BRDF table for it and the preview shades its specular
        term. With textures, F0 is taken at the largest texel of each textured input (F0 grows
        with specularColor, and with metallic where diffuseColor is not 0)."""
        inputs = self.preview_surface_inputs()
        inputs.pop("textures", None)
        for name, tex in self.textures.items():
            if name in ("specularColor", "diffuseColor", "metallic"):
                inputs[name] = tex.range[1] if name == "metallic" else (tex.range[1],) * 3
        f0 = preview_surface_terms(inputs)[1]
        return bool(np.max(f0) > 0.0 or self.clearcoat > 0.0)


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
    for a mesh that is not instanced): work that belongs to the prototype is done once per key.
    ``face_materials`` is ``(paths, index (F,) int64)`` for a mesh with ``UsdGeomSubset``
    material bindings (family ``materialBind``): face ``f`` takes material ``paths[index[f]]``,
    None meaning the mesh's own ``material`` (:func:`sgbake.scene.materials.subset_materials`);
    None for a mesh with one material."""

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
    face_materials: tuple | None = None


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
    subdivision : list of (str, str)
        ``(prim path, note)`` for every mesh a subdivision renderer would draw rounder than sgbake
        bakes it: its ``subdivisionScheme`` is not ``none`` and it has faces of more than three
        corners, or it authors ``loop`` (sgbake bakes every mesh's cage,
        docs/decisions/003-subdivision-surfaces.md; triangle meshes, which most exports leave at
        the ``catmullClark`` fallback and mean as they are, are not listed otherwise).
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
    subdivision: list = dataclasses.field(default_factory=list)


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


def _material(prim, memo=None) -> Material:
    """One Material prim: UsdPreviewSurface constants, and textures through
    :func:`sgbake.scene.materials.read_texture_input` (``memo``: images read so far)."""
    from pxr import UsdShade

    from sgbake.scene.materials import TEXTURED_INPUTS, read_texture_input

    mat = UsdShade.Material(prim)
    out = Material(path=str(prim.GetPath()))
    surface = mat.ComputeSurfaceSource()[0]
    if not surface or surface.GetIdAttr().Get() != "UsdPreviewSurface":
        return out  # not a preview surface: read with the spec's fallbacks
    memo = {} if memo is None else memo
    for name in TEXTURED_INPUTS:
        texture = read_texture_input(surface, name, memo)
        if texture is not None:
            out.textures[name] = texture
    threshold = _input(surface, "opacityThreshold")
    out.opacity_threshold = 0.0 if threshold is None else float(threshold)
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
        if not np.all(np.isfinite(value)):
            layer = prim.GetStage().GetRootLayer()
            raise InputError(f"material {prim.GetPath()} input {name} is {value!r}; it must be finite",
                             layer.realPath or layer.identifier)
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
    lens = {"focalLength": cam.focalLength, "horizontalAperture": cam.horizontalAperture,
            "verticalAperture": cam.verticalAperture}
    for name, value in lens.items():
        if not (math.isfinite(value) and value > 0):
            raise InputError(f"camera {prim.GetPath()} has {name} {value!r}; it must be a positive number",
                             stage.GetRootLayer().realPath or None)
    vfov = 2.0 * math.atan(0.5 * cam.verticalAperture / cam.focalLength)
    clip = cam.clippingRange
    if not (math.isfinite(clip.min) and math.isfinite(clip.max) and 0 < clip.min < clip.max):
        raise InputError(f"camera {prim.GetPath()} has clippingRange ({clip.min}, {clip.max}); it must be "
                         "0 < near < far, both finite", stage.GetRootLayer().realPath or None)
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
    from pxr import Usd, UsdGeom

    from sgbake.scene import animation

    path = Path(path).resolve()
    stage = open_stage(path) if stage is None else stage
    when = animation.read_time(stage) if time is None else Usd.TimeCode(float(time))
    dome, lights, skipped = read_lights(stage, path, when)
    read = _Read(when, meshes, _skinned(stage), skipped)
    read.walk(stage.GetPseudoRoot(), _Frame(), (True, UsdGeom.Tokens.default_))
    return Scene(path=path, dome=dome, meshes=read.meshes, materials=read.materials,
                 camera=_camera(stage, camera, when), up_axis=str(UsdGeom.GetStageUpAxis(stage)),
                 meters_per_unit=float(UsdGeom.GetStageMetersPerUnit(stage)),
                 timeline=animation.timeline_of(stage, read.samples),
                 time=None if when.IsEarliestTime() else float(when.GetValue()),
                 lights=lights, skipped=read.skipped, subdivision=read.subdivision)


#: Purposes a renderer asked for the render purpose does not draw (UsdGeom, "Imageable
#: purpose": ``default`` and ``render`` are drawn, ``proxy`` stands in for ``render`` in
#: interactive views only, ``guide`` never).
NOT_DRAWN_PURPOSES = ("guide", "proxy")


def _draw_state(prim, parent, when):
    """``(visible, purpose)`` of ``prim`` from its parent's, by UsdGeom's inheritance rules (the
    same as ``UsdGeom.Imageable.ComputeVisibility`` / ``ComputePurpose``, computed once per prim
    on the way down; tests compare them): ``invisible`` on the prim or any ancestor hides the
    subtree; a purpose authored on the prim is its purpose, else it inherits its parent's."""
    from pxr import UsdGeom

    imageable = UsdGeom.Imageable(prim)
    if not imageable:
        return parent
    visible, purpose = parent
    if visible and imageable.GetVisibilityAttr().Get(when) == UsdGeom.Tokens.invisible:
        visible = False
    attr = imageable.GetPurposeAttr()
    if attr.HasAuthoredValue():
        purpose = attr.Get()
    return visible, str(purpose)


class _Frame(NamedTuple):
    """Where a traversal is: the stage itself (``base`` None), or the subtree of a
    PointInstancer prototype rooted at ``root`` for one instance, whose frame is ``base`` (4, 4,
    column-vector: the instancer's local-to-world times the instance's transform, the prototype
    root's own transform included) and whose prims are named under ``name``."""

    base: np.ndarray | None = None
    root: object = None
    name: str = ""
    xform_cache: object = None

    def to_world(self, prim, when) -> np.ndarray:
        if self.base is None:
            return _matrix(prim, when)
        if prim.GetPath() == self.root.GetPath():
            return self.base
        rel = np.array(self.xform_cache.ComputeRelativeTransform(prim, self.root)[0], np.float64).T
        return self.base @ rel

    def path(self, prim) -> str:
        if self.base is None:
            return str(prim.GetPath())
        return self.name + "/" + str(prim.GetPath().MakeRelativePath(self.root.GetPath().GetParentPath()))


class _Read:
    """One :func:`read_scene` traversal: what a renderer asked for the render purpose draws
    becomes a :class:`SceneMesh` (meshes, implicit gprims, instance proxies of instanceable
    prims, PointInstancer instances); everything else it meets is listed in ``skipped`` with
    the reason (docs/usd-input.md)."""

    def __init__(self, when, load: bool, skinned: dict, skipped: list):
        self.when, self.load, self.skinned = when, load, skinned
        self.skipped, self.meshes, self.materials = list(skipped), [], {}
        self.samples, self.memo, self.rests, self._seen = set(), {}, {}, set()
        self.subdivision, self._subdivided = [], set()
        self.images = {}  # texture file -> what sgbake.io.images.read_texture gave (one read each)

    def skip(self, path: str, reason: str):
        if (path, reason) not in self._seen:
            self._seen.add((path, reason))
            self.skipped.append((path, reason))

    def walk(self, start, frame: _Frame, seed):
        """Visit ``start`` and its descendants (instance proxies included, inactive prims seen
        so that they are reported) with ``seed`` the ``(visible, purpose)`` they inherit."""
        from pxr import Usd

        predicate = Usd.TraverseInstanceProxies(Usd.PrimAllPrimsPredicate)
        states = {start.GetPath().GetParentPath(): seed}
        it = iter(Usd.PrimRange(start, predicate))
        for prim in it:
            if prim.IsPseudoRoot():
                states[prim.GetPath()] = seed
            elif not self.visit(prim, frame, states):
                it.PruneChildren()

    def visit(self, prim, frame: _Frame, states: dict) -> bool:
        """Read or report one prim; False when its children are not to be visited."""
        from pxr import UsdGeom, UsdLux

        from sgbake.scene import gprims

        where = frame.path(prim) if frame.base is None else str(prim.GetPath())
        if not prim.IsActive():
            return self.skip(where, "inactive (not composed: active = false)") or False
        if not prim.IsDefined() or prim.IsAbstract():
            return False  # an over without a def, or a class: nothing a renderer draws
        if not prim.IsLoaded():
            return self.skip(where, "payload not loaded") or False
        if prim.HasAPI(UsdLux.LightAPI) or prim.IsA(UsdLux.LightFilter):
            return True  # lights are read by sgbake.scene.lights
        if prim.GetTypeName() and prim.GetPrimTypeInfo().GetSchemaType().isUnknown:
            self.skip(where, f"unknown prim type {prim.GetTypeName()!r} (no schema registered)")
        state = states[prim.GetPath()] = _draw_state(prim, states[prim.GetPath().GetParentPath()], self.when)
        if not prim.IsA(UsdGeom.Imageable):
            return True
        if not state[0]:
            return self.skip(where, "invisible (visibility = invisible here or above)") or False
        if state[1] in NOT_DRAWN_PURPOSES:
            # reported where the purpose is authored; a descendant may author a drawn one (not
            # under a PointInstancer: its children are its prototypes)
            if UsdGeom.Imageable(prim).GetPurposeAttr().HasAuthoredValue():
                self.skip(where, f"purpose {state[1]}: not drawn for the render purpose (nor what "
                                 f"it holds that authors no other)")
            return not prim.IsA(UsdGeom.PointInstancer)
        if prim.IsA(UsdGeom.PointInstancer):
            self.instancer(prim, frame, state)
            return False
        if prim.IsA(UsdGeom.Mesh):
            self.meshes.append(self.with_subsets(prim, self.mesh(prim, frame)))
        elif gprims.is_supported(prim):
            self.meshes.append(self.rigid(prim, frame, self.prototype_key(prim, frame), gprims.gprim_mesh))
        elif prim.IsA(UsdGeom.Gprim):
            return self.skip(where, f"unsupported type {prim.GetTypeName()}: sgbake bakes meshes and "
                                    f"implicit gprims only") or False
        return True

    def material(self, prim):
        from pxr import UsdShade

        bound = UsdShade.MaterialBindingAPI(prim).ComputeBoundMaterial()[0]
        mat_path = str(bound.GetPath()) if bound else None
        if bound and mat_path not in self.materials:
            self.materials[mat_path] = _material(bound.GetPrim(), self.images)
        return mat_path

    def with_subsets(self, prim, item: SceneMesh) -> SceneMesh:
        """``item`` with the per-face materials of its ``materialBind`` GeomSubsets (when it has any)."""
        from sgbake.scene.materials import subset_materials

        faces = None if item.mesh is None else item.mesh.face_count
        if faces is None:
            from pxr import UsdGeom

            counts = np.asarray(UsdGeom.Mesh(prim).GetFaceVertexCountsAttr().Get() or [], np.int64)
            faces = int(np.where(counts >= 3, counts - 2, 0).sum())
        found = subset_materials(prim, faces, self.material)
        return item if found is None else item._replace(face_materials=found)

    @staticmethod
    def prototype_key(prim, frame: _Frame) -> str:
        """The key shared by every instance of one prototype prim: its path in the USD
        prototype for an instance proxy, the prim's own path in a PointInstancer prototype, empty
        for a prim that is not instanced."""
        if prim.IsInstanceProxy():
            return str(prim.GetPrimInPrototype().GetPath())
        return str(prim.GetPath()) if frame.base is not None else ""

    def mesh(self, prim, frame: _Frame) -> SceneMesh:
        from sgbake.io.meshes import mesh_from_usd

        key = self.prototype_key(prim, frame)
        self.note_subdivision(prim, frame.path(prim), key)
        if not key:  # a mesh as authored: read as before instancing was read
            return _scene_mesh(prim, self.material(prim), self.when, self.skinned.get(str(prim.GetPath())),
                               self.load, self.samples, self.memo)
        return self.rigid(prim, frame, key, lambda p, when: mesh_from_usd(p, when, local=True))

    def note_subdivision(self, prim, path: str, key: str):
        """List a mesh whose subdivision scheme would round it in a subdivision renderer (once
        per prototype): sgbake bakes its cage (docs/decisions/003-subdivision-surfaces.md)."""
        from pxr import UsdGeom

        mesh = UsdGeom.Mesh(prim)
        attr = mesh.GetSubdivisionSchemeAttr()
        scheme = str(attr.Get())
        if scheme == UsdGeom.Tokens.none or (key and key in self._subdivided):
            return
        counts = np.asarray(mesh.GetFaceVertexCountsAttr().Get(self.when) or [], np.int64)
        polygons = int((counts > 3).sum())
        # an authored loop scheme asks for triangles to be smoothed: listed too
        if polygons or (scheme == UsdGeom.Tokens.loop and attr.HasAuthoredValue()):
            self._subdivided.add(key)
            origin = "authored" if attr.HasAuthoredValue() else "USD's fallback"
            what = f"{polygons} of {counts.size} faces with more than 3 corners" if polygons else f"{counts.size} triangles"
            self.subdivision.append((path, f"subdivisionScheme {scheme} ({origin}) on {what}: baked as its "
                                           f"cage, not the limit surface"))

    def rigid(self, prim, frame: _Frame, key: str, read_rest) -> SceneMesh:
        """A prim drawn as its own-frame mesh (``read_rest(prim, when)``, read once per
        prototype key) through its local-to-world matrix: an instance, or an implicit gprim."""
        from sgbake.scene import animation

        when = self.when
        to_world, motion, times = frame.to_world(prim, when), "", []
        if frame.base is None and (moving := animation.transform_motion(prim)) is not None:
            motion, times = f"transform {moving}", animation.transform_samples(prim, self.memo)
        self.samples.update(times)
        mesh = rest = sweep = None
        if self.load:
            rest = self.rests.get(key) if key else None
            if rest is None:
                rest = read_rest(prim, when)
                if key:
                    self.rests[key] = rest
            mesh = animation.moved_mesh(rest, to_world)
            if motion:
                sweep = animation.swept_bounds(prim, mesh, motion, None, times)
        return SceneMesh(frame.path(prim), mesh, self.material(prim), bool(motion) or is_marked_dynamic(prim),
                         to_world, motion, None, rest, sweep, key)

    def instancer(self, prim, frame: _Frame, state):
        """Every instance a PointInstancer draws at the read time: its prototype's subtree walked
        in the instance's frame, named ``<instancer>/instance_<i>/<prototype>/...`` (``i`` the
        index into its arrays); the instances its mask hides are listed as skipped."""
        from pxr import UsdGeom

        pi, when = UsdGeom.PointInstancer(prim), self.when
        where = f"{prim.GetStage().GetRootLayer().realPath}:{prim.GetPath()}"
        protos = [prim.GetStage().GetPrimAtPath(t) for t in pi.GetPrototypesRel().GetForwardedTargets()]
        indices = np.asarray(pi.GetProtoIndicesAttr().Get(when) or [], np.int64)
        name = frame.path(prim)
        if indices.size and (indices.min() < 0 or indices.max() >= len(protos)):
            raise InputError(f"protoIndices reach {int(indices.max())}, out of range for "
                             f"{len(protos)} prototypes", where)
        if any(not p for p in protos):
            raise InputError("a prototypes target is not a prim of the stage", where)
        xforms = pi.ComputeInstanceTransformsAtTime(when, when, UsdGeom.PointInstancer.IncludeProtoXform,
                                                    UsdGeom.PointInstancer.IgnoreMask)
        if len(xforms) != indices.size:
            raise InputError(f"the instance arrays disagree ({indices.size} protoIndices; positions, "
                             f"orientations or scales of another length)", where)
        mask = np.asarray(pi.ComputeMaskAtTime(when) or [True] * indices.size, bool)
        if not mask.all():
            self.skip(name, f"{int((~mask).sum())} of {indices.size} instances hidden by invisibleIds "
                            f"or inactiveIds")
        base = frame.to_world(prim, when)
        cache = UsdGeom.XformCache(when)
        for i in np.flatnonzero(mask):
            matrix = np.array(xforms[int(i)], np.float64).T
            if not np.all(np.isfinite(matrix)):
                raise InputError(f"instance {int(i)}'s transform is not finite", where)
            self.walk(protos[indices[i]], _Frame(base @ matrix, protos[indices[i]], f"{name}/instance_{int(i)}",
                                                 cache), state)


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
