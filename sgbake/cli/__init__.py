"""The ``sgbake`` command line: one module per subcommand, loaded when the command is used.

Shared options and error handling live in :mod:`sgbake.cli.options`.
"""

from __future__ import annotations

import importlib
import importlib.util

import click

from sgbake import __version__

#: name -> "module:attribute" of the click command. Loaded lazily so that ``sgbake --help`` does
#: not import USD, OpenImageIO or numba.
COMMANDS = {
    "doctor": "sgbake.cli.doctor:doctor",
    "glsl": "sgbake.cli.glsl:glsl",
    "light": "sgbake.cli.light:light",
    "brdf": "sgbake.cli.brdf:brdf",
    "ssdf": "sgbake.cli.ssdf:ssdf",
    "scene": "sgbake.cli.scene:scene",
    "example": "sgbake.cli.example:example",
    "bake": "sgbake.cli.bake:bake",
    "validate": "sgbake.cli.validate:validate",
    "render": "sgbake.cli.render:render",
}


class LazyGroup(click.Group):
    def list_commands(self, ctx):
        return sorted(name for name, target in COMMANDS.items()
                      if importlib.util.find_spec(target.split(":")[0]) is not None)

    def get_command(self, ctx, name):
        target = COMMANDS.get(name)
        if target is None or importlib.util.find_spec(target.split(":")[0]) is None:
            return None
        module, attr = target.split(":")
        return getattr(importlib.import_module(module), attr)


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, "--version", prog_name="sgbake")
@click.option("-v", "--verbose", count=True, help="More messages on stderr (for every command).")
@click.option("-q", "--quiet", is_flag=True, help="No progress or messages (for every command).")
@click.pass_context
def cli(ctx, verbose, quiet):
    """Bake Spherical Gaussian lighting, BRDF lobes and SSDF visibility into USD assets."""
    ctx.obj = {"verbose": verbose, "quiet": quiet}


def main(argv=None):
    """Entry point of the ``sgbake`` script."""
    return cli.main(args=argv, prog_name="sgbake")
