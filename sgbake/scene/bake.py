"""``sgbake bake``: read a scene, plan, run the stages that are not cached, publish, write the layer.

Safe writes (the order matters):

1. every stage computes into a temporary folder of the cache and renames it into place;
2. its files are hard-linked into ``DIR/assets/`` (one copy on disk: the asset is the cache
   file) under names that carry the stage key, each through a temporary name and a rename, so an
   asset a previous layer points to is never overwritten or written into;
3. the layer ``DIR/<scene>.sgbake.usda`` is written to a temporary name and renamed: the switch
   from the previous bake to this one is this single rename;
4. only then are assets that no layer in DIR refers to any more removed.

A bake killed at any moment therefore leaves either the previous layer with all its assets or the
new layer with all its assets, and a rerun finds every completed stage in the cache. The folder is
locked for the whole bake (:mod:`sgbake.scene.lock`).
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import time
from pathlib import Path

from sgbake.errors import EnvironmentError_, InputError
from sgbake.scene.cache import Cache, combine_keys, publish_file, stage_key
from sgbake.scene.lock import bake_lock
from sgbake.scene.plan import SCENE_VOLUME, BakeOptions, brdf_model_of, make_plan
from sgbake.scene.read import read_scene
from sgbake.scene import integrity, tasks
from sgbake.usd.assets import check_image  # through Ar: a usdz member is checked as a file is

ASSETS = "assets"
CACHE = ".sgbake-cache"


def layer_path_for(scene_path, out_dir) -> Path:
    """``DIR/<scene stem>.sgbake.usda``."""
    stem = Path(scene_path).name.split(".")[0]
    return Path(out_dir) / f"{stem}.sgbake.usda"


def dome_input_hash(plan) -> str:
    """The DomeLight's ``sgbake:inputHash``: its lobe stage and (when baked) its chain stage."""
    return combine_keys(plan.by_name("lighting").key, plan.by_name("prefiltered").key)


def mesh_input_hash(plan, prim_path: str):
    """A mesh's ``sgbake:inputHash``: its visibility stage's key, combined, when the mesh is
    dynamic, with its occluder stage's and the static scene volume's keys (one hash per prim
    covers all three); an instance's combines its prototype's SSDF stage with the volume."""
    stage = plan.by_name(f"visibility:{prim_path}")
    key = stage.key
    try:
        occluders = plan.by_name(f"occluders:{prim_path}").key
    except KeyError:
        if not stage.prototype or stage.space != "local":
            return key
        occluders = None  # an instance: its prototype's SSDF and the scene's volume
    try:
        volume = plan.by_name(SCENE_VOLUME).key
    except KeyError:
        volume = None
    return combine_keys(key, occluders, volume)


def diffuse_material_key() -> str:
    """The ``sgbake:inputHash`` of a diffuse material: it depends on nothing but the versions."""
    return stage_key("brdf", {}, {"model": "diffuse"})


@dataclasses.dataclass
class BakeReport:
    plan: object
    layer: Path | None
    outputs: list
    ran: list
    timings: dict
    executor: str = ""
    #: seconds each stage that ran took where it ran (a worker's clock: queueing not counted)
    stage_timings: dict = dataclasses.field(default_factory=dict)

    def summary(self) -> dict:
        stages = self.plan.to_json()
        return {"layer": None if self.layer is None else str(self.layer), "stages": stages,
                "ran": self.ran, "executor": self.executor,
                "baked": sum(s["action"] == "bake" for s in stages),
                "cached": sum(s["action"] == "cached" for s in stages),
                "skipped": sum(s["action"] == "skip" for s in stages),
                "stage_timings": dict(self.stage_timings),
                "cache_hits": [s["name"] for s in stages if s["action"] == "cached"]}


def _asset_folder(stage) -> str:
    """``<label>-<key16>``: one folder per stage result, so files keep the names their headers
    use for each other and a changed input never overwrites an asset a previous layer names."""
    if stage.name == SCENE_VOLUME:
        label = "ssdf-scene-volume"
    elif stage.kind == "visibility" and stage.prototype:  # one folder for every instance
        label = "ssdf-prototype-" + "".join(c if c.isalnum() else "_" for c in stage.prototype.strip("/"))[:48]
    elif stage.kind == "visibility":
        label = "ssdf-" + stage.targets[0].strip("/").replace("/", "_")
    else:
        label = stage.name.replace(":", "-")
    return f"{label}-{stage.key[:16]}"


def _publish(cache: Cache, stage, result, assets: Path) -> dict:
    """Publish a stage's cached files into ``assets/<folder>/`` (:func:`sgbake.scene.cache.publish_file`:
    hard links, each put in place by a rename; files already linked are left); returns
    ``{file name: published path}``."""
    published = {}
    folder, entry, files = assets / _asset_folder(stage), cache.entry(stage.key), result.get("files", [])
    if result.get("atlas"):  # a region of a lightmap atlas shared by several meshes: published once
        atlas = cache.lookup(result["atlas"])
        if atlas is None:
            raise InputError(f"the lightmap atlas {result['atlas'][:12]} of stage {stage.key[:12]} has no cache "
                             "entry after the bake", cache.root)
        folder, entry, files = assets / f"ssdf-atlas-{result['atlas'][:16]}", cache.entry(result["atlas"]), atlas["files"]
    for filename in files:
        # A hard link to the cache file (one copy on disk); the planner verifies every cache
        # entry it reuses, so an asset damaged in place (and with it the entry) is baked again.
        publish_file(entry / filename, folder / filename)
        published[filename] = folder / filename
    return published


def _distribute_samples(stage, mesh) -> bool:
    """Split this visibility stage's samples into chunks across the executor? Probe grids always
    (their size is known only inside the stage; small grids stay one chunk), vertex bakes of meshes
    with more than ``CHUNK_SAMPLES`` vertices; texel atlases run as one task per mesh."""
    from sgbake.visibility import CHUNK_SAMPLES

    domain = stage.params.domain
    if domain == "volume":
        return True
    return domain == "vertex" and len(mesh.positions) > CHUNK_SAMPLES


class _Timed:
    """A stage function that also returns the seconds it took, measured where it ran (a pool or
    cluster worker); picklable, and named as the function (Dask's task keys use the name)."""

    def __init__(self, fn):
        self.fn = fn
        self.__name__ = getattr(fn, "__name__", "task")

    def __call__(self, *args):
        t0 = time.perf_counter()
        return self.fn(*args), time.perf_counter() - t0


def _submit(plan, stage, cache: Cache, executor):
    """Submit one stage's task; None for a stage that runs elsewhere (chunked or batched)."""
    from sgbake.scene.plan import local_mesh, stage_meshes

    root = str(cache.root)
    if stage.kind == "lighting":
        return executor.submit(_Timed(tasks.run_lighting), stage.key, stage.params, stage.source, root)
    if stage.kind == "prefiltered":
        return executor.submit(_Timed(tasks.run_prefiltered), stage.key, stage.params, stage.source, root)
    if stage.kind == "brdf":
        return executor.submit(_Timed(tasks.run_brdf), stage.key, stage.params, root)
    if stage.kind == "visibility":
        meshes, target = stage_meshes(plan.scene, stage)
        return executor.submit(_Timed(tasks.run_visibility), stage.key, stage.params, target, meshes,
                               root, None, "unoccluded", stage.box)
    if stage.kind == "occluders":
        item = plan.scene.meshes[stage.index]
        return executor.submit(_Timed(tasks.run_occluders), stage.key, stage.params,
                               local_mesh(item), root, getattr(item, "skinning", None))
    return None


def _submit_batches(plan, batches: dict, cache: Cache, executor) -> dict:
    """One task per batch of small meshes' stages (:func:`sgbake.scene.tasks.run_visibility_batch`,
    one occluder scene for all); ``{future: [stage names]}``."""
    from sgbake.scene.plan import stage_meshes

    futures = {}
    for members in batches.values():
        meshes, _ = stage_meshes(plan.scene, members[0])
        jobs = [(s.key, s.params, stage_meshes(plan.scene, s)[1]) for s in members]
        run = tasks.run_visibility_atlas if members[0].packed else tasks.run_visibility_batch
        f = executor.submit(_Timed(run), jobs, meshes, str(cache.root))
        futures[f] = [s.name for s in members]
    return futures


def _run_stages(plan, cache: Cache, executor, progress, seconds=None):
    """Submit every stage to bake; return ``{stage name: result}`` and the names that ran.
    ``seconds`` (a dict) receives each stage's run time (a batch's time goes to each of its
    stages, divided evenly)."""
    seconds = {} if seconds is None else seconds
    from sgbake.scene.plan import stage_meshes

    futures, submitted, chunked, batches = {}, set(), [], {}
    # A cluster's workers are checked (the same sgbake, the shared storage) before any submission.
    executor.prepare(cache.root, [p for p in (getattr(plan.scene.dome, "texture", None),) if p])
    for stage in plan.stages:
        if stage.action != "bake" or stage.key in submitted:
            continue  # stages sharing a key (a volume shared by every mesh) run once
        submitted.add(stage.key)
        if stage.kind == "visibility" and stage.batch is not None:
            batches.setdefault(stage.batch, []).append(stage)
            continue
        if stage.kind == "visibility":
            meshes, target = stage_meshes(plan.scene, stage)
            if _distribute_samples(stage, meshes[target]):
                chunked.append(stage)  # run below, its sample chunks spread over the executor
                continue
        f = _submit(plan, stage, cache, executor)
        if f is not None:
            futures[f] = [stage.name]
    futures.update(_submit_batches(plan, batches, cache, executor))
    results = {}
    running = None  # the stage being awaited, for the error message of a cluster failure
    try:
        for stage in chunked:
            running = stage.name
            meshes, target = stage_meshes(plan.scene, stage)
            results[stage.name], seconds[stage.name] = _Timed(tasks.run_visibility)(
                stage.key, stage.params, target, meshes, str(cache.root),
                tasks.chunk_mapper(executor), "unoccluded", stage.box)
            if progress is not None:
                progress.update(1, item=stage.name)
        running = None
        for f in executor.as_completed(list(futures)):
            names = futures[f]
            running = names[0]
            out, took = f.result()
            for name, result in zip(names, out if isinstance(out, list) else [out]):
                running = name
                results[name], seconds[name] = result, took / len(names)
                key = result.get("key")
                if key and cache.lookup(key) is None:  # a worker wrote it where this machine cannot see
                    raise EnvironmentError_(f"stage {name} finished but its cache entry {key[:16]} is not in "
                                            f"{cache.root} on this machine: a cluster bake needs the cache folder on "
                                            f"storage every worker mounts at the same path (docs/cluster.md)")
                if progress is not None:
                    progress.update(1, item=name)
    except BaseException as exc:
        pending = sorted(n for names in futures.values() for n in names if n not in results)
        if running is None and pending:
            running = pending[0]
        executor.cancel(list(futures))
        # Complete cache entries, whoever collected them: what a rerun reuses.
        finished = sum(cache.lookup(key) is not None for key in submitted)
        failure = executor.explain(exc, running, pending, finished)
        if failure is not None:
            raise failure from None
        raise
    return results, sorted(results)


def bake_scene(scene_path, out_dir, options: BakeOptions | None = None, *, jobs: int = 1,
               scheduler: str | None = None, client=None, cache_dir=None, dry_run: bool = False,
               progress=None, occlusion=None, on_plan=None, scene=None, localize: bool = False) -> BakeReport:
    """Bake ``scene_path`` into ``out_dir``.

    Parameters
    ----------
    scene_path : path
        The input USD scene.
    out_dir : path
        Gets ``<scene>.sgbake.usda``, ``assets/`` and (unless ``cache_dir``) ``.sgbake-cache/``.
    options : BakeOptions
    jobs, scheduler, client
        Where stages run (:func:`sgbake.scene.tasks.make_executor`).
    dry_run, localize : bool
        Plan only: nothing is written, no stage runs. Sublayer a copy of the scene in
        ``out_dir/inputs/`` (:func:`sgbake.usd.relocate.localize`), so the folder moves on its own.
    progress : callable ``progress(total) -> reporter with update(n, item=None)``, optional
        ``total`` stages to run; ``item`` names the stage that just finished.
    occlusion : callable, optional
        Passed to :func:`sgbake.scene.plan.make_plan`.
    scene : sgbake.scene.read.Scene, optional
        The scene as read from ``scene_path`` (default: :func:`~sgbake.scene.read.read_scene` of
        it), for callers that hold it already or adjust the reader's result.

    Returns
    -------
    BakeReport
    """
    t0 = time.perf_counter()
    timings = {}
    options = (options or BakeOptions()).check()
    scene_path = Path(scene_path).resolve()
    out_dir = Path(out_dir).resolve()
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError("output exists and is not a folder", out_dir)
    scene = read_scene(scene_path) if scene is None else scene
    if scene.dome is not None and scene.dome.texture is not None:
        check_image(scene.dome.texture)  # a plan fails where the bake would: a file that is no image
    timings["read"] = time.perf_counter() - t0
    cache = Cache(Path(cache_dir).resolve() if cache_dir else out_dir / CACHE)
    layer = layer_path_for(scene_path, out_dir)
    if layer == scene_path:
        raise InputError("the output layer would overwrite the input scene; choose another -o", out_dir)

    if dry_run:
        t1 = time.perf_counter()
        try:
            plan = make_plan(scene, options, cache=cache, occlusion=occlusion)
        finally:
            _forget_scenes()
        timings["plan"] = time.perf_counter() - t1
        return BakeReport(plan, None, [], [], timings, "dry run")

    with bake_lock(out_dir):
        cache.clear_stale_temporaries()
        _clear_temporaries(out_dir)
        t1 = time.perf_counter()
        plan = make_plan(scene, options, cache=cache, occlusion=occlusion)
        timings["plan"] = time.perf_counter() - t1
        if on_plan is not None:  # before any stage runs: the CLI prints the plan here
            on_plan(plan)

        _prepare_cache(plan, cache, options)
        t2 = time.perf_counter()
        ran, stage_seconds, where = _execute(plan, cache, jobs, scheduler, client, progress)
        timings["stages"] = time.perf_counter() - t2
        t3 = time.perf_counter()
        outputs = _publish_layer(plan, cache, scene_path, out_dir, layer, localize)
        timings["publish"] = time.perf_counter() - t3
    timings["total"] = time.perf_counter() - t0
    return BakeReport(plan, layer, outputs, ran, timings, where, stage_seconds)


def _execute(plan, cache: Cache, jobs: int, scheduler, client, progress):
    """Run the plan's stages to bake on an executor (:func:`sgbake.scene.tasks.make_executor`):
    ``(stages run, seconds per stage, where they ran)``."""
    to_run = [s for s in plan.stages if s.action == "bake"]
    stage_seconds = {}
    if not to_run:
        _forget_scenes()  # the plan's occlusion scene (an executor's close drops it otherwise)
        return [], stage_seconds, "none needed"
    executor = tasks.make_executor(min(jobs, len(to_run)), scheduler, client)
    reporter = progress(len(to_run)) if progress else None
    try:
        _, ran = _run_stages(plan, cache, executor, reporter, stage_seconds)
    finally:
        executor.close()
    return ran, stage_seconds, executor.describe()


def _forget_scenes():
    """Drop the occluder scene the planner kept for the stages (:func:`sgbake.scene.cluster.occluder_scene`)."""
    from sgbake.scene.cluster import forget_scenes

    forget_scenes()


def _prepare_cache(plan, cache: Cache, options):
    """Before the stages run: discard the entries ``--no-cache`` recomputes and the damaged ones
    the plan bakes again, and record "no SSDF" decisions so the next plan of the same geometry
    casts no rays."""
    for stage in plan.stages:
        if stage.action == "bake" and stage.key and (options.no_cache or cache.lookup(stage.key) is not None):
            cache.discard(stage.key)
    for stage in plan.stages:
        if stage.kind == "visibility" and stage.action == "skip" and stage.key and cache.lookup(stage.key) is None:
            tasks.run_visibility(stage.key, stage.params, 0, [], str(cache.root), reason=stage.reason)


def _publish_layer(plan, cache: Cache, scene_path: Path, out_dir: Path, layer: Path, localize=False) -> list:
    """Publish every stage's files, write the layer (the one rename that switches bakes), then
    remove assets no layer names; returns the written paths."""
    from sgbake.usd import relocate
    from sgbake.usd.layer import write_baked_layer

    if localize:  # the scene and its files copied into DIR/inputs/, the layer sublayers the copy
        scene_path = relocate.localize(scene_path, out_dir)

    assets = out_dir / ASSETS
    overs, outputs = _overs(plan, cache, assets, layer)
    keys = {s.name: s.key for s in plan.stages if s.key}
    data = {"scene": os.path.relpath(scene_path, out_dir), "stages": json.dumps(keys, sort_keys=True),
            "options": json.dumps(plan.options.to_json(), sort_keys=True),
            integrity.KEY: integrity.digest_table(overs, layer)}  # checked by validate and render
    data["lighting"] = _lighting_record(plan, cache)
    from sgbake.export import export_layer  # KTX2 beside the named assets, manifest beside the layer
    from sgbake.export.manifest import manifest_path

    # The layer and its engine manifest cannot switch in one rename: the old manifest goes first,
    # so a bake killed in between leaves a layer without a manifest (valid, and a rerun writes
    # it), never a manifest of another version of the layer (which validate rejects).
    manifest_path(layer).unlink(missing_ok=True)
    write_baked_layer(layer, scene_path, overs, data, stage_metadata=_stage_metadata(scene_path))
    outputs.append(layer)

    outputs += export_layer(layer)
    _collect_garbage(out_dir, assets)
    relocate.collect_inputs(out_dir)
    return outputs


def _lighting_record(plan, cache: Cache) -> str:
    """The lobe fit's achieved errors and missed targets as JSON for the layer's data (read by
    ``sgbake validate``); each missed target is issued again as a warning, a cached fit's too."""
    from sgbake.errors import warn

    result = cache.lookup(plan.by_name("lighting").key) or {}
    for text in result.get("warnings", []):
        warn(text, plan.scene.dome.texture)
    return json.dumps({"lobes": len(result.get("sharpness", [])), "errors": result.get("errors", {}),
                       "warnings": result.get("warnings", []), "selection": result.get("selection")},
                      sort_keys=True)


def _overs(plan, cache: Cache, assets: Path, layer: Path):
    """The sgbake properties of every prim, publishing each stage's files on the way."""
    from sgbake.usd.layer import relative_asset

    overs, outputs = {}, []
    scene = plan.scene
    light = plan.by_name("lighting")
    result = cache.lookup(light.key)
    if result is None:
        raise InputError(f"lighting stage {light.key[:12]} has no cache entry after the bake", cache.root)
    chain = plan.by_name("prefiltered")
    dome = {"sgbake:inputHash": dome_input_hash(plan), "sgbake:lobes:axis": result["axis"],
            "sgbake:lobes:sharpness": result["sharpness"], "sgbake:lobes:amplitude": result["amplitude"],
            "sgbake:lobes:fitError": result.get("fit_error", -1.0)}
    if chain.key:
        result = cache.lookup(chain.key)
        if result is None:
            raise InputError(f"prefiltered stage {chain.key[:12]} has no cache entry after the bake", cache.root)
        files = _publish(cache, chain, result, assets)
        outputs += files.values()
        dome.update({"sgbake:prefiltered:file": relative_asset(files[result["file"]], layer),
                     "sgbake:prefiltered:sharpness": result["level_sharpness"],
                     "sgbake:prefiltered:layout": result.get("layout", "cube"),
                     "sgbake:prefiltered:baseSize": int(result.get("base_size", 0))})
    overs[scene.dome.path] = ("SgbakeEnvironmentAPI", dome)

    for path, material in scene.materials.items():
        model = brdf_model_of(material)
        if model == "diffuse":
            overs[path] = ("SgbakeBrdfAPI", {"sgbake:inputHash": diffuse_material_key(),
                                             "sgbake:brdf:model": "diffuse"})
            continue
        stage = plan.by_name(f"brdf:{model}")
        result = cache.lookup(stage.key)
        files = _publish(cache, stage, result, assets)
        outputs += files.values()
        overs[path] = ("SgbakeBrdfAPI", {"sgbake:inputHash": stage.key, "sgbake:brdf:model": model,
                                         "sgbake:brdf:file": relative_asset(files[result["file"]], layer),
                                         "sgbake:brdf:lobes": int(result["lobes"])})

    for item in scene.meshes:
        stage = plan.by_name(f"visibility:{item.path}")
        values = {"sgbake:visibility:domain": "none", "sgbake:visibility:reason": stage.reason}
        if stage.key:
            values["sgbake:inputHash"] = mesh_input_hash(plan, item.path)
            result = cache.lookup(stage.key)
            if result is not None and result.get("domain", "none") != "none":
                files = _publish(cache, stage, result, assets)
                outputs += files.values()
                values.update({"sgbake:visibility:domain": result["domain"],
                               "sgbake:visibility:file": relative_asset(files[result["file"]], layer),
                               "sgbake:visibility:resolution": int(result["resolution"]),
                               "sgbake:visibility:samples": int(result["samples"]),
                               "sgbake:visibility:reason": result.get("reason", "")})
                if result.get("samples_file"):
                    values["sgbake:visibility:samplesFile"] = relative_asset(files[result["samples_file"]], layer)
                if result.get("atlas"):
                    values["sgbake:visibility:region"] = int(result["region"])
        if stage.space == "local":
            values["sgbake:visibility:space"] = "local"
            values.update(_scene_volume_values(plan, cache, assets, layer, outputs))
        overs[item.path] = ("SgbakeVisibilityAPI", values)
        occluders = _occluder_values(plan, cache, item.path)
        if occluders is not None:
            values.pop("sgbake:inputHash", None)  # one hash per prim, of both stages
            occluders["sgbake:inputHash"] = mesh_input_hash(plan, item.path)
            overs[item.path] = [("SgbakeVisibilityAPI", values), ("SgbakeOccluderAPI", occluders)]
    return _instance_classes(plan, overs), [Path(p) for p in outputs]


def _instance_classes(plan, overs: dict):
    """``overs`` (an :class:`sgbake.usd.layer.Overs`) with the shared properties of every
    instance written where composition delivers them: USD composes nothing a layer authors below
    an instanceable prim, so the overs at an instance proxy's path reach no reader of the composed
    stage. Each top-level instance root inherits a class prim under
    :data:`~sgbake.usd.layer.INSTANCE_CLASSES` (one per USD prototype: instances with the same
    arcs keep sharing it) that carries its proxies' properties at their paths relative to the
    root; a PointInstancer instance's go on its prototype prim itself (a prim of the stage that
    nothing draws as it stands). The overs at the instance paths stay (the preview reads them).
    Every instance of a prototype has the same properties (one own-frame stage, one scene
    volume), so one class serves them all; where they differ (one instance moves with an animated
    ancestor, another does not) and for nested instances (a proxy's instance root is itself a
    proxy) the instances keep their overs only."""
    from sgbake.usd.layer import INSTANCE_CLASSES, Overs, open_stage

    out = Overs(overs)
    instanced = [item for item in plan.scene.meshes if item.prototype and item.path in overs]
    if not instanced:
        return out
    stage = open_stage(plan.scene.path)
    drawn = {item.path for item in plan.scene.meshes}
    entries, roots = {}, {}  # group (a class, or a PointInstancer prototype) -> {path: values}, roots
    for item in instanced:
        prim = stage.GetPrimAtPath(item.path)
        if prim and prim.IsInstanceProxy():
            root = prim.GetParent()
            while root and not root.IsInstance():
                root = root.GetParent()
            if not root or root.IsInstanceProxy():
                continue  # nested instancing: the class would have to be authored inside a prototype
            name = "".join(c if c.isalnum() else "_" for c in str(root.GetPrototype().GetPath()).strip("/"))
            group = f"{INSTANCE_CLASSES}/{name}"
            path = group + "/" + str(prim.GetPath().MakeRelativePath(root.GetPath()))
            roots.setdefault(group, set()).add(str(root.GetPath()))
        elif not prim:
            source = stage.GetPrimAtPath(item.prototype)  # a PointInstancer instance: its prototype prim
            if not source or source.IsInstanceProxy() or item.prototype in drawn:
                continue
            group = path = item.prototype
        else:
            continue
        entries.setdefault(group, {}).setdefault(path, []).append(overs[item.path])
    for group, paths in entries.items():
        # instances of one prototype whose values differ (one moves, another does not) share no
        # class: each keeps its overs at its own path only
        if any(len({repr(v) for v in values}) > 1 for values in paths.values()):
            continue
        out.update({path: values[0] for path, values in paths.items()})
        out.inherits.update({root: group for root in roots.get(group, ())})
    return out


def _scene_volume_values(plan, cache: Cache, assets: Path, layer: Path, outputs: list) -> dict:
    """A dynamic mesh's ``sceneFile`` / ``sceneSamplesFile``: the static scene's probe volume
    (published once; the copy skips files already in place)."""
    from sgbake.usd.layer import relative_asset

    try:
        stage = plan.by_name(SCENE_VOLUME)
    except KeyError:
        return {}
    result = cache.lookup(stage.key) if stage.key else None
    if result is None or result.get("domain", "none") == "none":
        return {}
    files = _publish(cache, stage, result, assets)
    outputs += [p for p in files.values() if p not in outputs]
    out = {"sgbake:visibility:sceneFile": relative_asset(files[result["file"]], layer)}
    if result.get("samples_file"):
        out["sgbake:visibility:sceneSamplesFile"] = relative_asset(files[result["samples_file"]], layer)
    return out


def _occluder_values(plan, cache: Cache, prim_path: str):
    """The SgbakeOccluderAPI properties of a dynamic mesh (None when the mesh is static)."""
    try:
        stage = plan.by_name(f"occluders:{prim_path}")
    except KeyError:
        return None
    result = cache.lookup(stage.key)
    if result is None:
        raise InputError(f"occluder stage {stage.key[:12]} has no cache entry after the bake", cache.root)
    spheres = result["spheres"]
    out = {"sgbake:occluder:spheres": spheres,
           "sgbake:occluder:count": len(spheres), "sgbake:occluder:method": result["method"],
           "sgbake:occluder:fitError": result["fit_error"], "sgbake:occluder:fitErrorP95": result["fit_error_p95"]}
    if result.get("joints"):
        out["sgbake:occluder:joints"] = result["joints"]
    return out


def _clear_temporaries(out_dir: Path):
    """Remove temporary files a killed bake left in DIR and DIR/assets (``.name.XXXX.tmp.ext``,
    the names of :func:`sgbake.io.atomic.atomic_path`); safe under the lock, since no other bake
    writes here."""
    folders = [out_dir, out_dir / ASSETS]
    if (out_dir / ASSETS).is_dir():
        folders += [p for p in (out_dir / ASSETS).iterdir() if p.is_dir()]
    for folder in folders:
        if folder.is_dir():
            for path in folder.glob(".*.tmp.*"):
                if path.is_file():
                    path.unlink(missing_ok=True)


def _stage_metadata(scene_path) -> dict:
    """The input's root-layer metadata a stage reads from its root layer only."""
    from pxr import Sdf

    layer = Sdf.Layer.FindOrOpen(str(scene_path))
    out = {}
    # The time codes too: a sublayer's time samples are scaled by the ratio of the two layers'
    # timeCodesPerSecond (USD's layer offsets), so the baked layer states the input's own.
    for key in ("defaultPrim", "upAxis", "metersPerUnit", "startTimeCode", "endTimeCode",
                "timeCodesPerSecond", "framesPerSecond"):
        if layer.pseudoRoot.HasInfo(key):
            out[key] = layer.pseudoRoot.GetInfo(key)
    return out


def _collect_garbage(out_dir: Path, assets: Path):
    """Remove asset folders that no baked layer in ``out_dir`` names (after the new layer is in place)."""
    if not assets.is_dir():
        return
    texts = [p.read_text(errors="replace") for p in out_dir.glob("*.sgbake.usda")]
    for path in assets.iterdir():
        if any(f"/{ASSETS}/{path.name}/" in text for text in texts):
            continue
        if path.is_dir():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink(missing_ok=True)
