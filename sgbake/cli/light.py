"""``sgbake light ENV -o OUTDIR``: fit SG lobes, prefilter, write light.usda (docs/lighting.md)."""

from __future__ import annotations

from pathlib import Path

import click

from sgbake.cli.options import FINITE, check_overwrite, command_options, output_option, overwrite_option
from sgbake.errors import UsageError
from sgbake.lighting.params import ChainParams, LightingParams


@click.command()
@click.argument("env", type=click.Path())
@output_option("Output directory.", file_okay=False)
@click.option("--lobes", type=int, default=None,
              help=f"Number of SG lobes K, 1..256 (default {LightingParams.STANDALONE_LOBES}; sgbake bake "
                   f"picks 16 or 32 by pixel errors instead).")
@click.option("--max-error", type=FINITE, default=None,
              help="Instead of --lobes: the smallest K with relative L2 radiance error <= this, 1e-4..1 (the same search as sgbake bake --max-error).")
@click.option("--levels", type=int, default=ChainParams.STANDALONE_LEVELS, show_default=True,
              help="Prefiltered levels, 0..14 (0: no chain).")
@click.option("--base-size", type=int, default=ChainParams.default("base_size"), show_default=True,
              help="Cube face size of level 0 (power of two, 8..8192); level m has base >> m.")
@click.option("--sharpness-range", nargs=2, type=FINITE, default=None,
              help="LOW HIGH: log-spaced level sharpness (default: (base/8)^2 / 4^m, four texels per lobe width).")
@click.option("--sharpness", "sharpness_list", type=str, default=None,
              help="Comma-separated level sharpness values (overrides --levels).")
@click.option("--rotate", type=FINITE, default=0.0, show_default=True, help="Degrees about +Y.")
@click.option("--sanitize", is_flag=True, help="Replace NaN/Inf/negative pixels by 0 and count them.")
@click.option("--no-usd", is_flag=True, help="Do not write light.usda.")
@overwrite_option("Replace an existing prefiltered.exr or light.usda in the output directory.")
@command_options
def light(run, env, output, lobes, max_error, levels, base_size, sharpness_range, sharpness_list,
          rotate, sanitize, no_usd, overwrite):
    """Fit K spherical Gaussians to ENV and bake its prefiltered radiance chain."""
    from sgbake.lighting import bake_environment

    sharpness = None
    if sharpness_list is not None:
        try:
            sharpness = [float(v) for v in sharpness_list.split(",") if v.strip()]
        except ValueError:
            raise UsageError(f"--sharpness must be comma-separated numbers, got {sharpness_list!r}") from None
        if not sharpness:
            raise UsageError("--sharpness got no values (give comma-separated level sharpness, or leave it out)")

    def progress(name):
        run.debug(f"[light] {name}")

    lighting = LightingParams(lobes=lobes, max_error=max_error, rotate=rotate, sanitize=sanitize).check()
    chain = ChainParams.from_spacing(levels=levels, base_size=base_size, sharpness_range=sharpness_range,
                                     sharpness=sharpness, rotate=rotate, sanitize=sanitize)
    from sgbake.lighting.bake import PREFILTERED_NAME, USD_NAME

    for name, written in ((PREFILTERED_NAME, bool(chain.sharpness)), (USD_NAME, not no_usd)):
        if written:
            check_overwrite(Path(output) / name, overwrite)
    with run.stage("total_bake"):
        result = bake_environment(env, output, lighting, chain, write_usd=not no_usd, progress=progress)
    for name, sec in result.timings.items():
        run.timings[name] = sec
    if result.prefiltered_path is not None:
        run.output(result.prefiltered_path)
    if result.usd_path is not None:
        run.output(result.usd_path)
    if sum(result.counts["sanitized"].values()):
        run.info(f"sanitized {result.counts['sanitized']} pixel(s) in {Path(env)}")
    run.record(lobes=result.counts["lobes"], errors=result.errors, counts=result.counts,
               level_sharpness=result.level_sharpness)
    run.info(f"{result.counts['lobes']} lobes, radiance error {result.errors['radiance']:.4f}, "
             f"irradiance error {result.errors['irradiance']:.4f}")
