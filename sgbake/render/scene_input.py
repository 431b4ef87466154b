"""A USD scene (or the baked layer over it) as the arrays both renderers take.

File handling is here, at the edge. The layer is opened once (:func:`sgbake.usd.layer.read_baked`,
the one reader of baked layers); on that stage ``sgbake.scene.read.read_scene`` gives meshes (world space),
UsdPreviewSurface materials, the DomeLight, the DistantLights and the camera; the dome texture is
loaded by the lighting stage's reader under the dome's rotation (any rotation) with the suns
splatted in, and scaled by the usdLux ``intensity * 2^exposure * color``, so the GL preview and the
reference see the same light. The reference's own light (:func:`reference_environment`) is the
dome's map in its frame plus each sun as a cone light, an independent check of the splat.

The baked lighting (the DomeLight's ``sgbake:lobes:*`` and ``sgbake:prefiltered:file``) stays in
texture units, as the asset contract stores it ("Radiance units"): the GL preview applies the same
scale once, through ``sgLightScale`` (``RenderInputs.radiance_scale``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from sgbake.errors import InputError
from sgbake.usd import _spec as spec


@dataclass
class RenderInputs:
    """What both renderers take from a (baked) scene.

    Attributes
    ----------
    meshes : list of (vertices (V, 3), normals (V, 3), faces (F, 3), material, uvs (V, 2) or None)
        World space, float64 / int64; ``material`` an index, or one per face (GeomSubsets).
    materials : list of dict
        Every UsdPreviewSurface input sgbake reads, per bound material in prim-path order, then
        the fallback material of unbound meshes (:meth:`sgbake.scene.read.Material.preview_surface_inputs`;
        :func:`sgbake.render.shade.preview_surface_terms` turns one into ``(kd, f0, roughness)``).
    environment : ndarray of shape (H, 2H, 3)
        float64, world frame, scaled by ``radiance_scale``.
    camera : sgbake.render.camera.Camera
    lobes : tuple or None
        ``(axis, sharpness, amplitude)`` authored on the dome (world frame, texture units).
    aspect : float
    brdf_file : str or None
        ``sgbake:brdf:file`` of the first specular material with a table.
    visibility_files : list
        Per mesh, ``sgbake:visibility:file`` (None: domain none, or not baked).
    prefiltered_file : str or None
        The dome's ``sgbake:prefiltered:file`` (None: not baked).
    radiance_scale : ndarray of shape (3,)
        usdLux ``intensity * 2^exposure * color``.
    specular : bool
        Whether any bound material is specular (:attr:`sgbake.scene.read.Material.is_specular`).
    to_local : list
        Per mesh, the world-to-local matrix (4, 4) of a moving prim whose own SSDF is in its local
        frame (``sgbake:visibility:space`` local); None for the others.
    scene_files : list
        Per mesh, a moving prim's ``sgbake:visibility:sceneFile`` (the static scene's probe volume);
        None for the others.
    spheres : list or None
        Per mesh, the world-space occluder spheres (M, 4) of every OTHER moving prim, posed at
        ``time`` (:func:`sgbake.occluders.pose.pose_spheres`); None when nothing moves.
    time : float or None
        The time code the meshes, spheres and camera are posed at (None: the read time of a
        stage without a time range).
    timeline : sgbake.scene.animation.Timeline or None
    poser : sgbake.scene.animation.ScenePoser or None
        Poses the scene at another time (:func:`pose_inputs`).
    occluders : list or None
        Per mesh, ``(spheres (M, 4) in the prim's frame, joints (M,) or None)`` as baked
        (``sgbake:occluder:spheres`` / ``joints``); None for a prim without spheres.
    camera_animated : bool
        Whether the camera comes from the scene (and so follows it in time); a framing camera
        made for a scene without one stays put.
    material_index : tuple
        ``({material prim path: index into materials}, index of the unbound fallback)``.
    dome_map : ndarray of shape (H, 2H, 3) or None
        The DomeLight's map in its own frame, scaled, without the DistantLights (the reference's).
    dome_to_world : ndarray of shape (3, 3) or None
        The dome's rotation (:attr:`sgbake.scene.lights.Dome.rotation`).
    suns : tuple
        Per DistantLight ``(direction (3,), half angle, energy (3,))``, energy ``∫ L dw`` in
        scene radiance units (:class:`sgbake.scene.lights.Sun`).
    """

    meshes: list
    materials: list
    environment: np.ndarray
    camera: object
    lobes: tuple | None
    aspect: float = 1.0
    brdf_file: str | None = None
    visibility_files: list = None
    prefiltered_file: str | None = None
    radiance_scale: np.ndarray = None
    specular: bool = False
    to_local: list = None
    scene_files: list = None
    spheres: list = None
    time: float | None = None
    timeline: object = None
    poser: object = None
    occluders: list = None
    camera_animated: bool = False
    material_index: tuple = None
    dome_map: np.ndarray = None
    dome_to_world: np.ndarray = None
    suns: tuple = ()


def _authored_lobes(dome):
    """``sgbake:lobes:*`` of the DomeLight when the layer carries them, else None."""
    if dome is None:
        return None
    values = [dome.get(name) for name in (spec.LOBES_AXIS, spec.LOBES_SHARPNESS, spec.LOBES_AMPLITUDE)]
    if any(v is None or len(v) == 0 for v in values):
        return None
    return tuple(np.asarray(v, np.float64) for v in values)


def load_inputs(path, camera_path=None, env_width: int = 256, time=None) -> RenderInputs:
    """Read ``path`` (opened once) and prepare meshes, materials, light and camera, posed at
    ``time`` (default: the stage's read time, :func:`sgbake.scene.animation.read_time`; another
    time is :func:`pose_inputs` of the result, which re-reads nothing).

    Raises
    ------
    InputError
        The scene has no textured DomeLight or no mesh (and :func:`sgbake.scene.read.read_scene`'s).
    UsageError
        ``camera_path`` is not a camera prim of the stage.
    """
    from sgbake.render.camera import Camera, frame_bounds
    from sgbake.scene.animation import ScenePoser
    from sgbake.scene.read import Material, read_scene
    from sgbake.usd.layer import read_baked

    baked = read_baked(path)
    scene = read_scene(path, camera=camera_path, stage=baked.stage)
    if scene.dome is None or scene.dome.texture is None:
        raise InputError("the scene has no DomeLight with a texture to light it", path)
    if not scene.meshes:
        raise InputError("the scene has no meshes to render", path)
    env, dome_map, suns = _environment(scene, env_width)
    names = sorted({m.material for m in scene.meshes if m.material}
                   | {p for m in scene.meshes if m.face_materials for p in m.face_materials[0] if p})
    index = {name: k for k, name in enumerate(names)}
    records = [scene.materials[name] for name in names] + [Material(path="")]  # unbound: fallbacks
    meshes = [_mesh_arrays(item, index, len(names)) for item in scene.meshes]
    if scene.camera is not None:
        info = scene.camera
        cam, aspect = Camera.from_matrix(info.to_world, info.fov_y, info.near, info.far), info.aspect
    else:
        lo = np.min([m[0].min(0) for m in meshes], axis=0)
        hi = np.max([m[0].max(0) for m in meshes], axis=0)
        cam, aspect = frame_bounds(lo, hi), 1.0
    dome = baked.environment.get(scene.dome.path)
    occluders = _occluder_sources(baked, scene)
    to_local, scene_files = _own_frames(baked, scene)
    inputs = RenderInputs(
        meshes, [m.preview_surface_inputs() for m in records], env, cam, _authored_lobes(dome), aspect,
        _brdf_file(baked, names), _visibility_files(baked, scene),
        None if dome is None else dome.get(spec.PREFILTERED_FILE),
        np.broadcast_to(scene.dome.radiance_scale, 3).astype(np.float64),
        any(m.is_specular for m in records), to_local, scene_files,
        _posed_spheres(baked.stage, scene.meshes, occluders, scene.time), scene.time, scene.timeline,
        ScenePoser(baked.stage, scene, camera_path), occluders, scene.camera is not None, (index, len(names)),
        dome_map, np.asarray(scene.dome.rotation, np.float64), suns)
    return inputs if time is None else pose_inputs(inputs, time)


def _environment(scene, env_width: int):
    """``(environment, dome_map, suns)`` of :class:`RenderInputs`: the world-frame map with the
    DistantLights splatted in (as the bake's stages see it), the dome's own map without them, and
    the suns as cone lights; every radiance times the usdLux scales."""
    from sgbake.lighting.environment import framed_map, load_environment, resample_latlong
    from sgbake.scene.lights import Sun, environment_frame

    def fit(m):
        m = np.asarray(m, np.float64)
        return np.asarray(resample_latlong(m, env_width), np.float64) if m.shape[1] > env_width else m

    scale = np.broadcast_to(scene.dome.radiance_scale, 3)
    frame = environment_frame(scene.dome, scene.lights)
    if frame is None:  # a turn about +Y and no sun: the world map is the reference's too
        env, _ = load_environment(scene.dome.texture, scene.dome.rotation_y)
        return fit(env) * scale, None, ()
    dome, _ = load_environment(scene.dome.texture)  # read once: the dome's own map, and under its frame
    env = fit(framed_map(dome, frame).world)
    dome = fit(dome)
    suns = tuple((np.asarray(s.direction, np.float64), s.half_angle, np.asarray(s.energy, np.float64))
                 for s in scene.lights if isinstance(s, Sun))
    return env * scale, dome * scale, suns


def reference_environment(inputs: RenderInputs):
    """The Monte Carlo reference's light (:class:`sgbake.render.reference.Environment`): the dome's
    own map turned by its rotation (no resampling) and each DistantLight sampled as a cone of its
    angle, not through the map the bake splats it into, so the reference checks that splat."""
    from sgbake.render.reference import Environment

    if inputs.dome_map is None:
        return Environment.from_latlong(inputs.environment)
    return Environment.from_latlong(inputs.dome_map, inputs.dome_to_world, suns=inputs.suns)


def _mesh_arrays(item, index, unbound):
    """``(vertices, normals, faces, material, uvs or None)``: ``material`` one index, or one per
    face for a mesh with GeomSubset materials (``SceneMesh.face_materials``)."""
    mesh = item.mesh
    material = index.get(item.material, unbound)
    if item.face_materials is not None:
        paths, per_face = item.face_materials
        material = np.array([index.get(p, material) if p else material for p in paths], np.int64)[per_face]
    return (np.asarray(mesh.positions, float), np.asarray(mesh.normals, float),
            np.asarray(mesh.faces, np.int64), material, mesh.uvs)


def pose_inputs(inputs: RenderInputs, time: float) -> RenderInputs:
    """``inputs`` posed at ``time``: the moving meshes, the occluder spheres, the world-to-local
    matrices of the prims whose SSDF is in their own frame, and the scene camera. Nothing is read
    again but the skinned meshes' points; the baked assets are the same (nothing is re-baked).
    ``time`` is used as given: clamp it first (:meth:`sgbake.scene.animation.Timeline.clamp`)."""
    from sgbake.render.camera import Camera

    poser = inputs.poser
    items = poser.meshes(time)
    index, unbound = inputs.material_index
    meshes = [_mesh_arrays(item, index, unbound) for item in items]
    to_local = [None if old is None else _inverse(item.to_world) for old, item in zip(inputs.to_local, items)]
    camera = inputs.camera
    if inputs.camera_animated:
        info = poser.camera(time)
        camera = Camera.from_matrix(info.to_world, info.fov_y, info.near, info.far)
    out = dataclasses.replace(inputs, meshes=meshes, to_local=to_local, camera=camera, time=float(time),
                              spheres=_posed_spheres(poser.stage, items, inputs.occluders, time))
    return out


def _inverse(matrix):
    """The world-to-local matrix of a prim: the inverse of its local-to-world, the
    pseudo-inverse when it is singular (a prim scaled to nothing at this time, which shows
    nothing)."""
    return np.linalg.pinv(np.asarray(matrix, np.float64))


def _own_frames(baked, scene):
    """``(to_local, scene_files)``: per mesh, the world-to-local matrix of a prim whose SSDF is in
    its own frame (``sgbake:visibility:space`` local) and its static-scene probe volume."""
    to_local, scene_files = [], []
    for item in scene.meshes:
        prim = baked.meshes.get(item.path)
        local = prim is not None and prim.value(spec.VISIBILITY_SPACE) == "local"
        to_local.append(_inverse(item.to_world) if local and item.to_world is not None else None)
        scene_files.append(prim.get(spec.VISIBILITY_SCENE_FILE) or None if local else None)
    return to_local, scene_files


def _occluder_sources(baked, scene):
    """Per mesh, ``(spheres (M, 4), joints (M,) or None)`` as the layer holds them; None for a
    prim without spheres."""
    out = []
    for item in scene.meshes:
        prim = baked.meshes.get(item.path)
        spheres = None if prim is None else prim.get(spec.OCCLUDER_SPHERES)
        if spheres is None or len(spheres) == 0 or item.to_world is None:
            out.append(None)
            continue
        joints = prim.get(spec.OCCLUDER_JOINTS)
        joints = np.asarray(joints, np.int64) if joints is not None and len(joints) else None
        out.append((np.asarray(spheres, np.float64).reshape(-1, 4), joints))
    return out


def _posed_spheres(stage, items, occluders, time):
    """Per mesh, the world-space spheres of every OTHER moving prim at ``time``; None when no
    prim carries spheres. A skinned prim's spheres follow their joints
    (:func:`sgbake.occluders.pose.pose_joint_spheres`), the others their prim's transform."""
    from sgbake.occluders.pose import pose_spheres

    posed = []
    for item, source in zip(items, occluders):
        if source is None:
            posed.append(np.zeros((0, 4)))
        elif source[1] is not None and item.skinning is not None:
            from pxr import Usd

            from sgbake.occluders.pose import pose_joint_spheres
            from sgbake.scene.skin import skinning_transforms

            when = Usd.TimeCode.EarliestTime() if time is None else Usd.TimeCode(float(time))
            transforms, skel_to_world = skinning_transforms(stage.GetPrimAtPath(item.path), item.skinning, when)
            posed.append(pose_joint_spheres(source[0], source[1], transforms, skel_to_world))
        else:
            posed.append(pose_spheres(source[0], item.to_world))
    if not any(len(s) for s in posed):
        return None
    return [np.concatenate([s for j, s in enumerate(posed) if j != i] or [np.zeros((0, 4))]) for i in range(len(posed))]


def _brdf_file(baked, names):
    """The BRDF LUT of the first (by prim path) material baked with a specular model."""
    for name in names:
        prim = baked.materials.get(name)
        if prim is not None and prim.value(spec.BRDF_MODEL) != "diffuse" and prim.get(spec.BRDF_FILE):
            return prim.get(spec.BRDF_FILE)
    return None


def _visibility_files(baked, scene):
    """Each mesh's SSDF file (vertex, texel or volume domain; None where the domain is none or
    the mesh was not baked)."""
    out = []
    for item in scene.meshes:
        prim = baked.meshes.get(item.path)
        baked_domain = prim is not None and prim.value(spec.VISIBILITY_DOMAIN) in ("vertex", "texel", "volume")
        out.append(prim.get(spec.VISIBILITY_FILE) if baked_domain else None)
    return out


def _say(info, message):
    if info is not None:
        info(message)


def preview_lighting(inputs: RenderInputs, lobes: int = 32, info=None):
    """The GL preview's :class:`sgbake.render.inputs.Lighting`: the layer's lobes (or ``lobes``
    fitted in memory when it carries none, :func:`sgbake.lighting.fit.fit_mixture`) and its
    prefiltered chain (None when not baked: no specular term).

    Baked lighting is in texture units (asset contract, "Radiance units"); the usdLux scale goes
    to ``sgLightScale`` once, for the lobes and the chain alike. ``info(message)`` hears what was
    made up for a layer that lacks something.
    """
    from sgbake.render.inputs import Lighting

    scale = np.asarray(inputs.radiance_scale if inputs.radiance_scale is not None else np.ones(3), np.float64)
    if inputs.lobes is not None:
        axis, sharp, amp = inputs.lobes
    else:
        from sgbake.lighting.fit import fit_mixture

        _say(info, "the layer carries no sgbake:lobes; fitting them in memory")
        fit = fit_mixture(inputs.environment / np.where(scale > 0, scale, 1.0), lobes=lobes)
        axis, sharp, amp = fit.axis, fit.sharpness, fit.amplitude
    chain = None
    if inputs.prefiltered_file:
        from sgbake.lighting import load_prefiltered

        chain = load_prefiltered(inputs.prefiltered_file)
    return Lighting(axis, sharp, amp, chain, scale)


def preview_lut(inputs: RenderInputs, lighting, info=None):
    """The BRDF lobe table the preview shades the specular term with: the layer's, or a 16 x 20
    GGX table built in memory (:func:`sgbake.render.inputs.brdf_lut`) when the layer has none;
    None when no material is specular or there is no chain to shade it with."""
    if not inputs.specular:
        return None
    if lighting.prefiltered is None:
        _say(info, "the layer carries no sgbake:prefiltered:file; shading without the specular term")
        return None
    if inputs.brdf_file:
        from sgbake.brdf.lut import load_lut

        return load_lut(inputs.brdf_file)
    from sgbake.render.inputs import brdf_lut

    _say(info, "the layer carries no BRDF LUT; fitting a 16x20 GGX table in memory")
    return brdf_lut(resolution=(16, 20))


def _instance_frames(inputs: RenderInputs):
    """``(visibility files, world-to-local matrices, scene files)`` per mesh: the inputs' own, and
    for an instance proxy (``SceneMesh.prototype``) whose baked properties composition hides
    (USD composes nothing authored below an instanceable prim from a layer over it) the baked
    layer's own opinions at the instance's path, read with Sdf: its prototype's own-frame SSDF
    and the scene's probe volume (docs/decisions/006-instancing.md)."""
    from sgbake.usd import assets

    count = len(inputs.meshes)
    files = list(inputs.visibility_files or [None] * count)
    frames = list(inputs.to_local or [None] * count)
    scenes = list(inputs.scene_files or [None] * count)
    poser = inputs.poser
    if poser is None or getattr(poser, "stage", None) is None:
        return files, frames, scenes
    layer = poser.stage.GetRootLayer()

    def own(path, name):
        spec_ = layer.GetAttributeAtPath(f"{path}.{name}")
        value = None if spec_ is None else spec_.default
        if value is not None and hasattr(value, "path"):  # an asset path, resolved from the layer (Ar)
            value = (assets.resolve(value.path, layer) or assets.anchor(value.path, layer)) if value.path else None
        return value

    for i, item in enumerate(poser.scene.meshes[:count]):
        if not item.prototype or frames[i] is not None or item.to_world is None:
            continue
        if own(item.path, spec.VISIBILITY_SPACE) != "local":
            continue
        frames[i] = _inverse(item.to_world)
        scenes[i] = own(item.path, spec.VISIBILITY_SCENE_FILE)
        if own(item.path, spec.VISIBILITY_DOMAIN) in ("vertex", "texel", "volume"):
            files[i] = own(item.path, spec.VISIBILITY_FILE)
    return files, frames, scenes


def preview_visibility(inputs: RenderInputs, assets: dict | None = None) -> list:
    """Per mesh, its :class:`sgbake.render.gl.MeshSsdf` (None: unoccluded); a probe volume is one
    file that every mesh names, read once. A moving prim's own SSDF is matched to its vertices in
    its local frame and read through the rotation into that frame; its static-scene probe volume
    rides along (``MeshSsdf.scene``); an instance reads its prototype's SSDF the same way
    (:func:`_instance_frames`). ``assets`` (file -> loaded asset) keeps the files read across
    calls: an animation reads each once."""
    from sgbake.render.gl import MeshSsdf
    from sgbake.visibility import load

    assets = {} if assets is None else assets

    def asset(f):
        if f not in assets:
            assets[f] = load(f)
        return assets[f]

    out = []
    files, frames, scenes = _instance_frames(inputs)
    for f, mesh, to_local, scene_file in zip(files, inputs.meshes, frames, scenes):
        scene = None if scene_file is None else MeshSsdf.from_asset(asset(scene_file), mesh[0])
        frame = None
        vertices = mesh[0]
        if to_local is not None:
            vertices = mesh[0] @ to_local[:3, :3].T + to_local[:3, 3]
            u, _, vt = np.linalg.svd(to_local[:3, :3])
            frame = u @ vt  # the rotation of the world-to-local map (polar decomposition)
        if f is None and scene is None:
            out.append(None)
            continue
        if f is None:  # nothing of its own occludes it: the scene's share only
            vis = MeshSsdf("none", np.zeros((1, 1), np.float32), 1, 0, 1, 1, frame=frame, scene=scene)
        else:
            vis = dataclasses.replace(MeshSsdf.from_asset(asset(f), vertices), frame=frame, scene=scene)
        out.append(vis)
    return out
