"""A USD scene (or the baked layer over it) as the arrays both renderers take.

File handling is here, at the edge: ``sgbake.scene.read.read_scene`` gives meshes (world space),
UsdPreviewSurface materials, the DomeLight and the camera; the dome texture is loaded by the
lighting stage's reader with the dome's rotation about +Y applied, and scaled by the usdLux
``intensity * 2^exposure * color``, so the GL preview and the reference see the same light.

The baked lighting (the DomeLight's ``sgbake:lobes:*`` and ``sgbake:prefiltered:file``) stays in
texture units, as the asset contract stores it ("Radiance units"): the GL preview applies the same
scale once, through ``sgLightScale`` (``RenderInputs.radiance_scale``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sgbake.errors import InputError


@dataclass
class RenderInputs:
    meshes: list            # [(vertices, normals, faces, material index)]
    materials: list         # [UsdPreviewSurface dict]
    environment: np.ndarray  # (H, 2H, 3) float64, world frame, scaled
    camera: object          # sgbake.render.camera.Camera
    lobes: tuple | None     # (axis, sharpness, amplitude) authored on the dome, world frame, texture units
    aspect: float = 1.0
    brdf_file: str | None = None   # sgbake:brdf:file of the first specular material
    visibility_files: list = None  # per mesh: sgbake:visibility:file (None: domain none, or not baked)
    prefiltered_file: str | None = None  # sgbake:prefiltered:file of the dome (None: not baked)
    radiance_scale: np.ndarray = None    # (3,) usdLux intensity * 2^exposure * color


def _material_dict(m) -> dict:
    return {"diffuseColor": tuple(np.asarray(m.diffuse_color, float)),
            "specularColor": tuple(np.asarray(m.specular_color, float)),
            "metallic": float(m.metallic), "roughness": float(m.roughness), "ior": float(m.ior),
            "useSpecularWorkflow": int(bool(m.use_specular_workflow))}


def _authored_lobes(scene):
    """``sgbake:lobes:*`` of the DomeLight when the layer carries them, else None."""
    try:
        from pxr import Usd
    except ImportError:  # pragma: no cover - usd-core is a dependency
        return None
    stage = Usd.Stage.Open(str(scene.path))
    prim = stage.GetPrimAtPath(scene.dome.path)
    values = []
    for name in ("sgbake:lobes:axis", "sgbake:lobes:sharpness", "sgbake:lobes:amplitude"):
        attr = prim.GetAttribute(name)
        value = attr.Get() if attr else None
        if value is None or len(value) == 0:
            return None
        values.append(np.asarray(value, np.float64))
    return tuple(values)


def load_inputs(path, camera_path=None, env_width: int = 256) -> RenderInputs:
    """Read ``path`` and prepare meshes, materials, light and camera."""
    from sgbake.lighting.environment import load_environment, resample_latlong
    from sgbake.render.camera import Camera, frame_bounds
    from sgbake.scene.read import read_scene

    scene = read_scene(path)
    if scene.dome is None or scene.dome.texture is None:
        raise InputError("the scene has no DomeLight with a texture to light it", path)
    if not scene.meshes:
        raise InputError("the scene has no meshes to render", path)
    env, _ = load_environment(scene.dome.texture, rotate=scene.dome.rotation_y)
    env = np.asarray(env, np.float64)
    if env.shape[1] > env_width:
        env = np.asarray(resample_latlong(env, env_width), np.float64)
    env = env * scene.dome.radiance_scale
    names = sorted({m.material for m in scene.meshes if m.material})
    index = {name: k for k, name in enumerate(names)}
    materials = [_material_dict(scene.materials[name]) for name in names]
    default = len(materials)
    materials.append({"diffuseColor": (0.18, 0.18, 0.18)})  # UsdPreviewSurface fallback
    meshes = []
    for item in scene.meshes:
        mesh = item.mesh
        meshes.append((np.asarray(mesh.positions, float), np.asarray(mesh.normals, float),
                       np.asarray(mesh.faces, np.int64), index.get(item.material, default)))
    if camera_path is not None or scene.camera is not None:
        if camera_path is not None:
            cam, aspect = _named_camera(path, camera_path)
        else:
            info = scene.camera
            cam = Camera.from_matrix(info.to_world, info.fov_y, info.near, info.far)
            aspect = info.aspect
    else:
        lo = np.min([m[0].min(0) for m in meshes], axis=0)
        hi = np.max([m[0].max(0) for m in meshes], axis=0)
        cam, aspect = frame_bounds(lo, hi), 1.0
    brdf_file, vis_files = _baked_files(scene)
    lobes = _authored_lobes(scene)
    return RenderInputs(meshes, materials, env, cam, lobes, aspect, brdf_file, vis_files,
                        _prefiltered_file(scene), np.broadcast_to(scene.dome.radiance_scale, 3).astype(np.float64))


def _prefiltered_file(scene):
    """The resolved ``sgbake:prefiltered:file`` of the DomeLight, or None (empty: not baked)."""
    from pxr import Usd

    stage = Usd.Stage.Open(str(scene.path))
    prim = stage.GetPrimAtPath(scene.dome.path)
    return _resolved(prim, "sgbake:prefiltered:file") if prim else None


def _resolved(prim, name):
    attr = prim.GetAttribute(name)
    value = attr.Get() if attr else None
    if value is None:
        return None
    path = getattr(value, "resolvedPath", "") or ""
    return path or None


def _baked_files(scene):
    """The BRDF LUT of the first specular material and each mesh's SSDF file (vertex, texel or
    volume domain; None where the domain is none or the mesh was not baked)."""
    from pxr import Usd

    stage = Usd.Stage.Open(str(scene.path))
    brdf = None
    for name in sorted({m.material for m in scene.meshes if m.material}):
        prim = stage.GetPrimAtPath(name)
        model = prim.GetAttribute("sgbake:brdf:model")
        if prim and model and model.Get() not in (None, "diffuse"):
            brdf = brdf or _resolved(prim, "sgbake:brdf:file")
    vis = []
    for item in scene.meshes:
        prim = stage.GetPrimAtPath(item.path)
        domain = prim.GetAttribute("sgbake:visibility:domain") if prim else None
        vis.append(_resolved(prim, "sgbake:visibility:file")
                   if domain and domain.Get() in ("vertex", "texel", "volume") else None)
    return brdf, vis


def _named_camera(path, prim_path):
    """The UsdGeom.Camera at ``prim_path`` (vertical FOV from the vertical aperture and focal
    length, as USD's GfCamera defines them)."""
    import math

    from pxr import Usd, UsdGeom

    from sgbake.errors import UsageError
    from sgbake.render.camera import Camera

    stage = Usd.Stage.Open(str(path))
    prim = stage.GetPrimAtPath(prim_path) if prim_path.startswith("/") else None
    if prim is None or not prim.IsValid() or not prim.IsA(UsdGeom.Camera):
        raise UsageError(f"--camera {prim_path!r} is not a Camera prim of {path}")
    cam = UsdGeom.Camera(prim).GetCamera(Usd.TimeCode.Default())
    fov = 2.0 * math.atan(0.5 * cam.verticalAperture / cam.focalLength)
    m = np.array(UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(Usd.TimeCode.Default()), float).T
    clip = cam.clippingRange
    return (Camera.from_matrix(m, fov, float(clip.min), float(clip.max)),
            float(cam.horizontalAperture / cam.verticalAperture))
