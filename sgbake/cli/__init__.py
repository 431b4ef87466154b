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
    "spheres": "sgbake.cli.spheres:spheres",
    "package": "sgbake.cli.package:package",
    "view": "sgbake.cli.view:view",
}


#: ``sgbake glsl`` with no subcommand prints the group's help (click 8.2+ raises this for it).
_NO_ARGS_IS_HELP = getattr(click.exceptions, "NoArgsIsHelpError", ())


class _OneLineError(click.ClickException):
    """A click parsing error shown as sgbake shows every error: one line on stderr."""

    def __init__(self, exc: click.ClickException, command: str):
        super().__init__(exc.format_message())
        self.exit_code = exc.exit_code
        self.command = command

    def show(self, file=None):
        where = f"{self.command}: " if self.command else ""
        hint = f" (sgbake {self.command} --help)" if self.command else " (sgbake --help)"
        click.echo(f"sgbake: error: {where}{self.format_message()}{hint}", err=True)


def _command_of(exc: click.ClickException, args) -> str:
    """``bake``, ``glsl bundle``: the command a parsing error belongs to."""
    ctx = getattr(exc, "ctx", None)
    if ctx is not None:
        # the root's context: the error is the group's own (an unknown command)
        return ctx.command_path.split(" ", 1)[1] if ctx.parent is not None else ""
    words = [a for a in args if not a.startswith("-")]
    return words[0] if words else ""


class LazyGroup(click.Group):
    """The ``sgbake`` group: commands imported on first use; click's parsing errors (an unknown
    option, a bad value) shown on one line and, with ``--json``, as the JSON error object."""

    def parse_args(self, ctx, args):
        ctx.meta.setdefault("sgbake.argv", list(args))
        return super().parse_args(ctx, args)

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except KeyboardInterrupt:  # Ctrl-C while a command loads (click's own answer is "Aborted!", exit 1)
            click.echo("sgbake: interrupted", err=True)
            ctx.exit(130)
        except (_OneLineError, _NO_ARGS_IS_HELP):
            raise  # already one line, or a group called bare: its help is the answer
        except click.ClickException as exc:
            import json

            from sgbake.cli.options import error_object

            args = ctx.meta.get("sgbake.argv", [])
            args = args[:args.index("--")] if "--" in args else args
            command = _command_of(exc, args)
            if "--json" in args:
                click.echo(json.dumps(error_object(command or None, "usage", exc.format_message(), None,
                                                   exc.exit_code)))
            raise _OneLineError(exc, command) from None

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
