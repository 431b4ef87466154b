"""``sgbake spheres``: fit sphere sets to meshes as dynamic occluders and write them to USD.

Example::

    sgbake spheres bunny.ply dragon.ply -o occluders.usda --count 64 --json

Writes one ``.usda`` layer with an ``Xform`` per mesh under ``/Occluders`` carrying
``SgbakeOccluderAPI`` (:mod:`sgbake.occluders.usd`). Every mesh is loaded and checked before the
first fit and the layer is written atomically, so a bad mesh leaves nothing behind.
"""

from __future__ import annotations

from pathlib import Path

import click

from sgbake.cli.options import (check_overwrite, command_options, output_option, overwrite_option,
                                threads_option)
from sgbake.errors import UsageError
from sgbake.occluders.params import METHODS, SphereFitParams

_P = SphereFitParams

#: Progress units per mesh: ``fit_spheres``'s steps (samples, coverage, optimize, report).
_STEPS = 4


@click.command()
@click.argument("meshes", nargs=-1, required=True, type=click.Path())
@output_option("Output layer (.usda).", dir_okay=False)
@click.option("--count", type=int, default=_P.default("count"), help=_P.field_help("count"))
@click.option("--method", type=click.Choice(METHODS), default=_P.default("method"),
              help=_P.field_help("method"))
@click.option("--seed", type=int, default=_P.default("seed"), help=_P.field_help("seed"))
@click.option("--iterations", type=int, default=_P.default("iterations"),
              help=_P.field_help("iterations"))
@click.option("--samples", type=int, default=_P.default("samples"), help=_P.field_help("samples"))
@click.option("--fit-rays", "rays", type=int, default=_P.default("rays"), help=_P.field_help("rays"))
@threads_option("Threads of the optimiser (default 1; the spheres do not depend on it).")
@overwrite_option()
@command_options
def spheres(run, meshes, output, count, method, seed, iterations, samples, rays, threads, overwrite):
    """Fit COUNT spheres to each of MESHES and write them as occluders to OUTPUT."""
    from sgbake.io.meshes import clean_mesh, load_mesh
    from sgbake.occluders.fit import check_solid, fit_spheres
    from sgbake.occluders.usd import OccluderEntry, write_occluder_layer

    params = SphereFitParams(count=count, method=method, seed=seed, iterations=iterations,
                             samples=samples, rays=rays,
                             threads=threads or _P.default("threads")).check()
    out = Path(output)
    if out.suffix.lower() != ".usda":
        raise UsageError(f"-o must name a .usda layer, got {output!r}")
    check_overwrite(out, overwrite)

    with run.stage("load"):  # every file is checked before the first (slow) fit
        loaded = []
        for path in meshes:
            mesh, _ = clean_mesh(load_mesh(path))
            check_solid(mesh)
            loaded.append(mesh)
    entries, summaries = [], []
    with run.stage("fit"), run.progress(_STEPS * len(loaded), "spheres", unit="step") as bar:
        for path, mesh in zip(meshes, loaded):
            name = Path(path).name
            fit = fit_spheres(mesh, params, progress=lambda step: bar.update(1, item=f"{name} {step}"))
            entries.append(OccluderEntry(Path(path).stem, str(path), fit))
            rep = fit.report
            summaries.append({"mesh": str(path), "spheres": int(fit.spheres.shape[0]),
                              "method": fit.method, **{k: v for k, v in rep.items()
                                                       if k not in ("method", "count")}})
            run.info(f"{path}: {fit.spheres.shape[0]} spheres ({fit.method}), visibility error "
                     f"mean {rep['visibility_error_mean']:.4f}, p95 {rep['visibility_error_p95']:.4f}, "
                     f"fit {rep['fit_seconds']:.1f} s")
    with run.stage("usd"):
        write_occluder_layer(out, entries, {"command": "spheres", "params": params.to_json()})
    run.output(out)
    run.record(params=params.to_json(), meshes=summaries)
