"""``sgbake example NAME -o DIR``: write a procedural example scene (``--list`` names them)."""

from __future__ import annotations

from pathlib import Path

import click

from sgbake.cli.options import FINITE, check_overwrite, command_options, output_option, overwrite_option
from sgbake.errors import UsageError


@click.command()
@click.argument("name", required=False)
@output_option("Folder to write scene.usda and its maps into.", required=False, file_okay=False)
@click.option("--list", "list_", is_flag=True, help="Print the example names, one per line.")
@click.option("--detail", type=FINITE, default=1.0, show_default=True,
              help="Scale of tessellation and map size (tests use 0.25).")
@overwrite_option("Replace an existing scene.usda in DIR.")
@command_options
def example(run, name, output, list_, detail, overwrite):
    """Write the procedural example scene NAME (spheres, studio, diffuse, dynamic) into a folder."""
    from sgbake.scene.examples import EXAMPLES, build_example

    if list_:
        if run.json_mode:
            run.record(examples={k: v[1] for k, v in EXAMPLES.items()})
        else:
            for key in EXAMPLES:
                click.echo(key)
        return 0
    if not name:
        raise UsageError("give an example NAME (see sgbake example --list)")
    if not output:
        raise UsageError("give an output folder with -o DIR")
    if name not in EXAMPLES:
        raise UsageError(f"unknown example {name!r}; expected one of {', '.join(EXAMPLES)}")
    check_overwrite(Path(output) / "scene.usda", overwrite)
    with run.stage("write"):
        scene = build_example(name, output, detail=detail)
    for path in sorted(Path(output).iterdir()):
        if path.is_file() and not path.name.startswith("."):
            run.output(path)
    run.record(example=name, scene=str(scene))
    run.info(f"wrote {scene}")
