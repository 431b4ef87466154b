"""The bake plan: which stages a scene needs, which it skips and why, and each stage's cache key.

Rules (DESIGN.md, "Skip what a scene does not need"):

* **lighting**: the SG lobe fit always runs when the scene has a DomeLight (diffuse shading uses
  the lobes); the lobe count follows ``max_error`` unless ``lobes`` is fixed.
* **prefiltered**: the chain is baked only when some material is specular; it spans only the
  sharpness the scene's roughness values need (:func:`chain_sharpness`). It is a stage of its own,
  so a roughness change that moves the chain never re-runs the lobe fit.
* **brdf**: one lobe table per distinct model among the specular materials; none when no material
  is specular. A table spans every roughness in [0, 1] at every view angle, so a material's
  roughness is not among its inputs: changing a roughness never re-fits a table.
* **visibility**: one stage per mesh; a mesh that nothing occludes (no ray from any sample point
  above its horizon hits the scene) gets domain ``none`` and no file.

Every stage has a key (:func:`sgbake.scene.cache.stage_key`) over exactly the inputs it reads, so
a change re-runs only the stages that depend on it.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from sgbake.errors import UsageError, check_range
from sgbake.scene.cache import hash_file, hash_mesh, stage_key

#: Cosine lobe used by the product with the warped BRDF lobe (Wang et al. 2009): its sharpness
#: bounds how much the product's sharpness can fall below the warped lobe's.
COSINE_SHARPNESS = 2.133

#: The runtime clamps n.v below at this value before warping (BakingLab's max(n.v, 0.1)): at
#: grazing view the warp eta / (4 n.v) grows without bound and a sharper lobe than eta/0.4 buys
#: no visible accuracy while the prefiltered lookup would leave the chain.
NDOTV_MIN = 0.1

#: Factor by which the J fitted lobes of a BRDF table may be sharper or broader than the single
#: NDF lobe 2/alpha^2; chosen wide (measured fits of 3 lobes to GGX spread their sharpness over
#: about 3x either side), so that no lookup falls off the chain.
LOBE_SPREAD = 4.0

#: Chain levels are taken from this ladder of sharpness values (powers of 4): a small roughness
#: change keeps the same levels, so it re-runs nothing; the runtime interpolates in log(eta)
#: between neighbours a factor of 4 apart.
LADDER = tuple(4.0 ** k for k in range(-1, 11))  # 0.25 .. 1048576; 4^k needs a 2^(k+2) face

VISIBILITY_DOMAINS = ("auto", "vertex", "texel", "volume", "none")

#: ``--visibility auto``: a mesh of at most this many vertices is sampled in a lightmap (texel
#: domain), a denser one at its vertices. A low-poly mesh's vertices are too far apart to carry
#: its shadows (the vertex domain interpolates the signed distances across each triangle). On
#: the bundled examples, interior-pixel diffuse error against the Monte Carlo reference (render
#: benchmark; the texel R 16 column from its `_example_rows` with that bake), old defaults (vertex, R 16) -> texel at
#: R 16 / texel at R 32 (the new defaults): ``diffuse`` (a 2,048-triangle ground under a sun)
#: 8.7 -> 5.0 / 3.1 %, ``studio`` 1.6 -> 1.4 / 0.8 %, ``spheres`` 2.8 -> 3.0 / 2.0 %, bakes
#: within about 2 s of the old defaults' (14-19 s). Above this size xatlas's unwrap
#: (superlinear, single-threaded: a 5 k-triangle texel bake takes about 2 s here, 50 k 9 s)
#: costs more than the vertex domain's whole bake, and the vertices are dense enough to sample by.
AUTO_TEXEL_VERTICES = 10_000

#: ``sgbake bake``'s ray map side per sample (``--ssdf-resolution``; ``sgbake ssdf`` keeps R 32).
#: Sun shadows want fine ray maps: the examples' interior-pixel diffuse error against the Monte
#: Carlo reference (128 x 96, 256 spp, noise-corrected; texel domain at the default lightmap size)
#: at R 32 / 48 / 64 is diffuse 3.10 / 2.55 / 2.71 %, spheres 2.02 / 1.38 / 1.68 %, studio 0.78 /
#: 0.54 / 0.47 % (the gold torus's glossy error 7.35 / 7.28 / 7.26 %), while the spheres
#: example's whole bake took 23.6 s at R 32 and 24.4 s at R 48 (the other stages dominate). The
#: stored map stays Rs 16 (``sgbake.visibility.bake_visibility``), so the GPU bytes do not change.
#: Finer lightmaps did not help: 128 and 256 texels a side gave 3.27 and 3.85 % on ``diffuse``.
DEFAULT_SSDF_RESOLUTION = 48

#: ``sgbake bake``'s BRDF lobes per LUT texel (``--brdf-lobes``; ``sgbake brdf`` keeps J = 3).
#: The studio example's gold torus (GGX roughness 0.3; GL image against two 4096-spp references,
#: interior pixels; bent lookup and three-level P of docs/runtime.md; fit without the worst-case
#: term): J = 3 / 4 gave 6.59 / 4.57 % (with the fit's default worst-case weight 1, J = 4: 4.68 %).
#: The 32 x 32 table builds in 6.6 s (J = 3) and 7.5-11.4 s (J = 4) with two workers here, its
#: texture is a third wider, and the shader reads one more lobe's chain and SSDF.
DEFAULT_BRDF_LOBES = 4


def auto_domain(mesh) -> str:
    """The domain ``--visibility auto`` picks for ``mesh`` (:data:`AUTO_TEXEL_VERTICES`)."""
    return "texel" if mesh.vertex_count <= AUTO_TEXEL_VERTICES else "vertex"

UNOCCLUDED = "unoccluded: nothing blocks any direction above the mesh's horizon, no SSDF"


def ndf_sharpness(roughness):
    """Sharpness of the GGX NDF as one SG: ``2 / alpha^2`` with ``alpha = roughness^2``
    (BakingLab after Wang et al. 2009; REFERENCES.md). Roughness is clamped below at 0.01
    (alpha = 1e-4) because UsdPreviewSurface allows 0, where the lobe is a delta."""
    r = np.maximum(np.asarray(roughness, np.float64), 0.01)
    alpha = r * r
    return 2.0 / (alpha * alpha)


def level_sharpness_for_size(size: int) -> float:
    """The sharpest lobe a cube face of ``size`` texels resolves: ``(size / 4)^2``, two texels per
    lobe width (the rule of :func:`sgbake.lighting.prefilter.default_level_sharpness`)."""
    return (size / 4.0) ** 2


def chain_sharpness(roughness_values, max_base_size: int = 256):
    """Level sharpness and base size of the prefiltered chain the given roughness values need.

    The rule: the runtime looks up the product of the warped NDF lobe, of sharpness
    ``eta_w = eta_ndf / (4 n.v)`` with ``n.v`` in ``[NDOTV_MIN, 1]``, and the cosine lobe; that
    product's sharpness lies in ``[eta_w - COSINE_SHARPNESS, eta_w + COSINE_SHARPNESS]``. With the
    fitted lobes up to ``LOBE_SPREAD`` sharper or broader than one NDF lobe, the chain must cover

    ``[min eta_ndf / 4 / LOBE_SPREAD - COSINE_SHARPNESS, max eta_ndf / (4 NDOTV_MIN) * LOBE_SPREAD + COSINE_SHARPNESS]``

    widened outwards to rungs of :data:`LADDER` and clipped to ``[LADDER[0], (max_base_size/4)^2]``
    (sharper lobes than the finest face resolves read the same texels). Levels run from the
    sharpest down (the lighting stage's mip order: level ``m`` is ``base >> m`` texels wide) and
    the base size is the smallest that resolves the sharpest level, ``4 sqrt(eta_0)``: a scene of
    rough materials gets a small chain.

    Parameters
    ----------
    roughness_values : sequence of float
        Perceptual roughness of every specular material; empty gives no chain.
    max_base_size : int
        Largest first-level face size (a power of two).

    Returns
    -------
    sharpness : list of float
        Decreasing level sharpness (rungs of :data:`LADDER`); empty when nothing is specular.
    base_size : int
        Face size of level 0 (0 when there is no chain).
    """
    values = np.asarray(list(roughness_values), np.float64)
    if values.size == 0:
        return [], 0
    eta = ndf_sharpness(values)
    lo = eta.min() / 4.0 / LOBE_SPREAD - COSINE_SHARPNESS
    hi = eta.max() / (4.0 * NDOTV_MIN) * LOBE_SPREAD + COSINE_SHARPNESS
    rungs = np.asarray(LADDER)
    cap = rungs[rungs <= level_sharpness_for_size(max_base_size) * (1 + 1e-12)].max()
    lo = min(max(lo, rungs[0]), cap)
    hi = min(max(hi, lo), cap)
    first = rungs[rungs <= lo * (1 + 1e-12)].max()
    last = rungs[rungs >= hi * (1 - 1e-12)].min()
    levels = [float(r) for r in rungs[::-1] if first <= r <= last]
    base = int(round(4.0 * math.sqrt(levels[0])))
    return levels, base


@dataclasses.dataclass
class BakeOptions:
    """Parameters of a bake (the ``sgbake bake`` options)."""

    lobes: int | None = None
    max_error: float = 0.05
    base_size: int = 256  # the largest first-level face; chain_sharpness picks the size it needs
    sanitize: bool = False
    brdf_lobes: int = DEFAULT_BRDF_LOBES
    brdf_resolution: tuple = (32, 32)
    visibility: str = "auto"
    ssdf_resolution: int = DEFAULT_SSDF_RESOLUTION
    lightmap_size: int | None = None  # texel domain; None: sgbake.visibility.texel's default
    force: bool = False

    def check(self):
        if self.lobes is not None:
            check_range("--lobes", self.lobes, 1, 1024, integer=True)
        check_range("--max-error", self.max_error, 1e-4, 1.0)
        check_range("--base-size", self.base_size, 8, 8192, integer=True)
        if self.base_size & (self.base_size - 1):
            raise UsageError(f"--base-size must be a power of two, got {self.base_size}")
        check_range("--brdf-lobes", self.brdf_lobes, 1, 16, integer=True)
        for r in self.brdf_resolution:
            check_range("--brdf-resolution", r, 4, 1024, integer=True)
        if self.visibility not in VISIBILITY_DOMAINS:
            raise UsageError(f"--visibility must be one of {', '.join(VISIBILITY_DOMAINS)}, "
                             f"got {self.visibility!r}")
        check_range("--ssdf-resolution", self.ssdf_resolution, 4, 256, integer=True)
        if self.lightmap_size is not None:
            check_range("--lightmap-size", self.lightmap_size, 4, 4096, integer=True)
        return self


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
    params : dict
        What the stage function receives.
    targets : list of str
        Prim paths that receive the stage's properties.
    """

    name: str
    kind: str
    action: str
    reason: str
    key: str | None = None
    params: dict = dataclasses.field(default_factory=dict)
    targets: list = dataclasses.field(default_factory=list)

    def to_json(self) -> dict:
        return {"name": self.name, "kind": self.kind, "action": self.action, "reason": self.reason,
                "key": self.key, "targets": self.targets}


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

    # -- lighting lobes, and the prefiltered chain (separate stages: a roughness change that
    #    moves the chain's range re-runs the chain only, never the lobe fit) -----------------
    chain, base = chain_sharpness([m.roughness for m in specular.values()], options.base_size)
    env_hash = hash_file(scene.dome.texture)
    rotate = round(float(scene.dome.rotation_y), 9)
    light_params = {"lobes": options.lobes, "max_error": None if options.lobes else options.max_error,
                    "rotate": rotate, "sanitize": bool(options.sanitize)}
    key = stage_key("lighting", {"environment": env_hash}, light_params)
    lobes_reason = (f"{options.lobes} lobes" if options.lobes else f"lobe count for max error {options.max_error:g}")
    stages.append(Stage("lighting", "lighting", "bake", f"{lobes_reason}; needed for diffuse and specular shading",
                        key, dict(light_params, env_path=str(scene.dome.texture)), [scene.dome.path]))
    if chain:
        rough = sorted(m.roughness for m in specular.values())
        chain_params = {"sharpness": chain, "base_size": base, "rotate": rotate, "sanitize": bool(options.sanitize)}
        stages.append(Stage("prefiltered", "prefiltered", "bake",
                            f"{len(specular)} specular material(s), roughness {rough[0]:.3g}..{rough[-1]:.3g}: "
                            f"{len(chain)} levels, sharpness {chain[-1]:g}..{chain[0]:g}, base {base}",
                            stage_key("prefiltered", {"environment": env_hash}, chain_params),
                            dict(chain_params, env_path=str(scene.dome.texture)), [scene.dome.path]))
    else:
        stages.append(Stage("prefiltered", "prefiltered", "skip", "no specular material in the scene",
                            None, {}, [scene.dome.path]))

    # -- brdf tables ----------------------------------------------------------------------
    models = {}
    for path, material in scene.materials.items():
        models.setdefault(brdf_model_of(material), []).append(path)
    for model, paths in sorted(models.items()):
        if model == "diffuse":
            continue
        params = {"model": model, "lobes": options.brdf_lobes,
                  "resolution": list(map(int, options.brdf_resolution))}
        stages.append(Stage(f"brdf:{model}", "brdf", "bake",
                            f"{len(paths)} specular material(s) use {model}", stage_key("brdf", {}, params),
                            params, sorted(paths)))
    diffuse_only = sorted(models.get("diffuse", []))
    if not specular:
        stages.append(Stage("brdf", "brdf", "skip", "no specular material in the scene: no BRDF lobe table",
                            None, {}, diffuse_only))

    # -- visibility -----------------------------------------------------------------------
    geometry = [hash_mesh(m.mesh) for m in scene.meshes]
    scene_geometry = stage_key("visibility", {"meshes": geometry}, {})  # occluders of every mesh
    for index, item in enumerate(scene.meshes):
        if options.visibility == "none":
            stages.append(Stage(f"visibility:{item.path}", "visibility", "skip",
                                "visibility disabled (--visibility none)", None, {}, [item.path]))
            continue
        if options.visibility == "volume":
            # One probe grid covers the whole scene: every mesh shares the same stage (same key).
            params = {"domain": "volume", "resolution": options.ssdf_resolution, "index": 0}
            inputs = {"scene": scene_geometry}
        else:
            domain = auto_domain(item.mesh) if options.visibility == "auto" else options.visibility
            params = {"domain": domain, "resolution": options.ssdf_resolution, "index": index}
            if domain == "texel" and options.lightmap_size is not None:
                params["lightmap_size"] = int(options.lightmap_size)
            inputs = {"target": geometry[index], "scene": scene_geometry}
        key = stage_key("visibility", inputs, params)
        why = (f" (auto: {item.mesh.vertex_count} vertices, texel at most {AUTO_TEXEL_VERTICES})"
               if options.visibility == "auto" else "")
        stages.append(Stage(f"visibility:{item.path}", "visibility", "bake",
                            f"{params['domain']} SSDF, {options.ssdf_resolution}^2 per sample{why}", key,
                            params, [item.path]))

    plan = Plan(stages, scene, options)
    _mark_cached(plan, cache, occlusion, force=options.force)
    if unbound:
        plan.unbound = unbound
    return plan


def _mark_cached(plan: Plan, cache, occlusion, force: bool):
    """Mark cached stages, and decide (with the occlusion test) which meshes need no SSDF."""
    for stage in plan.stages:
        if stage.action != "bake":
            continue
        hit = cache.lookup(stage.key) if (cache is not None and not force) else None
        if hit is not None:
            stage.action = "cached"
            stage.reason = f"unchanged since a previous bake ({stage.key[:12]}); {stage.reason}"
            if stage.kind == "visibility" and hit.get("domain") == "none":
                stage.action = "skip"
                stage.params = dict(stage.params, domain="none")
                stage.reason = f"{hit.get('reason', 'unoccluded')} (decided by a previous bake)"
    meshes = [m.mesh for m in plan.scene.meshes]
    for stage in plan.stages:
        if stage.kind == "visibility" and stage.action == "bake" and stage.params["domain"] != "volume":
            if occlusion is None:  # imported only when needed: Embree and numba cost a second
                from sgbake.visibility import is_occluded_anywhere as occlusion
            if not occlusion(meshes, stage.params["index"]):
                # The bake records the decision in the cache (no files), so the next plan of the
                # same geometry casts no rays.
                stage.action = "skip"
                stage.params = dict(stage.params, domain="none")
                stage.reason = UNOCCLUDED
