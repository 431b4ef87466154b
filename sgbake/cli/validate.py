"""``sgbake validate BAKED``: exit 0 when valid, 1 when problems were found, 2 for usage errors."""

from __future__ import annotations

import json

import click

from sgbake.cli.options import command_options


@click.command()
@click.argument("baked", type=click.Path())
@click.option("--format", "fmt", type=click.Choice(["text", "json", "junit"]), default="text", show_default=True,
              help="Report format on stdout.")
@click.option("--no-usd", is_flag=True, help="Skip pxr.UsdValidation (only sgbake's own checks).")
@click.option("--no-stale", is_flag=True, help="Skip the stale-input check (inputs may be absent).")
@command_options
def validate(run, baked, fmt, no_usd, no_stale):
    """Check a baked layer: USD validators plus schemas, arrays, values, assets and stale inputs."""
    from sgbake.scene.validate import validate as validate_layer

    with run.stage("validate"):
        report = validate_layer(baked, usd=not no_usd, stale=not no_stale)
    run.record(valid=report.valid, problems=[p.to_json() for p in report.problems], checked=report.checked)
    if not run.json_mode:
        if fmt == "json":
            click.echo(json.dumps(report.to_json(), indent=1))
        elif fmt == "junit":
            click.echo(report.to_junit(), nl=False)
        else:
            click.echo(report.to_text())
    return 0 if report.valid else 1
