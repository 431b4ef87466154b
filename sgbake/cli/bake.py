"""``sgbake bake SCENE -o DIR``: plan, skip, reuse, run and publish the bake of a USD scene."""

from __future__ import annotations

import contextlib
import os

import click

from sgbake.cli.options import (FINITE, allow_path_option, command_options, deprecated_alias, output_option, size_option,
                                threads_option)
from sgbake.errors import UsageError
from sgbake.brdf.params import BrdfTableParams
from sgbake.lighting.params import ChainParams, LightingParams
from sgbake.scene.plan import AUTO_TEXEL_VERTICES, BakeOptions, VISIBILITY_POLICIES
from sgbake.visibility.params import SsdfParams


def print_plan(stages, echo=click.echo, scene=None):
    """The plan as text: one stage per line, its action and why; then, with ``scene``, the prims
    it does not draw and the meshes it bakes as their subdivision cage, one per line."""
    width = max(len(s["name"]) for s in stages)
    for s in stages:
        echo(f"{s['action']:7s} {s['name']:{width}s}  {s['reason']}")
    for line in scene_lines(scene):
        echo(line)


def scene_lines(scene) -> list:
    """``not drawn: PRIM: reason`` for every prim of :attr:`sgbake.scene.read.Scene.skipped`,
    ``cage    : PRIM: note`` for every mesh of :attr:`~sgbake.scene.read.Scene.subdivision`."""
    if scene is None:
        return []
    return ([f"not drawn: {path}: {reason}" for path, reason in scene.skipped]
            + [f"cage     : {path}: {note}" for path, note in scene.subdivision])


def scene_figures(scene) -> dict:
    """The same for ``--json``: ``not_drawn`` and ``subdivision``, lists of ``{prim, reason}``."""
    if scene is None:
        return {"not_drawn": [], "subdivision": []}
    return {"not_drawn": [{"prim": p, "reason": r} for p, r in scene.skipped],
            "subdivision": [{"prim": p, "reason": r} for p, r in scene.subdivision]}


@click.command()
@click.argument("scene_path", metavar="SCENE", type=click.Path())
@output_option("Output folder.", file_okay=False)
@click.option("--dry-run", is_flag=True, help="Print the plan (each stage baked, cached or skipped, and why); write nothing.")
@threads_option("Local worker processes (default: the CPUs, at most 4 and one per stage).", dest="jobs")
@deprecated_alias("--jobs", "--threads", "jobs", takes_value=True, type=click.IntRange(min=1))
@click.option("--scheduler", metavar="ADDRESS",
              help="Run stages on this Dask distributed scheduler (tcp://host:8786); every worker needs the same "
                   "sgbake and the scene's files and the cache (--cache) at the same paths (docs/cluster.md).")
@click.option("--cache", "cache_dir", type=click.Path(file_okay=False), help="Stage cache folder (default DIR/.sgbake-cache).")
@click.option("--lobes", type=int, default=None,
              help=LightingParams.field_help("lobes") + " (default: 16 or 32, chosen by the irradiance, shadowed "
                   "irradiance and Gamma_L errors; a miss is a warning).")
@click.option("--max-error", type=FINITE, default=None,
              help=LightingParams.field_help("max_error").split("; default")[0] + " (as sgbake light --max-error).")
@click.option("--base-size", type=int, default=BakeOptions.base_size, show_default=True,
              help="Largest cube-face size of the first prefiltered level (a power of two, "
                   f"{ChainParams.field_help('base_size').split('; ')[-2]}); the chain uses the "
                   "smallest that resolves the sharpest level the scene needs.")
@click.option("--brdf-lobes", type=int, default=BakeOptions.brdf_lobes, show_default=True,
              help=f"SG lobes per BRDF table node, 1..{BrdfTableParams.__dataclass_fields__['lobes'].metadata['high']} "
                   f"(sgbake brdf's default is {BrdfTableParams.STANDALONE_LOBES}; the bake's gives lower image error).")
@size_option("--brdf-resolution", BakeOptions.brdf_resolution, "BRDF table nodes, COSxROUGHNESS.")
@click.option("--visibility", type=click.Choice(list(VISIBILITY_POLICIES)), default=BakeOptions.visibility,
              show_default=True,
              help=f"Where SSDF visibility is sampled (auto: a lightmap for meshes of at most {AUTO_TEXEL_VERTICES:,} "
                   "vertices, else the vertices).")
@size_option("--ssdf-resolution", BakeOptions.ssdf_resolution, square=True,
             help=f"Ray map side per sample, 4..256 (sgbake ssdf's default is {SsdfParams.STANDALONE_RESOLUTION}; "
                   f"sun shadows want finer maps); the stored map is at most {SsdfParams.STORED_RESOLUTION} a side.")
@click.option("--lightmap-size", type=int, default=None,
              help="Texel domain: lightmap side of every mesh, 4..4096 (default: from each mesh's size).")
@click.option("--dynamic", "dynamic", multiple=True, metavar="PRIM",
              help="A prim that moves, with its descendants (repeatable; besides prims marked "
                   "sgbake:dynamic = true): its meshes get occluder spheres and a local-frame SSDF.")
@click.option("--occluder-spheres", type=int, default=BakeOptions.occluder_spheres, show_default=True,
              help="Spheres fitted to each dynamic mesh, 1..4096.")
@click.option("--no-cache", is_flag=True, help="Ignore the stage cache and run every stage.")
@deprecated_alias("--force", "--no-cache", "no_cache")
@click.option("--localize", is_flag=True,
              help="Copy the scene and every file it needs into DIR/inputs/, so DIR moves on its own.")
@command_options
@allow_path_option
def bake(run, scene_path, output, dry_run, jobs, scheduler, cache_dir, lobes, max_error, base_size,
         brdf_lobes, brdf_resolution, visibility, ssdf_resolution, lightmap_size, dynamic, occluder_spheres, no_cache,
         localize):
    """Bake SCENE (a USD file with a DomeLight, meshes, UsdPreviewSurface materials) into DIR."""
    from sgbake.scene.bake import bake_scene

    if jobs is not None and jobs < 1:
        raise UsageError(f"-j must be at least 1, got {jobs}")
    if jobs is not None and scheduler:
        raise UsageError("give -j or --scheduler, not both")
    options = BakeOptions(lobes=lobes, max_error=max_error, base_size=base_size, brdf_lobes=brdf_lobes,
                          brdf_resolution=brdf_resolution, visibility=visibility,
                          ssdf_resolution=ssdf_resolution, lightmap_size=lightmap_size,
                          dynamic=tuple(dynamic), occluder_spheres=occluder_spheres,
                          no_cache=no_cache).check()

    bars = []  # the stage reporter bake_scene asks for once it knows how many stages run

    def progress(total):
        bars.append(run.progress(total, "bake", unit="stages"))
        return bars[-1]

    def show_plan(plan):  # before the work (stderr; stdout keeps --json's one object)
        if run.verbosity >= 0:
            print_plan(plan.to_json(), echo=lambda m: click.echo(m, err=True), scene=getattr(plan, "scene", None))

    if jobs is None:
        jobs = max(1, min(len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1, 4))
    with run.stage("bake" if not dry_run else "plan"), contextlib.ExitStack() as closing:
        closing.callback(lambda: [bar.close() for bar in bars])
        report = bake_scene(scene_path, output, options, jobs=jobs, scheduler=scheduler,
                            cache_dir=cache_dir, dry_run=dry_run, progress=progress,
                            on_plan=None if dry_run else show_plan, localize=localize)
        for bar in bars:
            bar.finish()  # stages sharing a key run once: the count, not the plan, is the total
    summary = report.summary()
    for path in report.outputs:
        run.output(path)
    run.timings.update({f"bake:{k}": v for k, v in report.timings.items() if k != "total"})
    run.record(dry_run=dry_run, plan=summary["stages"], ran=summary["ran"], baked=summary["baked"],
               cached=summary["cached"], skipped=summary["skipped"], executor=summary["executor"],
               layer=summary["layer"], stage_timings=summary["stage_timings"],
               cache_hits=summary["cache_hits"], **scene_figures(getattr(report.plan, "scene", None)))
    if not dry_run:  # what moving DIR alone would lose (docs/relocation.md)
        from sgbake.usd.relocate import external_inputs

        run.record(external=external_inputs(report.layer, output))
    if not run.json_mode:
        if dry_run:
            print_plan(summary["stages"], scene=getattr(report.plan, "scene", None))
        elif run.verbosity >= 0:
            run.info(f"wrote {report.layer} ({len(summary['ran'])} stage(s) ran, {summary['cached']} cached, "
                     f"{summary['skipped']} skipped)")
