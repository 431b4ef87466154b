"""``sgbake brdf``: fit a BRDF lobe LUT and write it as an EXR.

Example: ``sgbake brdf --model ggx --lobes 3 -o ggx_lut.exr --json``.
"""

from __future__ import annotations

import click

from sgbake.brdf.params import MODEL_NAMES, BrdfTableParams
from sgbake.cli.options import check_overwrite, command_options, output_option, overwrite_option, size_option
from sgbake.errors import UsageError


@click.command()
@click.option("--model", default=BrdfTableParams.default("model"), show_default=True,
              type=click.Choice(list(MODEL_NAMES)), help="BRDF model to fit.")
@click.option("--merl", "merl_path", type=click.Path(), default=None,
              help="A measured BRDF in the MERL binary format (with --model merl).")
@click.option("--lobes", default=BrdfTableParams.STANDALONE_LOBES, show_default=True, type=int,
              help=f"Lobes per table node, 1..6 (sgbake bake builds J = {BrdfTableParams.BAKE_LOBES}, "
                   "which gives lower image error).")
@size_option("--resolution", BrdfTableParams.STANDALONE_RESOLUTION,
             help=f"Table nodes, cos(theta_o) x roughness, 2..1024 each (sgbake bake builds "
                   f"{'x'.join(map(str, BrdfTableParams.BAKE_RESOLUTION))}).")
@click.option("--variant", default=BrdfTableParams.default("variant"), show_default=True,
              type=click.Choice(list(BrdfTableParams.__dataclass_fields__["variant"].metadata["choices"])),
              help="Fit the cosine-weighted slice (default), lobes times the exact clamped cosine "
                   "(lower SG-light error at high roughness, decision 150), or the seed's rho_s times "
                   "the cosine SG.")
@output_option("EXR file to write.", dir_okay=False)
@overwrite_option("Replace an existing output file.")
@command_options
def brdf(run, model, merl_path, lobes, resolution, variant, output, overwrite):
    """Fit J spherical Gaussians per (cos theta_o, roughness) texel and write the LUT."""
    from sgbake.brdf import build_lut, write_lut
    params = BrdfTableParams(model=model, lobes=lobes, resolution=resolution, variant=variant).check()
    res = params.resolution
    out = check_overwrite(output, overwrite)
    if out.suffix.lower() != ".exr":
        raise UsageError(f"output must be an .exr file, got {out.name!r}")
    brdf_fn, alpha = None, None
    if model == "merl":
        if merl_path is None:
            raise UsageError("--model merl needs --merl FILE")
        from sgbake.brdf.merl import load_merl

        with run.stage("read"):
            measured = load_merl(merl_path)
            brdf_fn, alpha = measured.local_brdf(), measured.width_alpha()
    elif merl_path is not None:
        raise UsageError("--merl is only used with --model merl")
    with run.stage("fit"):
        with run.progress(res[1] if brdf_fn is None else 1, "fitting rows") as bar:
            lut = build_lut(params.model, params.lobes, params.resolution, params.variant, progress=bar,
                            brdf=brdf_fn, brdf_alpha=alpha)
    with run.stage("write"):
        write_lut(lut, out)
    run.output(out)
    import numpy as np

    err = lut.fit_error
    run.record(model=model, lobes=lobes, variant=variant, resolution=list(lut.resolution),
               roughness_range=list(lut.roughness_range), key=lut.header()["sgbake:key"],
               build_seconds=lut.build_seconds,
               fit_error={"median": float(np.median(err)), "max": float(err.max())})
    run.info(f"wrote {out} ({lut.resolution[0]}x{lut.resolution[1]} texels, {lobes} lobes, "
             f"{lut.build_seconds:.1f} s)")
