"""Options and reporting shared by every sgbake command (one place, as in rasterio's ``rio``).

Every command is decorated with :func:`command_options`, which adds ``--json``, ``-v/--verbose``,
``-q/--quiet`` and ``--progress`` and hands the command a :class:`Run`. The run collects outputs,
timings, warnings and the command's own figures; with ``--json`` it prints them as one JSON object
on stdout, on success and on failure alike. Progress and messages go to stderr, so stdout stays
machine-readable. Typed errors become one line on stderr and an exit code (2 for usage, 1
otherwise), never a traceback (``-vv`` shows one for internal errors).

The options several commands share are declared here once, so they are spelled, parsed and
documented alike (``docs/cli.md``):

* :func:`output_option` ``-o/--output``; :func:`overwrite_option` ``--overwrite`` with
  :func:`check_overwrite`;
* :func:`size_option` for every ``WxH`` value, parsed by the one :class:`Size` type;
* :func:`threads_option` ``-j/--threads N`` (worker processes or ray-casting threads);
* :func:`deprecated_alias`: an old spelling kept hidden, warning when used.
"""

from __future__ import annotations

import contextlib
import functools
import json
import math
import time
import traceback
import warnings
from pathlib import Path

import click

from sgbake.errors import AssetError, EnvironmentError_, InputError, SgbakeError, SgbakeWarning, UsageError


def _jsonable(value):
    """Make numpy scalars/arrays, paths and non-finite floats JSON-safe."""
    try:
        import numpy as np
    except ImportError:  # pragma: no cover
        np = None
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    if np is not None and isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if np is not None and isinstance(value, np.generic):
        return _jsonable(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


# ---------------------------------------------------------------------------------------------
# WxH: the one parser
# ---------------------------------------------------------------------------------------------

def parse_size(text, flag: str | None = "--size", low: int = 1, high: int = 16384, *, square: bool = False):
    """``"WxH"`` (or ``"N"`` for ``NxN``) → ``(W, H)``; with ``square=True`` → ``N``.

    Raises :class:`UsageError` naming ``flag`` for anything else: a malformed value, a side outside
    ``[low, high]``, or (``square``) two different sides.
    """
    if isinstance(text, int) and not isinstance(text, bool):
        parts = [text]
    elif isinstance(text, (tuple, list)):
        parts = list(text)
    else:
        pieces = str(text).strip().lower().split("x")
        try:
            parts = [int(p) for p in pieces]
        except ValueError:
            parts = []
    if len(parts) == 1:
        parts = parts * 2
    example = "48" if square else "256x256"
    subject = f"{flag} " if flag else ""
    if len(parts) != 2 or not all(isinstance(p, int) for p in parts):
        raise UsageError(f"{subject}must look like {example}, got {text!r}")
    w, h = parts
    if not (low <= w <= high and low <= h <= high):
        raise UsageError(f"{subject}must be between {low} and {high} a side, got {text!r}")
    if square:
        if w != h:
            raise UsageError(f"{subject}must be square (one number, or NxN), got {text!r}")
        return w
    return w, h


class Size(click.ParamType):
    """A click type for ``WxH`` values (``N`` alone means ``NxN``); see :func:`parse_size`."""

    name = "WxH"

    def __init__(self, low: int = 1, high: int = 16384, square: bool = False):
        self.low, self.high, self.square = low, high, square
        if square:
            self.name = "N"

    def get_metavar(self, param, ctx=None):
        return self.name  # "WxH" as written (click would print it upper-case)

    def convert(self, value, param, ctx):
        try:
            # click names the option ("Invalid value for '--size': ..."), so the message does not
            return parse_size(value, "", self.low, self.high, square=self.square)
        except UsageError as exc:
            self.fail(exc.message, param, ctx)


# ---------------------------------------------------------------------------------------------
# shared options
# ---------------------------------------------------------------------------------------------

class Finite(click.ParamType):
    """A float option that must be a finite number: click's ``float`` takes ``nan`` and ``inf``,
    which no sgbake parameter means (a NaN rotation or exposure would reach every pixel)."""

    name = "number"

    def convert(self, value, param, ctx):
        if isinstance(value, float) and math.isfinite(value):
            return value
        try:
            number = float(value)
        except (TypeError, ValueError):
            self.fail(f"{value!r} is not a number", param, ctx)
        if not math.isfinite(number):
            self.fail(f"{value!r} is not a finite number", param, ctx)
        return number


#: The type of every float option of the command line.
FINITE = Finite()


def output_option(help: str, *, required: bool = True, file_okay: bool = True, dir_okay: bool = True,
                  dest: str = "output"):
    """``-o/--output PATH``: where the command writes (a file or a folder, as ``help`` says)."""
    return click.option("-o", "--output", dest, required=required,
                        type=click.Path(file_okay=file_okay, dir_okay=dir_okay), help=help)


def overwrite_option(help: str = "Replace an existing output."):
    """``--overwrite``: without it, a command that would replace a file stops (exit 2)."""
    return click.option("--overwrite", is_flag=True, help=help)


def check_overwrite(path, overwrite: bool):
    """Raise :class:`UsageError` when ``path`` exists and ``--overwrite`` was not given."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise UsageError(f"{path} exists; pass --overwrite to replace it")
    return path


def size_option(flag: str = "--size", default=None, help: str = "Size WxH.", *, low: int = 1,
                high: int = 16384, square: bool = False, dest: str | None = None, short: str | None = None):
    """A ``WxH`` option (``flag``), parsed by :class:`Size` into ``(W, H)`` (``N`` if ``square``)."""
    names = ([short] if short else []) + [flag] + ([dest] if dest else [])
    shown = None
    if default is not None:
        shown = "x".join(map(str, default)) if isinstance(default, (tuple, list)) else str(default)
    return click.option(*names, type=Size(low, high, square), default=shown, show_default=shown is not None,
                        help=help)


def threads_option(help: str = "Parallel workers (default: every CPU).", dest: str = "threads"):
    """``-j/--threads N`` (N >= 1): how many workers; what a worker is, ``help`` says."""
    return click.option("-j", "--threads", dest, type=click.IntRange(min=1), default=None, metavar="N",
                        help=help)


def deprecated_alias(old: str, new: str, dest: str, value=True, *, takes_value: bool = False, type=None):
    """A hidden ``old`` spelling of option ``new`` (parameter ``dest``): it still works, and warns.

    ``takes_value=False``: ``old`` is a flag that sets ``dest`` to ``value``; otherwise ``old``
    takes a value of ``type``. The value is applied by :func:`command_options`, after click has set
    ``dest`` from ``new`` or its default (an explicit ``new`` wins over the alias).
    """

    def remember(ctx, param, given):
        if given is None or given is False:
            return
        ctx.meta.setdefault("sgbake.aliases", []).append((old, new, dest, value if not takes_value else given))

    if takes_value:
        return click.option(old, f"_alias_{dest}", hidden=True, expose_value=False, callback=remember,
                            type=type, default=None)
    return click.option(old, f"_alias_{dest}", is_flag=True, hidden=True, expose_value=False,
                        callback=remember, default=False)


# ---------------------------------------------------------------------------------------------
# the run
# ---------------------------------------------------------------------------------------------

#: ``error.code`` of the JSON error object, by error class (the exit code follows the class).
ERROR_CODES = ((UsageError, "usage"), (InputError, "input"), (AssetError, "asset"),
               (EnvironmentError_, "environment"), (SgbakeError, "error"))


def error_code(exc: BaseException) -> str:
    for cls, code in ERROR_CODES:
        if isinstance(exc, cls):
            return code
    return "internal"


def error_object(command: str | None, code: str, message: str, path=None, exit_code: int = 1) -> dict:
    """The ``--json`` object of a failed command (``docs/cli.md``, "Errors")."""
    return {"command": command, "error": {"code": code, "message": message,
                                          "path": None if path is None else str(path)},
            "exit_code": int(exit_code)}


class Run:
    """What one command invocation reports: outputs, timings by stage, figures, messages."""

    def __init__(self, command: str, *, json_mode: bool = False, verbosity: int = 0,
                 progress_mode: str = "auto"):
        self.command = command
        self.json_mode = json_mode
        self.verbosity = verbosity  # -1 quiet, 0 normal, 1+ verbose
        self.progress_mode = progress_mode
        self.outputs: list[str] = []
        self.timings: dict[str, float] = {}
        self.figures: dict = {}
        self.warnings: list[dict] = []
        self._start = time.perf_counter()

    # -- reporting -------------------------------------------------------------------------
    def output(self, path) -> Path:
        """Record a file the command wrote (once, however often it is named); returns a Path."""
        if str(path) not in self.outputs:
            self.outputs.append(str(path))
        return Path(path)

    def record(self, **figures):
        """Record the command's own figures (errors, counts, what was skipped and why)."""
        self.figures.update(figures)

    def info(self, message: str):
        """A message on stderr, unless ``--quiet``."""
        if self.verbosity >= 0:
            click.echo(message, err=True)

    def debug(self, message: str):
        """A message on stderr with ``-v``."""
        if self.verbosity >= 1:
            click.echo(message, err=True)

    def warn(self, message: str, source: str = "sgbake", *, show: bool = True):
        """A warning: ``sgbake: warning: [source: ]message`` on stderr (unless quiet) and
        ``{"source", "message"}`` in the JSON summary's ``warnings``."""
        self.warnings.append({"source": source, "message": message})
        if show and self.verbosity >= 0:
            prefix = "" if source == "sgbake" else f"{source}: "
            click.echo(f"sgbake: warning: {prefix}{message}", err=True)

    def usd_diagnostics(self, diagnostics):
        """Report what :func:`sgbake.usd.diagnostics.capture` held, each distinct message once
        (a command may open a stage more than once): each with ``-v``, a count otherwise; every
        one in the JSON summary's ``warnings``. Status messages only with ``-vv``."""
        kept = [d for d in diagnostics if d.kind != "status" or self.verbosity >= 2]
        shown = list({(d.kind, d.message): d for d in kept}.values())
        for d in shown:
            self.warn(d.message, source="usd", show=self.verbosity >= 1)
        if shown and self.verbosity == 0:
            click.echo(f"sgbake: warning: USD reported {len(shown)} warning(s); -v shows them", err=True)

    @contextlib.contextmanager
    def stage(self, name: str):
        """Time a stage (accumulates if the same stage runs more than once)."""
        t0 = time.perf_counter()
        if self.verbosity >= 1:
            click.echo(f"[{self.command}] {name} ...", err=True)
        try:
            yield
        finally:
            self.timings[name] = self.timings.get(name, 0.0) + time.perf_counter() - t0

    def progress(self, total: int, label: str, unit: str = ""):
        """A progress reporter on stderr (:class:`sgbake.cli.progress.Progress`): call
        ``update(n, item=None)``; its form follows ``--progress``; silent with ``--quiet``."""
        from sgbake.cli.progress import Progress, resolve_mode

        return Progress(total, label, resolve_mode(self.progress_mode, self.verbosity), unit=unit)

    def summary(self) -> dict:
        timings = dict(self.timings)
        timings["total"] = time.perf_counter() - self._start
        out = {"command": self.command, "outputs": self.outputs, "timings": timings,
               "warnings": self.warnings}
        out.update(self.figures)
        return _jsonable(out)


@contextlib.contextmanager
def _interrupts_in_callbacks():
    """A KeyboardInterrupt raised inside a C callback (llvmlite's object-cache hook while numba
    compiles) cannot propagate: Python reports it through ``sys.unraisablehook`` (a traceback on
    stderr) and the command runs on. While the block runs such interrupts are kept, not printed;
    the list it yields is non-empty once one was, and the command then stops as interrupted."""
    import sys

    swallowed, previous = [], sys.unraisablehook

    def hook(unraisable):
        if isinstance(unraisable.exc_value, KeyboardInterrupt):
            swallowed.append(unraisable.exc_value)
        else:
            previous(unraisable)

    sys.unraisablehook = hook
    try:
        yield swallowed
    finally:
        sys.unraisablehook = previous


@contextlib.contextmanager
def _no_capture(into):
    yield into


def command_options(func):
    """Add ``--json``, ``-v``, ``-q``, ``--progress`` to a click command; run it inside a
    :class:`Run`.

    The decorated function takes ``run`` as its first argument and returns nothing (or an exit
    code). Errors are mapped here, once for every command; USD's diagnostics are captured here
    (:mod:`sgbake.usd.diagnostics`), so none reach stderr raw.
    """
    from sgbake.cli.progress import MODES

    @click.option("--json", "json_mode", is_flag=True,
                  help="Print one JSON object on stdout (the summary, or the error on failure).")
    @click.option("-v", "--verbose", count=True, help="More messages on stderr (repeatable).")
    @click.option("-q", "--quiet", is_flag=True, help="No progress or messages, only errors.")
    @click.option("--progress", "progress_mode", type=click.Choice(MODES), default="auto", show_default=True,
                  help="Progress on stderr: a bar (terminal), plain lines, JSON lines, or none.")
    @click.pass_context
    @functools.wraps(func)
    def wrapper(ctx, *args, json_mode=False, verbose=0, quiet=False, progress_mode="auto", **kwargs):
        try:
            from sgbake.usd.diagnostics import capture
        except Exception:  # noqa: BLE001  USD or the schemas are broken: run without the capture
            capture = _no_capture  # (a command that needs USD then fails with its own error)

        parent = ctx.find_root().obj or {}
        verbosity = -1 if (quiet or parent.get("quiet")) else verbose + parent.get("verbose", 0)
        command = ctx.command_path.split(" ", 1)[1] if " " in ctx.command_path else ctx.command_path
        run = Run(command, json_mode=json_mode, verbosity=verbosity, progress_mode=progress_mode)
        for old, new, dest, value in ctx.meta.get("sgbake.aliases", []):
            if ctx.get_parameter_source(dest) in (click.core.ParameterSource.DEFAULT, None):
                kwargs[dest] = value
            run.warn(f"{old} is deprecated; use {new}")

        def fail(code: str, message: str, exit_code: int, path=None, line=None):
            click.echo(line or f"sgbake: error: {message}", err=True)
            if json_mode:
                click.echo(json.dumps(error_object(command, code, message, path, exit_code)))
            ctx.exit(exit_code)

        diagnostics = []
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", SgbakeWarning)
                try:
                    with capture(diagnostics), _interrupts_in_callbacks() as swallowed:
                        code = func(run, *args, **kwargs)
                        if swallowed:  # Ctrl-C landed inside a C callback, which cannot raise it
                            raise KeyboardInterrupt
                finally:
                    run.usd_diagnostics(diagnostics)
                    for w in caught:  # the library's warnings about its inputs, before any error line
                        if issubclass(w.category, SgbakeWarning):
                            run.warn(str(w.message))
                        else:
                            run.debug(f"{w.category.__name__}: {w.message}")
        except SgbakeError as exc:
            fail(error_code(exc), exc.message, exc.exit_code, exc.path, line=f"sgbake: error: {exc}")
        except click.exceptions.Exit:
            raise
        except click.ClickException:
            raise
        except KeyboardInterrupt:
            fail("interrupted", "interrupted", 130, line="sgbake: interrupted")
        except OSError as exc:  # the file system said no (read-only, full, permissions): the user's to fix
            where = exc.filename if exc.filename is not None else None
            problem = exc.strerror or " ".join(str(exc).split()) or type(exc).__name__
            fail("io", problem, 1, where,
                 line=f"sgbake: error: {where}: {problem}" if where else f"sgbake: error: {problem}")
        except Exception as exc:  # an internal error: still one line unless -vv
            if verbosity >= 2:
                traceback.print_exc()
            message = " ".join(str(exc).split()) or type(exc).__name__
            fail("internal", f"{type(exc).__name__}: {message}", 1,
                 line=f"sgbake: internal error: {type(exc).__name__}: {message} (run with -vv for a traceback)")
        if json_mode:
            click.echo(json.dumps(run.summary(), indent=None, sort_keys=False))
        ctx.exit(int(code or 0))

    return wrapper


def allow_path_option(func):
    """``--allow-path DIR`` (repeatable): assets the layers name may also resolve under DIR, besides
    the scene's and the baked folder (:func:`sgbake.usd.assets.allowed`); put it under
    :func:`command_options`, so the command body runs with the folders allowed."""

    @click.option("--allow-path", "allow_paths", multiple=True, type=click.Path(file_okay=False),
                  help="A folder assets may resolve under besides the scene's and the baked folder (repeatable).")
    @functools.wraps(func)
    def wrapper(*args, allow_paths=(), **kwargs):
        from sgbake.usd.assets import allowed

        with allowed(allow_paths):
            return func(*args, **kwargs)

    return wrapper
