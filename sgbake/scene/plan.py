"""The bake plan: which stages a scene needs, which it skips and why, and each stage's cache key.

Rules:

* **lighting**: the SG lobe fit always runs when the scene has a DomeLight (diffuse shading uses
  the lobes); the lobe count follows ``max_error`` unless ``lobes`` is fixed.
* **prefiltered**: the chain is baked only when some material is specular; it spans only the
  sharpness the scene's roughness values need (:func:`sgbake.lighting.params.chain_for_roughness`).
  It is a stage of its own, so a roughness change that moves the chain never re-runs the lobe fit.
* **brdf**: one lobe table per distinct model among the specular materials; none when no material
  is specular. A table spans every roughness in [0, 1] at every view angle, so a material's
  roughness is not among its inputs: changing a roughness never re-fits a table.
* **visibility**: one stage per mesh; a mesh that nothing occludes (no ray from any sample point
  above its horizon hits the scene) gets domain ``none`` and no file. Static meshes are occluded
  by the static meshes only; a dynamic mesh gets its self-occlusion, baked in its local frame
  from its own geometry (``sgbake:visibility:space = local``), which turns with it.
* **occluders**: a dynamic mesh (``sgbake:dynamic = true`` on it or an ancestor, or
  ``--dynamic PRIM``) gets a sphere set in its local frame, which the runtime moves with it and
  tests every receiver's lobes against (:mod:`sgbake.occluders`); a scene where nothing moves
  gets none.

Each stage carries the typed parameter record its task takes (:mod:`sgbake.params`), and a key
(:func:`sgbake.scene.cache.stage_key`) over exactly the inputs it reads and the record's
:meth:`~sgbake.params.StageParams.key_params`, so a change re-runs only the stages that depend on it.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

from sgbake.brdf.params import BrdfTableParams
from sgbake.errors import UsageError
from sgbake.lighting.params import ChainParams, LightingParams, chain_for_roughness
from sgbake.occluders.params import SphereFitParams
from sgbake.params import StageParams, check_as
from sgbake.scene.cache import hash_file, hash_mesh, stage_key
from sgbake.visibility.params import SsdfParams

VISIBILITY_POLICIES = ("auto", "vertex", "texel", "volume", "none")

#: ``--visibility auto``: a mesh of at most this many vertices is sampled in a lightmap (texel
#: domain), a denser one at its vertices. A low-poly mesh's vertices are too far apart to carry
#: its shadows (the vertex domain interpolates the signed distances across each triangle); above
#: this size xatlas's unwrap (superlinear, single-threaded) costs more than the vertex domain's
#: whole bake and the vertices are dense enough to sample by (docs/decisions/063-auto-visibility-domain.md).
AUTO_TEXEL_VERTICES = 10_000

#: A mesh of at most this many vertices is small: its visibility stage shares a task with other
#: small meshes' (:data:`BATCH_STAGES` a task), which builds the occluder scene once for all of
#: them (measured: a scene of many eight-vertex boxes spent most of each box's stage building
#: the whole scene's BVH again, decision 006). The bytes of each stage are the same either way.
SMALL_MESH_VERTICES = 256

#: Small meshes' stages per task: enough that the scene build is a small share of a task, few
#: enough that a scene of thousands of props still spreads over a pool's or cluster's workers.
BATCH_STAGES = 64

#: A scene with at least this many small meshes (not instances) is crowded: with ``--visibility
#: auto`` and no ``--lightmap-size``, each small mesh's lightmap is :data:`CROWD_LIGHTMAP` on a
#: side instead of the per-mesh default (32, :func:`sgbake.visibility.texel.default_lightmap_size`),
#: which for an eight-vertex box is 300 KB and 0.22 s of the bake per box at the bake's 48^2 rays
#: (docs/decisions/006-instancing.md; a scene of a few props keeps the per-mesh default).
CROWD_MESHES = 32

#: Lightmap side of a small mesh in a crowded scene: a 12^2 region of its task's shared atlas
#: whose charts fill the inner 10^2 (xatlas at 10, one texel of ring, texel.INSET_TEXELS), the
#: side of the per-mesh lightmaps crowded meshes had before (docs/decisions/006-instancing.md).
#: Charts moved by half a texel instead (an 11^2 region) cost image error: 100 boxes 0.1047
#: against 0.0946 (docs/decisions/200-shared-lightmap-atlas.md).
CROWD_LIGHTMAP = 12

#: Stored tile side of a small mesh's SSDF in a crowded scene (at most the ray map's R; the
#: bake's default is 16): 256 boxes at R 48 in shared atlases, 43.0 KB of assets a box (the
#: engine's KTX2 copy included; the issue's bound is 50) and the boxes' image error 0.2147,
#: against 0.2137 for the per-mesh 10^2 lightmaps of 12^2 tiles before atlases (50.4 KB) and
#: 0.2153 at 11^2 tiles (49.8 KB; docs/decisions/191-small-mesh-bake-costs.md, 200).
CROWD_STORED = 10

UNOCCLUDED = "unoccluded: nothing blocks any direction above the mesh's horizon, no SSDF"


def auto_domain(mesh) -> str:
    """The domain ``--visibility auto`` picks for ``mesh`` (:data:`AUTO_TEXEL_VERTICES`)."""
    return "texel" if mesh.vertex_count <= AUTO_TEXEL_VERTICES else "vertex"


@dataclasses.dataclass(frozen=True)
class BakeOptions(StageParams):
    """The ``sgbake bake`` options. Each stage's settings are checked and carried by its own
    record (:meth:`lighting`, :meth:`chain`, :meth:`brdf`, :meth:`ssdf`), which hold every
    default and limit; this record holds the bake's own defaults where they differ from the
    standalone commands' (the reasons are in those records)."""

    lobes: int | None = None
    #: None (with no ``lobes``): K by pixel errors (:func:`sgbake.lighting.select.select_lobes`).
    max_error: float | None = None
    base_size: int = ChainParams.BAKE_BASE_SIZE  # the largest first-level face
    sanitize: bool = False
    brdf_lobes: int = BrdfTableParams.BAKE_LOBES
    brdf_resolution: tuple = BrdfTableParams.BAKE_RESOLUTION
    visibility: str = "auto"
    ssdf_resolution: int = SsdfParams.BAKE_RESOLUTION
    lightmap_size: int | None = None  # texel domain; None: sgbake.visibility.texel's default
    no_cache: bool = False  # ignore the cache and run every stage
    dynamic: tuple = ()  # prim paths that move (with their descendants), besides sgbake:dynamic
    occluder_spheres: int = SphereFitParams.default("count")

    def lighting(self, rotate: float = 0.0, frame=None, gamma_sharpness=()) -> LightingParams:
        """The lobe fit's record: a fixed ``--lobes``, else ``--max-error``'s radiance search, else
        K by pixel errors with the Γ_L target at ``gamma_sharpness``; ``frame``: a
        :class:`sgbake.lighting.environment.EnvironmentFrame` or None (``rotate`` alone)."""
        pixel = self.lobes is None and self.max_error is None
        return LightingParams(lobes=self.lobes, max_error=None if self.lobes else self.max_error,
                              rotate=round(float(rotate), 9), sanitize=bool(self.sanitize), frame=frame,
                              pixel=pixel, gamma_sharpness=tuple(gamma_sharpness) if pixel else ())

    def chain(self, sharpness=(), base_size: int | None = None, rotate: float = 0.0, frame=None) -> ChainParams:
        """The prefiltered chain's record at the planned levels and base size (``frame``: as
        :meth:`lighting`)."""
        return ChainParams(sharpness=tuple(float(e) for e in sharpness),
                           base_size=int(self.base_size if base_size is None else base_size),
                           rotate=round(float(rotate), 9), sanitize=bool(self.sanitize), frame=frame)

    def brdf(self, model: str) -> BrdfTableParams:
        """The lobe table's record for ``model``."""
        return BrdfTableParams.for_bake(model, self.brdf_lobes, self.brdf_resolution)

    def ssdf(self, domain: str) -> SsdfParams:
        """The SSDF record of one mesh (or the scene's probe volume) sampled in ``domain``."""
        return SsdfParams(domain=domain, resolution=int(self.ssdf_resolution),
                          lightmap_size=self.lightmap_size if domain == "texel" else None)

    def occluders(self) -> SphereFitParams:
        """The sphere fit's record of a dynamic mesh."""
        return SphereFitParams(count=int(self.occluder_spheres))

    def check(self):
        check_as(self.occluders(), {"--count": "--occluder-spheres"})
        if self.visibility not in VISIBILITY_POLICIES:
            raise UsageError(f"--visibility must be one of {', '.join(VISIBILITY_POLICIES)}, "
                             f"got {self.visibility!r}")
        if self.lobes is None and self.max_error is not None:
            check_as(LightingParams(max_error=self.max_error), {})
        elif self.lobes is not None:
            check_as(LightingParams(lobes=self.lobes), {})
        check_as(self.chain(), {})
        check_as(self.brdf("ggx"), {"--lobes": "--brdf-lobes", "--resolution": "--brdf-resolution"})
        check_as(SsdfParams(domain="texel", resolution=self.ssdf_resolution, lightmap_size=self.lightmap_size),
                 {"--resolution": "--ssdf-resolution"})
        return self

    def to_json(self) -> dict:
        out = super().to_json()
        out["brdf_resolution"] = [int(r) for r in self.brdf_resolution]
        # --no-cache decides how the bake runs, not what it writes: the layer does not record it.
        out.pop("no_cache")
        # Only a bake with something dynamic records the occluder options, so a static scene's
        # layer reads as it did before occluders existed.
        if not self.dynamic:
            out.pop("dynamic")
        if self.occluder_spheres == SphereFitParams.default("count"):
            out.pop("occluder_spheres")
        return out


@dataclasses.dataclass
class Stage:
    """One planned stage.

    Attributes
    ----------
    name : str
        ``lighting``, ``prefiltered``, ``brdf:<model>``, ``visibility:<mesh prim path>``.
    kind : str
        ``lighting``, ``prefiltered``, ``brdf`` or ``visibility``.
    action : str
        ``bake``, ``cached`` or ``skip``.
    reason : str
        Why, in words, for ``--dry-run``.
    key : str or None
        Cache key (None for skipped stages).
    params : StageParams or None
        The record the stage's task takes (None for stages that are skipped outright).
    targets : list of str
        Prim paths that receive the stage's properties.
    source : str or None
        The input file a lighting or chain stage reads (the DomeLight's map).
    index : int or None
        The mesh a visibility or occluder stage works on (its index in the scene's meshes).
    occluders : tuple of int or None
        Visibility stages: the scene's meshes that occlude (with ``space == "local"``, the
        target alone, in its local frame).
    space : str
        Visibility stages: ``world`` or ``local`` (:data:`sgbake.usd._spec.VISIBILITY_SPACE`).
    box : ndarray of shape (2, 3) or None
        A probe volume's box when it is not the occluders' bounds (the static scene's volume,
        which spans where the dynamic prims go: :func:`scene_volume_box`).
    prototype : str
        The prototype key of an instance's own-frame stage (every instance's stage has the
        same key and publishes one asset folder); empty otherwise.
    batch : int or None
        Small meshes' visibility stages that run as one task (:data:`SMALL_MESH_VERTICES`), the
        same number for each stage of the task; None: a task of its own.
    packed : bool
        A crowded scene's small texel stage: its task packs the lightmaps of its stages into one
        shared atlas (:func:`sgbake.scene.tasks.run_visibility_atlas`), each mesh a region.
    """

    name: str
    kind: str
    action: str
    reason: str
    key: str | None = None
    params: StageParams | None = None
    targets: list = dataclasses.field(default_factory=list)
    source: str | None = None
    index: int | None = None
    occluders: tuple | None = None
    space: str = "world"
    box: object = None
    prototype: str = ""
    batch: int | None = None
    packed: bool = False

    def to_json(self) -> dict:
        out = {"name": self.name, "kind": self.kind, "action": self.action, "reason": self.reason,
               "key": self.key, "targets": self.targets,
               "params": None if self.params is None else self.params.to_json()}
        if self.prototype:
            out["prototype"] = self.prototype
        return out


@dataclasses.dataclass
class Plan:
    stages: list
    scene: object
    options: BakeOptions

    def by_name(self, name: str) -> Stage:
        for s in self.stages:
            if s.name == name:
                return s
        raise KeyError(name)

    def to_run(self):
        return [s for s in self.stages if s.action == "bake"]

    def to_json(self) -> list:
        return [s.to_json() for s in self.stages]


def brdf_model_of(material) -> str:
    """The sgbake BRDF model of a scene material: ``ggx`` when specular (UsdPreviewSurface's
    specular lobe is GGX, per its spec), else ``diffuse``."""
    return "ggx" if material.is_specular else "diffuse"


def make_plan(scene, options: BakeOptions, *, cache=None, occlusion=None) -> Plan:
    """Plan the stages of a bake.

    Parameters
    ----------
    scene : sgbake.scene.Scene
    options : BakeOptions
    cache : sgbake.scene.cache.Cache, optional
        Stages whose key is in the cache are marked ``cached``.
    occlusion : callable, optional
        ``occlusion(meshes, index) -> bool``, whether anything occludes mesh ``index``
        (default :func:`sgbake.visibility.is_occluded_anywhere`); only called for meshes whose
        visibility stage is not cached (the cached result remembers its domain).
    """
    options.check()
    if scene.dome is None:
        raise UsageError("the scene has no DomeLight; sgbake bakes environment lighting")
    if scene.dome.texture is None:
        raise UsageError(f"the DomeLight {scene.dome.path} has no inputs:texture:file")
    stages = []
    specular = {p: m for p, m in scene.materials.items() if m.is_specular}
    unbound = [m.path for m in scene.meshes if m.material is None]
    stages += _lighting_stages(scene, options, specular)
    stages += _brdf_stages(scene, options, specular)
    geometry = _geometry(scene, dynamic_meshes(scene, options.dynamic))
    stages += _visibility_stages(scene, options, geometry)
    stages += _scene_volume_stages(scene, options, geometry)
    stages += _occluder_stages(scene, options, geometry)
    plan = Plan(stages, scene, options)
    _mark_cached(plan, cache, occlusion, no_cache=options.no_cache)
    _batch_small_meshes(plan)
    if unbound:
        plan.unbound = unbound
    return plan


def _lighting_stages(scene, options: BakeOptions, specular: dict) -> list:
    """The lobe fit and the prefiltered chain: separate stages, so a roughness change that moves
    the chain's range re-runs the chain only, never the lobe fit."""
    from sgbake.scene.lights import environment_frame

    env = str(scene.dome.texture)
    env_hash = hash_file(scene.dome.texture)
    # A dome under any rotation and the DistantLights folded into its map travel as the records'
    # ``frame`` (None for a turn about +Y and no sun: ``rotate`` alone, the keys of old scenes).
    frame = environment_frame(scene.dome, scene.lights)
    rotate = scene.dome.rotation_y if frame is None else 0.0
    rough = roughness_used(specular)
    lighting = options.lighting(rotate, frame, _gamma_sharpness(rough))
    lobes_reason = (f"{options.lobes} lobes" if options.lobes else
                    f"lobe count for max error {options.max_error:g}" if options.max_error is not None else
                    _pixel_reason(lighting))
    suns = "".join(f"; {light.describe()} folded into the environment" for light in scene.lights)
    if scene.dome.tilted:
        suns = f"; dome tilted off +Y (lobes turned exactly, chain read turned){suns}"
    stages = [Stage("lighting", "lighting", "bake", f"{lobes_reason}; needed for diffuse and specular shading{suns}",
                    stage_key("lighting", {"environment": env_hash}, lighting.key_params()), lighting,
                    [scene.dome.path], source=env)]
    levels, base = chain_for_roughness(rough, options.base_size)
    if not levels:
        stages.append(Stage("prefiltered", "prefiltered", "skip", "no specular material in the scene",
                            None, None, [scene.dome.path]))
        return stages
    chain = options.chain(levels, base, rotate, frame)
    textured = sum(1 for m in specular.values() if "roughness" in m.textures)
    texels = f" ({textured} from roughness texels)" if textured else ""
    stages.append(Stage("prefiltered", "prefiltered", "bake",
                        f"{len(specular)} specular material(s), roughness {rough[0]:.3g}..{rough[-1]:.3g}{texels}: "
                        f"{len(levels)} levels, sharpness {levels[-1]:g}..{levels[0]:g}, base {base}{suns}",
                        stage_key("prefiltered", {"environment": env_hash}, chain.key_params()), chain,
                        [scene.dome.path], source=env))
    return stages


def _gamma_sharpness(rough) -> tuple:
    """The Γ_L target's sharpness values: :data:`sgbake.lighting.select.GAMMA_SHARPNESS` when a
    material is specular, none for a diffuse-only scene. Not the roughness values themselves, so
    a roughness change re-runs the chain only, never the lobe fit (the reason is in
    :mod:`sgbake.lighting.select`)."""
    from sgbake.lighting.select import GAMMA_SHARPNESS

    return tuple(GAMMA_SHARPNESS) if rough else ()


def _pixel_reason(lighting) -> str:
    from sgbake.lighting.select import LADDER, TARGETS

    gamma = (f", Γ_L {TARGETS['gamma']:g} at sharpness {', '.join(f'{e:g}' for e in lighting.gamma_sharpness)}"
             if lighting.gamma_sharpness else "")
    return (f"lobe count from {', '.join(map(str, LADDER))} by pixel errors (irradiance {TARGETS['irradiance']:g}, "
            f"shadowed irradiance {TARGETS['shadowed_irradiance']:g}{gamma})")


def roughness_used(specular: dict) -> list:
    """The roughness values the specular materials take, sorted: each material's constant, or
    the least and greatest of its roughness texels after scale and bias, clamped to [0, 1]
    (:meth:`sgbake.scene.read.Material.roughness_range`): the chain spans what the texels ask for,
    and a texture rough everywhere needs no sharp levels."""
    return sorted(r for m in specular.values() for r in m.roughness_range())


def _brdf_stages(scene, options: BakeOptions, specular: dict) -> list:
    """One lobe table per model among the specular materials."""
    models = {}
    for path, material in scene.materials.items():
        models.setdefault(brdf_model_of(material), []).append(path)
    stages = []
    for model, paths in sorted(models.items()):
        if model == "diffuse":
            continue
        params = options.brdf(model)
        stages.append(Stage(f"brdf:{model}", "brdf", "bake", f"{len(paths)} specular material(s) use {model}",
                            stage_key("brdf", {}, params.key_params()), params, sorted(paths)))
    if not specular:
        stages.append(Stage("brdf", "brdf", "skip", "no specular material in the scene: no BRDF lobe table",
                            None, None, sorted(models.get("diffuse", []))))
    return stages


def dynamic_meshes(scene, extra_paths=()) -> set:
    """Indices of the scene's meshes that move: marked ``sgbake:dynamic`` in the scene, or at or
    under one of ``extra_paths`` (``--dynamic PRIM``; a path that matches no mesh is an error)."""
    extra = [str(p).rstrip("/") for p in extra_paths]
    for path in extra:
        if not any(m.path == path or m.path.startswith(path + "/") for m in scene.meshes):
            raise UsageError(f"--dynamic {path}: no mesh at or under that prim path")
    return {i for i, m in enumerate(scene.meshes)
            if getattr(m, "dynamic", False) or any(m.path == p or m.path.startswith(p + "/") for p in extra)}


def local_mesh(item):
    """The mesh of a :class:`~sgbake.scene.read.SceneMesh` in its prim's own frame: the mesh
    read from its authored points (``rest``; a skinned mesh's bind pose in skeleton space), or,
    for a mesh read without it, the world mesh through the inverse local-to-world matrix (normals
    through its transpose, renormalised)."""
    import numpy as np

    from sgbake.io.meshes import Mesh

    if getattr(item, "rest", None) is not None:
        return item.rest
    mesh = item.mesh
    if item.to_world is None:
        return mesh
    inverse = np.linalg.inv(np.asarray(item.to_world, np.float64))
    positions = mesh.positions @ inverse[:3, :3].T + inverse[:3, 3]
    normals = mesh.normals @ np.asarray(item.to_world, np.float64)[:3, :3]
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = normals / np.where(length > 0.0, length, 1.0)
    return Mesh(positions, mesh.faces, normals, mesh.uvs, mesh.name, mesh.source, mesh.normals_from_source)


def _local_hash(item) -> str:
    """The hash of a dynamic mesh as its stages see it: its own-frame mesh, and for a skinned mesh
    the joints and weights its spheres follow."""
    import json

    from sgbake.scene.cache import hash_arrays, hash_bytes

    base = hash_mesh(local_mesh(item))
    skin = getattr(item, "skinning", None)
    if skin is None:
        return base
    doc = {"mesh": base, "joints": list(skin.joints), "influences": hash_arrays(skin.indices, skin.weights)}
    return hash_bytes(json.dumps(doc, sort_keys=True).encode())


def motion_of(item) -> str:
    """Why a dynamic mesh moves, in words (the plan's reasons and ``--dry-run``)."""
    motion = getattr(item, "motion", "")
    if motion.startswith("transform "):
        return f"animated transform (time samples on {motion.split(' ', 1)[1]})"
    if motion.startswith("skinned "):
        return f"skinned by {motion.split(' ', 1)[1]} ({len(item.skinning.joints)} joints)"
    if motion == "points":
        return "time-sampled points"
    return "marked dynamic"


class _Geometry(NamedTuple):
    """The scene's geometry as the stage keys see it, hashed once per plan: ``dynamic`` and
    ``static`` mesh indices, each static mesh's hash, the static scene's key, each dynamic or
    instanced mesh's hash in its own frame (one hash per prototype), the static ``instanced``
    meshes (visibility in their prototype's frame, shared: docs/decisions/006-instancing.md),
    ``surround`` (the static meshes that are not instances: what the probe volume of the moving
    and instanced prims holds) with its key, and ``groups`` (prototype key -> mesh indices)."""

    dynamic: set
    static: tuple
    hashes: dict
    scene_key: str
    local_hashes: dict
    instanced: frozenset = frozenset()
    surround: tuple = ()
    surround_key: str = ""
    groups: dict = {}
    crowded: int = 0


def instance_groups(scene) -> dict:
    """``{prototype key: [mesh indices]}`` of the instanced meshes (``SceneMesh.prototype``)."""
    groups = {}
    for i, item in enumerate(scene.meshes):
        if item.prototype:
            groups.setdefault(item.prototype, []).append(i)
    return groups


def _geometry(scene, dynamic: set) -> _Geometry:
    static = tuple(i for i in range(len(scene.meshes)) if i not in dynamic)
    hashes = {i: hash_mesh(scene.meshes[i].mesh) for i in static}
    scene_key = stage_key("visibility", {"meshes": [hashes[i] for i in static]}, {})  # occluders of every mesh
    groups = instance_groups(scene)
    instanced = frozenset(i for members in groups.values() for i in members if i not in dynamic)
    local, by_prototype = {}, {}
    for i in sorted(set(dynamic) | instanced):
        prototype = scene.meshes[i].prototype
        if prototype and getattr(scene.meshes[i], "skinning", None) is None:
            # Every instance of a prototype has the same own-frame mesh: hashed once.
            if prototype not in by_prototype:
                by_prototype[prototype] = _local_hash(scene.meshes[i])
            local[i] = by_prototype[prototype]
        else:
            local[i] = _local_hash(scene.meshes[i])
    surround = tuple(i for i in static if i not in instanced)
    surround_key = (scene_key if not instanced else
                    stage_key("visibility", {"meshes": [hashes[i] for i in surround]}, {}))
    small = sum(1 for i in surround if scene.meshes[i].mesh.vertex_count <= SMALL_MESH_VERTICES)
    return _Geometry(dynamic, static, hashes, scene_key, local, instanced, surround, surround_key, groups,
                     small if small >= CROWD_MESHES else 0)


def _shared_by(scene, geo: _Geometry, index: int) -> str:
    """``"; shared by the N instances of prototype P"`` for an instanced mesh, else ``""``."""
    prototype = scene.meshes[index].prototype
    members = geo.groups.get(prototype, ()) if prototype else ()
    if len(members) < 2:
        return ""
    return f"; baked once, shared by the {len(members)} instances of prototype {prototype}"


def _visibility_stages(scene, options: BakeOptions, geo: _Geometry) -> list:
    """One SSDF stage per mesh; with ``--visibility volume`` every static mesh shares one probe
    grid (the same key, so it runs once). Static meshes are occluded by the static meshes; a
    dynamic mesh by itself, in its local frame; an instance by its prototype alone, in the
    prototype's frame (one key for every instance, so it runs once)."""
    dynamic, static, geometry, scene_geometry = geo.dynamic, geo.static, geo.hashes, geo.scene_key
    stages = []
    for index, item in enumerate(scene.meshes):
        name = f"visibility:{item.path}"
        if options.visibility == "none":
            stages.append(Stage(name, "visibility", "skip", "visibility disabled (--visibility none)", None,
                                None, [item.path], index=index))
            continue
        if index in dynamic and getattr(item, "skinning", None) is not None:
            stages.append(Stage(name, "visibility", "skip",
                                f"dynamic, {motion_of(item)}: the mesh deforms, so no self-occlusion baked "
                                f"in one pose holds; it reads the static scene's volume and the other prims' "
                                f"spheres", None, None, [item.path], index=index, space="local"))
            continue
        if index in dynamic or index in geo.instanced:
            stages.append(_local_stage(scene, options, geo, index))
            continue
        if options.visibility == "volume":
            params, index_key = options.ssdf("volume"), 0
            inputs = {"scene": scene_geometry}
        else:
            domain = auto_domain(item.mesh) if options.visibility == "auto" else options.visibility
            params, index_key = options.ssdf(domain), index
            if geo.crowded and domain == "texel" and options.lightmap_size is None \
                    and item.mesh.vertex_count <= SMALL_MESH_VERTICES:
                params = dataclasses.replace(params, lightmap_size=CROWD_LIGHTMAP,
                                             stored_resolution=min(CROWD_STORED, params.resolution))
            inputs = {"target": geometry[index], "scene": scene_geometry}
        if dynamic:
            index_key = static.index(index) if options.visibility != "volume" else 0
        key = stage_key("visibility", inputs, dict(params.key_params(), index=index_key))
        why = (f" (auto: {item.mesh.vertex_count} vertices, texel at most {AUTO_TEXEL_VERTICES})"
               if options.visibility == "auto" else "")
        if params.lightmap_size == CROWD_LIGHTMAP and options.lightmap_size is None:
            why += (f"; one of {geo.crowded} small meshes (at most {SMALL_MESH_VERTICES} vertices): "
                    f"a {CROWD_LIGHTMAP}^2 lightmap of {params.stored}^2 tiles")
        crowd = params.lightmap_size == CROWD_LIGHTMAP and options.lightmap_size is None
        stages.append(Stage(name, "visibility", "bake",
                            f"{params.domain} SSDF, {params.resolution}^2 per sample{why}", key,
                            params, [item.path], index=index, occluders=static, packed=crowd))
    return stages


def _local_stage(scene, options: BakeOptions, geo: _Geometry, index: int) -> Stage:
    """The own-frame SSDF stage of a dynamic or instanced mesh: its self-occlusion, keyed by its
    own-frame mesh only (so every instance of a prototype has the same key and one bake)."""
    item = scene.meshes[index]
    domain = "vertex" if options.visibility == "volume" else (
        auto_domain(item.mesh) if options.visibility == "auto" else options.visibility)
    params = options.ssdf(domain)
    key = stage_key("visibility", {"target": geo.local_hashes[index], "space": "local"},
                    dict(params.key_params(), index=0))
    if index in geo.dynamic:
        why = f"dynamic, {motion_of(item)}: self-occlusion, {domain} SSDF in the prim's local frame"
    else:
        why = (f"instance of {item.prototype}: self-occlusion, {domain} SSDF in the prototype's frame; "
               f"the rest of the scene from the scene's probe volume")
    return Stage(f"visibility:{item.path}", "visibility", "bake",
                 f"{why}, {params.resolution}^2 per sample{_shared_by(scene, geo, index)}", key, params,
                 [item.path], index=index, occluders=(index,), space="local",
                 prototype=item.prototype)


#: The stage of the static scene's probe volume that dynamic prims read (decision 091).
SCENE_VOLUME = "visibility:scene-volume"


def _scene_volume_stages(scene, options: BakeOptions, geo: _Geometry) -> list:
    """A probe-volume SSDF of the static meshes when something moves or is instanced: a moving
    prim or an instance reads its occlusion by the rest of the scene there (the static meshes
    that are not instances; the grid is the one ``--visibility volume`` bakes, so the two share a
    key when nothing is instanced)."""
    readers = sorted(set(geo.dynamic) | geo.instanced)
    if not readers or options.visibility == "none":
        return []
    targets = [scene.meshes[i].path for i in readers]
    surround = geo.surround
    if not surround:
        return [Stage(SCENE_VOLUME, "visibility", "skip", "no static mesh: nothing static occludes the moving prims",
                      None, None, targets)]
    params = options.ssdf("volume")
    box = scene_volume_box(scene, surround, readers)
    key = stage_key("visibility", {"scene": geo.surround_key, "box": box.tolist()}, dict(params.key_params(), index=0))
    who = " and ".join(w for w, n in (("dynamic prims", geo.dynamic), (f"{len(geo.instanced)} instances", geo.instanced))
                       if n)
    return [Stage(SCENE_VOLUME, "visibility", "bake",
                  f"{who} read the static scene's occlusion from a probe volume, "
                  f"{params.resolution}^2 per probe", key, params, targets, index=surround[0], occluders=surround,
                  box=box)]


def scene_volume_box(scene, static, dynamic):
    """The static scene's probe volume box ``(2, 3)``: the static meshes' bounds and where the
    dynamic ones go (their sweep over the animation, else their bounds as read), snapped outward
    to 1/16 of the static meshes' largest extent (a step the motion cannot change), so edits of
    the motion that stay inside a step keep the key (and the bake). Every axis spans at least
    that step: a flat floor still gets a volume above it."""
    import numpy as np

    boxes = [np.stack([scene.meshes[i].mesh.positions.min(0), scene.meshes[i].mesh.positions.max(0)])
             for i in static]
    step = max(float(np.max(np.max([b[1] for b in boxes], axis=0) - np.min([b[0] for b in boxes], axis=0))),
               1e-6) / 16.0
    for i in dynamic:
        item = scene.meshes[i]
        sweep = getattr(item, "sweep", None)
        boxes.append(sweep if sweep is not None else np.stack([item.mesh.positions.min(0), item.mesh.positions.max(0)]))
    lo = np.min([b[0] for b in boxes], axis=0)
    hi = np.max([b[1] for b in boxes], axis=0)
    lo, hi = np.floor(lo / step) * step, np.ceil(hi / step) * step
    hi = np.maximum(hi, lo + step)
    return np.round(np.stack([lo, hi]), 9)


def _occluder_stages(scene, options: BakeOptions, geo: _Geometry) -> list:
    """A sphere set per dynamic mesh, fitted in its local frame; one skip line when nothing moves."""
    if not geo.dynamic:
        return [Stage("occluders", "occluders", "skip",
                      "nothing moves: no prim is dynamic (sgbake:dynamic = true, or --dynamic PRIM)",
                      None, None, [])]
    params = options.occluders()
    stages = []
    for index in sorted(geo.dynamic):
        item = scene.meshes[index]
        key = stage_key("occluders", {"mesh": geo.local_hashes[index]}, params.key_params())
        stages.append(Stage(f"occluders:{item.path}", "occluders", "bake",
                            f"dynamic, {motion_of(item)}: {params.count} spheres ({params.method}) in the prim's "
                            + ("bind pose, each following a joint" if getattr(item, "skinning", None) is not None
                               else "local frame") + _shared_by(scene, geo, index),
                            key, params, [item.path], index=index, prototype=item.prototype))
    return stages


def _mark_cached(plan: Plan, cache, occlusion, no_cache: bool):
    """Mark cached stages, and decide (with the occlusion test) which meshes need no SSDF. Stages
    that share a key (every instance of a prototype) are looked up, verified and tested once."""
    hits, occluded = {}, {}
    for stage in plan.stages:
        if stage.action != "bake":
            continue
        if stage.key not in hits:
            hit = cache.lookup(stage.key) if (cache is not None and not no_cache) else None
            hits[stage.key] = ("damaged" if hit is not None and (hit.get("files") or hit.get("atlas"))
                               and not cache.verify(stage.key) else hit)
        hit = hits[stage.key]
        if hit == "damaged":
            # Its files changed since they were committed (a published asset is a hard link to
            # the entry, so an asset written into in place changes the entry): bake it again
            # (the bake discards the entry first: sgbake.scene.bake._prepare_cache).
            stage.reason = f"cache entry {stage.key[:12]} damaged (its files changed), baked again; {stage.reason}"
        elif hit is not None:
            stage.action = "cached"
            stage.reason = f"unchanged since a previous bake ({stage.key[:12]}); {stage.reason}"
            if stage.kind == "visibility" and hit.get("domain") == "none":
                stage.action = "skip"
                stage.params = dataclasses.replace(stage.params, domain="none")
                stage.reason = f"{hit.get('reason', 'unoccluded')} (decided by a previous bake)"
    for stage in plan.stages:
        if stage.kind == "visibility" and stage.action == "bake" and stage.params.domain != "volume":
            if occlusion is None:
                occlusion = _SharedOcclusionTest()
            if stage.key not in occluded:
                occluded[stage.key] = bool(occlusion(*stage_meshes(plan.scene, stage)))
            if not occluded[stage.key]:
                # The bake records the decision in the cache (no files), so the next plan of the
                # same geometry casts no rays.
                stage.action = "skip"
                stage.params = dataclasses.replace(stage.params, domain="none")
                shared = stage.reason[stage.reason.find("; baked once"):] if "; baked once" in stage.reason else ""
                stage.reason = UNOCCLUDED + (f" (the prototype {stage.prototype} alone, in its own frame; "
                                             f"the rest of the scene from the probe volume){shared}"
                                             if stage.prototype else "")


class _SharedOcclusionTest:
    """:func:`sgbake.visibility.is_occluded_anywhere` with the occluder scene (cleaned meshes,
    Embree BVH) built once per set of meshes instead of once per call: the same answers, and a
    plan of N meshes builds one BVH instead of N (256 boxes: 256 builds of 257 meshes before)."""

    def __init__(self):
        self._scenes = {}

    def __call__(self, meshes, target: int) -> bool:
        # imported only when needed: Embree and numba cost a second
        from sgbake.scene.cluster import occluder_scene
        from sgbake.visibility import is_occluded_anywhere

        ids = tuple(id(m) for m in meshes)
        if ids not in self._scenes:
            # the process's shared scene: the small meshes' tasks that run here trace it too
            self._scenes[ids] = (occluder_scene(meshes), list(meshes))  # the list keeps the ids alive
        scene = self._scenes[ids][0]
        return is_occluded_anywhere(scene.cleaned, target, scene=scene.rays)


def _batch_small_meshes(plan: Plan):
    """Put the world-space vertex and texel stages of small meshes (at most
    :data:`SMALL_MESH_VERTICES` vertices) into tasks of :data:`BATCH_STAGES` stages, each task
    building the occluder scene once for all its meshes (one stage per mesh still: its own key
    and cache entry). Only where two or more such stages are to bake, except that a crowded
    scene's small texel stages (:func:`_packs`) always run as a task: their lightmaps are the
    regions of one shared atlas a task (:func:`sgbake.scene.tasks.run_visibility_atlas`; one
    region when a single one is left to bake), batched apart from the other small stages."""
    small = [s for s in plan.stages if s.kind == "visibility" and s.action == "bake" and s.space == "world"
             and s.params.domain in ("vertex", "texel") and plan.scene.meshes[s.index].mesh.vertex_count
             <= SMALL_MESH_VERTICES]
    batched = {id(s) for s in small}
    for stage in plan.stages:
        if stage.packed and (id(stage) not in batched or not _packs(stage)):
            stage.packed = False  # cached or skipped: nothing to pack
    seen = {}
    for stage in small:
        seen.setdefault(stage.key, stage)
    unique = list(seen.values())
    packed = [s for s in unique if s.packed]
    rest = [s for s in unique if not s.packed] if len(unique) >= 2 else []
    groups = [packed[k:k + BATCH_STAGES] for k in range(0, len(packed), BATCH_STAGES)]
    groups += [rest[k:k + BATCH_STAGES] for k in range(0, len(rest), BATCH_STAGES)]
    for number, group in enumerate(groups):
        for stage in group:
            stage.batch = number
    for stage in small:
        first = seen[stage.key]
        if first.batch is None:
            continue
        stage.batch, stage.packed = first.batch, first.packed
        stage.reason += f"; one task with the other small meshes ({len(unique)} in {len(groups)} task(s))"
        if stage.packed:
            stage.reason += (f", its lightmap a {stage.params.lightmap_size}^2 region of the task's shared "
                             f"lightmap atlas")


def _packs(stage) -> bool:
    """Whether a small mesh's stage packs into a shared atlas: a crowded scene's texel stage at
    the crowd's lightmap (:data:`CROWD_LIGHTMAP`, :data:`CROWD_STORED`); a scene of a few props
    and a lightmap size given on the command line keep one asset per mesh."""
    return stage.params.domain == "texel" and stage.packed


def stage_meshes(scene, stage):
    """``(meshes, target)``: the meshes a visibility stage traces (its occluders, in the frame of
    its ``space``) and the index of the sampled mesh among them."""
    if stage.space == "local":
        return [local_mesh(scene.meshes[stage.index])], 0
    chosen = stage.occluders if stage.occluders is not None else tuple(range(len(scene.meshes)))
    return [scene.meshes[i].mesh for i in chosen], (0 if stage.params.domain == "volume" else chosen.index(stage.index))
