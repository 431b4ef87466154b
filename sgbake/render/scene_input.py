"""A USD scene (or the baked layer over it) as the arrays both renderers take.

File handling is here, at the edge. The layer is opened once (:func:`sgbake.usd.layer.read_baked`,
the one reader of baked layers); on that stage ``sgbake.scene.read.read_scene`` gives meshes (world space),
UsdPreviewSurface materials, the DomeLight, the DistantLights and the camera; the dome texture is
loaded by the lighting stage's reader under the dome's rotation (any rotation) with the suns
splatted in, and scaled by the usdLux ``intensity * 2^exposure * color``, so the GL preview and the
reference see the same light. The reference's own light (:func:`reference_environment`) is the
dome's map in its frame plus each sun as a cone light, an independent check of the splat.

What the GL preview takes from a bake comes from the engine output, read as an engine reads it:
:func:`sgbake.runtime.load` of the manifest beside the baked layer (``<scene>.sgbake.json``) and its
KTX2 files, through USD's asset resolver (a usdz of ``sgbake package`` too) — the lobes, the
light scale, the prefiltered chain's mips, the BRDF table and the SSDF atlases with their layout
constants. Geometry, camera and materials come from the composed stage, and so do the corners
the SSDF is sampled at (the USD point of each corner for the vertex domain, the
``primvars:sgbake:st`` lightmap for the texel domain, :func:`sgbake.export.primvar.mesh_corners`).
The baked lighting stays in texture units, as the asset contract stores it ("Radiance units"):
the GL preview applies the manifest's ``lightScale`` once, through ``sgLightScale``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from sgbake.errors import InputError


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
    runtime : sgbake.runtime.RuntimeScene or None
        The bake's engine output (:func:`sgbake.runtime.load`); None for a scene that is not a
        baked layer (the preview then fits lobes in memory and shades without chain or SSDF).
    aspect : float
    prims : list of str
        Per mesh, the key of its manifest entry (:func:`manifest_key`: its prim path, or a
        PointInstancer instance's prototype prim).
    radiance_scale : ndarray of shape (3,)
        usdLux ``intensity * 2^exposure * color``.
    specular : bool
        Whether any bound material is specular (:attr:`sgbake.scene.read.Material.is_specular`).
    to_local : list
        Per mesh, the world-to-local matrix (4, 4) of a prim whose own SSDF is in its local
        frame (the manifest's visibility ``space`` local: a moving prim, an instance of a shared
        prototype); None for the others.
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
    runtime: object
    aspect: float = 1.0
    prims: list = None
    radiance_scale: np.ndarray = None
    specular: bool = False
    to_local: list = None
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


def _runtime(path, baked):
    """The engine output of a baked layer (:func:`sgbake.runtime.load` through Ar, sized for
    the most lobes a preview block holds); None for a scene that is not a baked layer."""
    if not baked.data:
        return None
    from sgbake.render.gl import LOBE_LIMIT
    from sgbake.runtime import load
    from sgbake.runtime.loader import manifest_asset

    found = manifest_asset(path)
    if found is None:
        raise InputError("the baked layer has no engine manifest (<scene>.sgbake.json) beside it; bake again", path)
    return load(found, max_lobes=LOBE_LIMIT)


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
    runtime = _runtime(path, baked)
    occluders = occluder_sources(None if runtime is None else runtime.manifest, scene.meshes)
    own = {} if runtime is None else {m["prim"]: m["visibility"].get("space") for m in runtime.manifest["meshes"]}
    keys = [manifest_key(item, own) for item in scene.meshes]
    to_local = [_inverse(item.to_world) if own.get(key) == "local" and item.to_world is not None else None
                for item, key in zip(scene.meshes, keys)]
    inputs = RenderInputs(
        meshes, [m.preview_surface_inputs() for m in records], env, cam, runtime, aspect,
        keys, np.broadcast_to(scene.dome.radiance_scale, 3).astype(np.float64),
        any(m.is_specular for m in records), to_local,
        posed_spheres(baked.stage, scene.meshes, occluders, scene.time), scene.time, scene.timeline,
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
                              spheres=posed_spheres(poser.stage, items, inputs.occluders, time))
    return out


def _inverse(matrix):
    """The world-to-local matrix of a prim: the inverse of its local-to-world, the
    pseudo-inverse when it is singular (a prim scaled to nothing at this time, which shows
    nothing)."""
    return np.linalg.pinv(np.asarray(matrix, np.float64))


def manifest_key(item, entries) -> str:
    """The manifest entry that describes the mesh ``item`` (:class:`sgbake.scene.read.SceneMesh`):
    its own prim path, or, for a PointInstancer instance (named
    ``<instancer>/instance_<i>/...``, which has no prim of its own), its prototype prim's, whose
    entry every instance of that prototype shares (docs/engine-output.md)."""
    if item.path in entries or not item.prototype or item.prototype not in entries:
        return item.path
    return item.prototype


def occluder_sources(manifest, items) -> list:
    """Per mesh of ``items`` (:class:`sgbake.scene.read.SceneMesh`), ``(spheres (M, 4) in the
    prim's own frame, joints (M,) or None)`` as the manifest holds them (``meshes[i].occluders``,
    docs/engine-output.md); None for a prim without spheres or a still one, and for every mesh
    without a manifest."""
    entries = {} if manifest is None else {m["prim"]: m.get("occluders") for m in manifest["meshes"]}
    out = []
    for item in items:
        entry = entries.get(manifest_key(item, entries))
        if not entry or not entry["spheres"] or item.to_world is None:
            out.append(None)
            continue
        joints = np.asarray(entry["joints"], np.int64) if entry["joints"] else None
        out.append((np.asarray(entry["spheres"], np.float64).reshape(-1, 4), joints))
    return out


def posed_spheres(stage, items, occluders, time):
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


def _say(info, message):
    if info is not None:
        info(message)


def preview_lighting(inputs: RenderInputs, lobes: int = 32, info=None):
    """The GL preview's :class:`sgbake.render.inputs.Lighting`: the manifest's lobes and light
    scale and the prefiltered chain's KTX2 mips (None when not baked: no specular term), or, for
    a scene that is not a baked layer, ``lobes`` fitted in memory
    (:func:`sgbake.lighting.fit.fit_mixture`) under the dome's usdLux scale.

    Baked lighting is in texture units (asset contract, "Radiance units"); the light scale goes
    to ``sgLightScale`` once, for the lobes and the chain alike. The chain is the KTX2 cube as
    stored (RGBA16F: the bake's float32 levels rounded to half, at most 4.9e-4 relative,
    docs/engine-output.md). ``info(message)`` hears what was made up for a scene that lacks
    something.
    """
    from sgbake.render.inputs import Lighting

    runtime = inputs.runtime
    light = None if runtime is None else runtime.manifest["lighting"]
    if light is None:
        from sgbake.lighting.fit import fit_mixture

        scale = np.asarray(inputs.radiance_scale if inputs.radiance_scale is not None else np.ones(3), np.float64)
        _say(info, "the layer carries no baked lobes; fitting them in memory")
        fit = fit_mixture(inputs.environment / np.where(scale > 0, scale, 1.0), lobes=lobes)
        return Lighting(fit.axis, fit.sharpness, fit.amplitude, None, scale)
    chain = None
    if runtime.prefiltered is not None:
        from sgbake.lighting import PrefilteredEnvironment

        entry = light["prefiltered"]
        chain = PrefilteredEnvironment([m[..., :3] for m in runtime.prefiltered], entry["levelSharpness"],
                                       path=entry["texture"]["file"])
    lobes_ = light["lobes"]
    return Lighting(np.asarray(lobes_["axis"], np.float64).reshape(-1, 3), np.asarray(lobes_["sharpness"], np.float64),
                    np.asarray(lobes_["amplitude"], np.float64).reshape(-1, 3), chain,
                    np.asarray(light["lightScale"]["rgb"], np.float64))


def preview_lut(inputs: RenderInputs, lighting, info=None):
    """The BRDF lobe table the preview shades the specular term with: the manifest's table of
    the first (by prim path) material baked with a specular model, read from the KTX2 array
    (bit-exact, RGBA32F), or a 16 x 20 GGX table built in memory
    (:func:`sgbake.render.inputs.brdf_lut`) when the bake has none; None when no material is
    specular or there is no chain to shade it with."""
    if not inputs.specular:
        return None
    if lighting.prefiltered is None:
        _say(info, "the layer carries no prefiltered chain; shading without the specular term")
        return None
    runtime = inputs.runtime
    brdf = None if runtime is None else runtime.manifest["brdf"]
    materials = [] if runtime is None else sorted(runtime.manifest["materials"], key=lambda m: m["prim"])
    table = next((brdf["tables"][m["table"]] for m in materials if m["model"] != "diffuse" and m["table"] is not None),
                 None)
    if table is not None:
        return _table_lut(runtime.brdf_tables[table["texture"]][table["layer"]], table)
    from sgbake.render.inputs import brdf_lut

    _say(info, "the layer carries no BRDF LUT; fitting a 16x20 GGX table in memory")
    return brdf_lut(resolution=(16, 20))


def _table_lut(texture, table):
    """The :class:`sgbake.brdf.lut.Lut` of a table loaded from the KTX2 array ``texture``
    ``(n_rough, J * n_cos, 4)`` with its manifest entry: the inverse of :meth:`Lut.texture`
    (layout ``lobes-side-by-side``, J tiles of (delta, log eta, E_A, E_B)), bit-exact."""
    from sgbake.brdf.lut import LAYOUT, Lut
    from sgbake.errors import AssetError

    if table["layout"] != LAYOUT:
        raise AssetError(f"BRDF table layout {table['layout']!r}, this reader knows {LAYOUT!r}", table.get("source"))
    lobes = int(table["lobes"])
    n_rough, width = texture.shape[:2]
    data = texture.reshape(n_rough, lobes, width // lobes, 4).transpose(0, 2, 1, 3)
    # the variant says whether the lobes are cut by the exact cosine (manifests before it: not)
    return Lut(np.ascontiguousarray(data), table["model"], variant=table.get("variant", "cosine-weighted"),
               roughness_range=tuple(table["roughnessRange"]))


def _mesh_ssdf(vis, vertices, faces, corners, prim):
    """A :class:`sgbake.render.gl.MeshSsdf` of the loaded atlas ``vis``
    (:class:`sgbake.runtime.MeshVisibility`) for a mesh drawn with ``faces``, its SSDF sampled
    at ``corners`` (:func:`sgbake.export.primvar.mesh_corners`: the USD point and the lightmap UV
    of each corner). The atlas is dequantized as the UNORM sampler and ``sgSsdfDequantize`` would
    (``d = code / (2^B - 1) * x + y`` in float32). A vertex-domain SSDF whose sample count is not
    the mesh's point count, or a render vertex that two USD points share, is an
    :class:`~sgbake.errors.AssetError` (the bake is stale); a texel-domain mesh without the
    lightmap primvar returns None (drawn unoccluded; the caller says so)."""
    from sgbake.errors import AssetError
    from sgbake.render.gl import MeshSsdf

    codes = np.float32(np.iinfo(vis.atlas.dtype).max)
    atlas = vis.atlas.astype(np.float32) / codes * vis.dequantize[0] + vis.dequantize[1]
    tile, gutter, stored, per_row = (int(v) for v in vis.tiles)
    common = dict(domain=vis.domain, atlas=atlas, tile_size=tile, gutter=gutter, stored_resolution=stored,
                  per_row=per_row)
    entry = vis.entry
    if vis.domain == "volume":
        return MeshSsdf(dims=np.asarray(entry["volumeDims"], np.int64),
                        box=np.asarray(entry["volumeBox"], np.float64).reshape(2, 3), **common)
    points, lightmap = corners
    faces = np.asarray(faces, np.int64)
    if vis.domain == "vertex":
        if points is None or points.max(initial=-1) >= int(entry["sampleCount"]):
            raise AssetError(f"the vertex-domain SSDF has {entry['sampleCount']} samples, the mesh's points do not "
                             "match them (the bake is stale: rebake)", prim)
        samples = np.zeros(len(vertices), np.int64)
        samples[faces.reshape(-1)] = points
        if not np.array_equal(samples[faces].reshape(-1), points):
            raise AssetError("two USD points of the mesh share one drawn vertex (the bake is stale: rebake)", prim)
        return MeshSsdf(vertex_samples=samples, **common)
    if lightmap is None:
        return None
    triangles = len(faces)
    return MeshSsdf(uv_vertex=faces.reshape(-1), uv_faces=np.arange(3 * triangles, dtype=np.int64).reshape(-1, 3),
                    uvs=np.asarray(lightmap, np.float32), lightmap_size=tuple(int(v) for v in entry["lightmapSize"]),
                    **common)


def preview_visibility(inputs: RenderInputs, assets: dict | None = None, info=None) -> list:
    """Per mesh, its :class:`sgbake.render.gl.MeshSsdf` (None: unoccluded) from the loaded
    engine output (:attr:`RenderInputs.runtime`): the mesh's atlas and, for a moving prim, the
    static scene's probe volume (``MeshSsdf.scene``); a prim whose SSDF is in its own frame
    (a moving prim, an instance of a shared prototype) reads it through the rotation into that
    frame (``sgSsdfFrame``). The corners come from the stage (:func:`_corners`); ``assets``
    keeps them across calls (the topology does not change in time): an animation reads each
    once. ``info(message)`` hears of a texel-domain mesh drawn unoccluded for want of its
    lightmap primvar."""
    assets = {} if assets is None else assets
    runtime = inputs.runtime
    out = []
    prims = inputs.prims or [None] * len(inputs.meshes)
    frames = inputs.to_local or [None] * len(inputs.meshes)
    for prim, mesh, to_local in zip(prims, inputs.meshes, frames):
        own = None if runtime is None else runtime.visibility.get(prim)
        volume = None if runtime is None else runtime.scene_volumes.get(prim)
        if own is None and volume is None:
            out.append(None)
            continue
        if prim not in assets:
            assets[prim] = (None if own is None else _mesh_ssdf(own, mesh[0], mesh[2], _corners(inputs, prim, mesh),
                                                                prim),
                            None if volume is None else _mesh_ssdf(volume, mesh[0], mesh[2], (None, None), prim))
            if own is not None and assets[prim][0] is None:
                _say(info, f"{prim}: no {own.entry.get('uvPrimvar') or 'primvars:sgbake:st'} lightmap on the mesh "
                           f"({own.entry.get('uvPrimvarReason', 'not found')}); drawn without its SSDF")
        vis, scene = assets[prim]
        frame = None
        if to_local is not None:
            u, _, vt = np.linalg.svd(to_local[:3, :3])
            frame = u @ vt  # the rotation of the world-to-local map (polar decomposition)
        if vis is None and scene is None:
            out.append(None)
            continue
        if vis is None:  # nothing of its own occludes it: the scene's share only
            vis = _scene_share_only()
        out.append(dataclasses.replace(vis, frame=frame, scene=scene))
    return out


def _scene_share_only():
    """The SSDF of a moving prim nothing of its own occludes (drawn for its scene share alone)."""
    from sgbake.render.gl import MeshSsdf

    return MeshSsdf("none", np.zeros((1, 1), np.float32), 1, 0, 1, 1)


def _corners(inputs, prim, mesh):
    """:func:`sgbake.export.primvar.mesh_corners` of the mesh's prim on the inputs' stage."""
    from sgbake.export.primvar import mesh_corners

    stage = None if inputs.poser is None else inputs.poser.stage
    if stage is None:
        return None, None
    return mesh_corners(stage.GetPrimAtPath(prim), inputs.time, len(mesh[2]))
