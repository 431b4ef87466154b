"""``sgbake ssdf``: bake SSDF visibility for meshes (OBJ/PLY/STL/... or USD), the whole scene occluding.

Example::

    sgbake ssdf bunny.ply ground.ply --domain vertex --resolution 32 -o out/ --json

Writes ``OUT/<mesh>.ssdf.exr`` + ``OUT/<mesh>.ssdf.samples.npz`` per occluded target (a mesh that
nothing occludes gets domain ``none`` and no file) and, for USD inputs, ``OUT/<stem>.ssdf.usda``:
a layer that sublayers the input and applies ``SgbakeVisibilityAPI`` to each baked mesh prim.
"""

from __future__ import annotations

from pathlib import Path

import click

from sgbake.cli.options import (FINITE, allow_path_option, command_options, output_option, overwrite_option,
                                size_option, threads_option)
from sgbake.errors import UsageError
from sgbake.visibility.params import SsdfParams


def _load_inputs(paths):
    """Meshes of every input: ``(meshes, origins)``; origin = (usd file, prim path) or None."""
    from sgbake.io.meshes import USD_SUFFIXES, load_mesh, mesh_from_usd

    meshes, origins = [], []
    for p in paths:
        p = Path(p)
        if p.suffix.lower() in USD_SUFFIXES:
            from pxr import UsdGeom

            from sgbake.errors import InputError
            from sgbake.usd.layer import open_stage

            stage = open_stage(p)  # the one USD opener: checked asset paths, parse errors as InputError
            prims = [prim for prim in stage.Traverse() if prim.IsA(UsdGeom.Mesh)]
            if not prims:
                raise InputError("USD stage has no UsdGeom.Mesh", p)
            for prim in prims:
                meshes.append(mesh_from_usd(prim))
                origins.append((p, str(prim.GetPath())))
        else:
            meshes.append(load_mesh(p))
            origins.append(None)
    return meshes, origins


#: Probes per axis of ``--dims`` (a 512^3 grid is 134 M probes, past any bake on one machine).
MAX_PROBES_PER_AXIS = 512


def _check_volume_options(domain: str, box, dims):
    """``--box`` and ``--dims`` describe the volume domain: refused with another domain, an
    empty or inverted box, or a probe count outside 1..512 per axis."""
    for flag, value in (("--box", box), ("--dims", dims)):
        if value is not None and domain != "volume":
            raise UsageError(f"{flag} applies to --domain volume, not --domain {domain}")
    if box is not None and not all(box[i] < box[i + 3] for i in range(3)):
        raise UsageError(f"--box needs x0 < x1, y0 < y1 and z0 < z1, got {' '.join(f'{v:g}' for v in box)}")
    if dims is not None and not all(1 <= d <= MAX_PROBES_PER_AXIS for d in dims):
        raise UsageError(f"--dims must be 1..{MAX_PROBES_PER_AXIS} probes per axis, got {' '.join(map(str, dims))}")


@click.command()
@click.argument("meshes", nargs=-1, required=True, type=click.Path())
@output_option("Output folder.", file_okay=False, dest="out_dir")
@click.option("--domain", type=click.Choice(["vertex", "texel", "volume"]), default="vertex",
              show_default=True, help="Where to sample visibility.")
@size_option("--resolution", SsdfParams.STANDALONE_RESOLUTION, square=True, short="-r",
             help="Ray map resolution R, 4..256 (R x R octahedral directions per sample; sgbake bake "
                   f"uses {SsdfParams.BAKE_RESOLUTION}, for sun shadows).")
@click.option("--stored-resolution", type=int, default=None,
              help=f"Stored tile resolution Rs <= R [default: min({SsdfParams.STORED_RESOLUTION}, R)].")
@click.option("--quantization", type=click.Choice(["8", "16"]), default="8", show_default=True,
              help="Bits per stored distance.")
@click.option("--target", "targets", multiple=True,
              help="Mesh to sample (name or USD prim path; repeatable) [default: every mesh].")
@click.option("--box", "volume_box", nargs=6, type=FINITE, default=None,
              help="Volume domain: x0 y0 z0 x1 y1 z1 [default: scene bounds].")
@click.option("--dims", "volume_dims", nargs=3, type=int, default=None,
              help="Volume domain: probes per axis [default: about 512 probes].")
@click.option("--lightmap-size", type=int, default=None, help="Texel domain: lightmap side in texels.")
@threads_option("Ray-casting threads [default: every CPU].")
@overwrite_option("Replace existing outputs.")
@command_options
@allow_path_option
def ssdf(run, meshes, out_dir, domain, resolution, stored_resolution, quantization, targets,
         volume_box, volume_dims, lightmap_size, threads, overwrite):
    """Bake SSDF visibility for MESHES (every mesh occludes every other)."""
    from sgbake.visibility import bake_visibility

    params = SsdfParams(domain=domain, resolution=resolution, stored_resolution=stored_resolution,
                        quantization=int(quantization), lightmap_size=lightmap_size).check()
    out = Path(out_dir)
    with run.stage("load"):
        loaded, origins = _load_inputs(meshes)
    names = [m.name for m in loaded]
    if targets:
        chosen = []
        for t in targets:
            hits = [i for i, (m, o) in enumerate(zip(loaded, origins))
                    if t == m.name or (o is not None and t == o[1]) or t == Path(m.source).name]
            if not hits:
                raise UsageError(f"--target {t!r} matches no mesh; meshes: {', '.join(names)}")
            chosen.extend(hits)
        target_ids = sorted(set(chosen))
    else:
        target_ids = list(range(len(loaded)))
    if threads is not None and threads < 1:
        raise UsageError(f"--threads must be >= 1, got {threads}")
    _check_volume_options(domain, volume_box, volume_dims)

    from sgbake.visibility import unique_names

    if not overwrite:
        names_safe = unique_names(loaded)
        for t in target_ids[:1] if domain == "volume" else target_ids:
            candidate = out / f"{names_safe[t]}.ssdf.exr"
            if candidate.exists():
                raise UsageError(f"{candidate} exists; pass --overwrite to replace it")

    rays = sum(loaded[t].vertex_count for t in target_ids) * resolution * resolution // 2
    with run.stage("bake"), run.progress(rays, "rays") as bar:
        results = bake_visibility(loaded, target_ids, domain=params.domain, resolution=params.resolution,
                                  stored_resolution=params.stored_resolution, quantization=params.quantization,
                                  out_dir=out, volume_box=None if volume_box is None else
                                  [volume_box[:3], volume_box[3:]],
                                  volume_dims=volume_dims, threads=threads, progress=bar,
                                  lightmap_size=params.lightmap_size)
    for r in results:
        if r.path is not None:
            run.output(r.path)
            run.output(r.samples_path)
        run.info(f"{r.name}: domain {r.domain}"
                 + (f", {r.counts['samples']} samples, {r.counts['rays']} rays -> {r.path}" if r.path else
                    f" ({r.report.get('why', '')})"))

    usd_inputs = sorted({o[0] for o in origins if o is not None})
    if usd_inputs:
        with run.stage("usd"):
            for usd_path in usd_inputs:
                layer = _write_layer(out, usd_path, results, origins, resolution)
                run.output(layer)
    total_rays = sum(r.counts.get("rays", 0) for r in results)
    bake_s = run.timings.get("bake", 0.0)
    run.record(domain=domain, resolution=resolution, meshes=len(loaded),
               results=[r.summary() for r in results],
               rays=total_rays, rays_per_second=total_rays / bake_s if bake_s > 0 else None)


def _write_layer(out: Path, usd_path: Path, results, origins, resolution):
    """``OUT/<stem>.ssdf.usda``: SgbakeVisibilityAPI overs on the baked mesh prims of one input."""
    from sgbake.usd.layer import relative_asset, write_baked_layer

    layer_path = out / f"{usd_path.stem}.ssdf.usda"
    overs = {}
    for r in results:
        origin = origins[r.target]
        if origin is None or origin[0] != usd_path:
            continue
        values = {"sgbake:visibility:domain": r.domain}
        if r.path is not None:
            values.update({"sgbake:visibility:file": relative_asset(r.path, layer_path),
                           "sgbake:visibility:samplesFile": relative_asset(r.samples_path, layer_path),
                           "sgbake:visibility:resolution": int(r.counts.get("stored_resolution", 0) or
                                                               _stored(r)),
                           "sgbake:visibility:samples": int(r.counts["samples"])})
            if r.domain == "texel":
                source = r.report.get("uv_source", "")
                values["sgbake:visibility:reason"] = (
                    "lightmap laid out in the mesh's st primvar" if source == "mesh" else
                    f"lightmap UVs from {source}: uvs, uv_vertex, uv_faces in the samples file")
        else:
            values["sgbake:visibility:reason"] = "unoccluded: " + r.report.get("why", "")
        overs[origin[1]] = ("SgbakeVisibilityAPI", values)
    return write_baked_layer(layer_path, usd_path, overs, {"command": "ssdf", "resolution": resolution})


def _stored(result) -> int:
    from sgbake.io.images import read_attributes

    return int(read_attributes(result.path)["sgbake:storedResolution"])
