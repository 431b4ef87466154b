"""``sgbake light ENV -o OUTDIR``: fit SG lobes, prefilter, write light.usda (docs/lighting.md)."""

from __future__ import annotations

from pathlib import Path

import click

from sgbake.cli.options import command_options
from sgbake.errors import UsageError


@click.command()
@click.argument("env", type=click.Path())
@click.option("-o", "--output", required=True, type=click.Path(), help="Output directory.")
@click.option("--lobes", type=int, default=None, help="Number of SG lobes K (default 32).")
@click.option("--max-error", type=float, default=None,
              help="Instead of --lobes: the smallest K with relative L2 radiance error <= this.")
@click.option("--levels", type=int, default=8, show_default=True,
              help="Prefiltered levels (0: no chain).")
@click.option("--base-size", type=int, default=256, show_default=True,
              help="Cube face size of level 0 (power of two); level m has base >> m.")
@click.option("--sharpness-range", nargs=2, type=float, default=None,
              help="LOW HIGH: log-spaced level sharpness (default: (base/4)^2 / 4^m).")
@click.option("--sharpness", "sharpness_list", type=str, default=None,
              help="Comma-separated level sharpness values (overrides --levels).")
@click.option("--rotate", type=float, default=0.0, show_default=True, help="Degrees about +Y.")
@click.option("--sanitize", is_flag=True, help="Replace NaN/Inf/negative pixels by 0 and count them.")
@click.option("--no-usd", is_flag=True, help="Do not write light.usda.")
@command_options
def light(run, env, output, lobes, max_error, levels, base_size, sharpness_range, sharpness_list,
          rotate, sanitize, no_usd):
    """Fit K spherical Gaussians to ENV and bake its prefiltered radiance chain."""
    from sgbake.lighting import bake_environment

    if lobes is not None and max_error is not None:
        raise UsageError("give at most one of --lobes and --max-error")
    sharpness = None
    if sharpness_list:
        try:
            sharpness = [float(v) for v in sharpness_list.split(",") if v.strip()]
        except ValueError:
            raise UsageError(f"--sharpness must be comma-separated numbers, got {sharpness_list!r}") from None

    def progress(name):
        run.debug(f"[light] {name}")

    with run.stage("total_bake"):
        result = bake_environment(env, output, lobes=lobes, max_error=max_error,
                                  sharpness=sharpness, sharpness_range=sharpness_range,
                                  levels=levels, base_size=base_size, rotate=rotate,
                                  sanitize=sanitize, write_usd=not no_usd, progress=progress)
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
