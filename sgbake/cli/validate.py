"""``sgbake validate BAKED``: exit 0 when valid, 1 when problems were found, 2 for usage errors.

One report, three forms (``--format``): ``text`` (default), ``json`` and ``junit``. ``--format
json`` and ``--json`` print the same object: the command's JSON summary (``command``, ``outputs``,
``timings``, ``warnings``) with the report's ``path``, ``valid``, ``problems``, ``checked`` and
``skipped``, ``layer_warnings``. Warnings (a missed lighting target: the layer is valid) go
to stderr and ``warnings`` too; ``--strict`` exits 1 on them. The report goes to stdout, or to
``-o FILE``. With ``--json`` stdout holds the JSON
object alone: the text report is not printed, and a JUnit report needs ``-o FILE`` (asking for
JUnit on stdout together with ``--json`` is a usage error rather than a report silently dropped).
"""

from __future__ import annotations

import json

import click

from sgbake.cli.options import allow_path_option, check_overwrite, command_options, output_option, overwrite_option
from sgbake.errors import UsageError


@click.command()
@click.argument("baked", type=click.Path())
@click.option("--format", "fmt", type=click.Choice(["text", "json", "junit"]), default="text", show_default=True,
              help="Report format (json: the --json object).")
@output_option("Write the report to this file instead of stdout (needed for text or junit with --json).",
               required=False, dir_okay=False)
@overwrite_option("Replace an existing report file.")
@click.option("--no-usd", is_flag=True, help="Skip pxr.UsdValidation (only sgbake's own checks).")
@click.option("--no-stale", is_flag=True, help="Skip the stale-input check (inputs may be absent).")
@click.option("--strict", is_flag=True, help="Exit 1 on warnings too (a missed lighting target, ...).")
@command_options
@allow_path_option
def validate(run, baked, fmt, output, overwrite, no_usd, no_stale, strict):
    """Check a baked layer: USD validators plus schemas, arrays, values, assets and stale inputs."""
    from sgbake.io.atomic import write_text
    from sgbake.scene.validate import validate as validate_layer

    if output is not None:
        check_overwrite(output, overwrite)
    elif run.json_mode and fmt == "junit":
        raise UsageError("--format junit with --json needs -o FILE (stdout holds the JSON object)")
    with run.stage("validate"):
        report = validate_layer(baked, usd=not no_usd, stale=not no_stale)
    doc = report.to_json()
    run.record(**doc)
    for w in report.warnings:  # stderr and the summary's warnings, as every command's warnings
        run.warn(f"{w.code}: {w.message}", w.where)
    text = {"junit": lambda: report.to_junit(strict), "text": lambda: report.to_text() + "\n"}.get(fmt, lambda: None)()
    if output is not None:
        run.output(output)
        if fmt == "json":  # the --json object, listing the report file among its outputs
            text = json.dumps(run.summary()) + "\n"
        write_text(output, text)
    elif fmt == "json" and not run.json_mode:
        click.echo(json.dumps(run.summary()))
    elif text is not None and not run.json_mode:
        click.echo(text, nl=False)
    return 0 if report.valid and not (strict and report.warnings) else 1
