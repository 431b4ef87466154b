"""``sgbake glsl``: single-file bundles of the GLSL runtime, and where its includes live.

``sgbake glsl bundle --profile es300 -o sgbake_es.glsl`` inlines ``runtime_glsl/sgbake.glsl`` (or
the named entries) with the profile's ``#version`` header, for engines without an include
mechanism; ``sgbake glsl path`` prints the include root for engines that have one.
"""

from __future__ import annotations

import click

from sgbake.cli.options import check_overwrite, command_options, output_option, overwrite_option


@click.group()
def glsl():
    """The GLSL runtime: bundle it into one file per profile, or find its include root."""


@glsl.command("bundle")
@click.argument("entries", nargs=-1)
@click.option("--profile", type=click.Choice(["330", "450", "es300"]), default="450",
              show_default=True, help="GLSL profile: the #version header (and ES precision).")
@output_option("File to write the bundle to.", dir_okay=False)
@click.option("-D", "--define", "defines", multiple=True, metavar="NAME[=VALUE]",
              help="Add '#define NAME VALUE' before the sources (repeatable).")
@overwrite_option("Replace an existing output file.")
@command_options
def bundle_cmd(run, entries, profile, output, defines, overwrite):
    """Inline the runtime's includes into one GLSL file.

    ENTRIES are paths relative to the include root (default: the aggregator sgbake.glsl) or
    paths of your own files that include runtime files.
    """
    from sgbake.glsl.bundle import DEFAULT_ENTRY, bundle_source
    from sgbake.io.atomic import write_text

    target = check_overwrite(output, overwrite)
    parsed = {}
    for item in defines:
        name, _, value = item.partition("=")
        parsed[name] = value if value else None
    with run.stage("bundle"):
        src = bundle_source(list(entries) or [DEFAULT_ENTRY], profile, defines=parsed)
    with run.stage("write"):
        write_text(target, src.text)
    run.output(target)
    run.record(profile=profile, files=src.files, lines=len(src.origins))
    run.info(f"wrote {target} ({len(src.files)} files, {len(src.origins)} lines, profile {profile})")


@glsl.command("path")
@command_options
def path_cmd(run):
    """Print the include root of the runtime (pass it to your engine's include path)."""
    from sgbake.glsl.bundle import runtime_root

    root = runtime_root()
    run.record(path=str(root))
    if not run.json_mode:
        click.echo(str(root))
