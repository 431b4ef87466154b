"""Options and reporting shared by every sgbake command (one place, as in rasterio's ``rio``).

Every command is decorated with :func:`command_options`, which adds ``--json``, ``-v/--verbose``
and ``-q/--quiet`` and hands the command a :class:`Run`. The run collects outputs, timings and the
command's own figures; with ``--json`` it prints them as one JSON object on stdout. Progress and
messages go to stderr, so stdout stays machine-readable. Typed errors become one line on stderr and
an exit code (2 for usage, 1 otherwise), never a traceback (``-vv`` shows one for internal errors).
"""

from __future__ import annotations

import contextlib
import functools
import json
import math
import sys
import time
import traceback
from pathlib import Path

import click

from sgbake.errors import SgbakeError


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


class Run:
    """What one command invocation reports: outputs, timings by stage, figures, messages."""

    def __init__(self, command: str, *, json_mode: bool = False, verbosity: int = 0):
        self.command = command
        self.json_mode = json_mode
        self.verbosity = verbosity  # -1 quiet, 0 normal, 1+ verbose
        self.outputs: list[str] = []
        self.timings: dict[str, float] = {}
        self.figures: dict = {}
        self._start = time.perf_counter()

    # -- reporting -------------------------------------------------------------------------
    def output(self, path) -> Path:
        """Record a file the command wrote; returns it as a Path."""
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

    def progress(self, total: int, label: str):
        """A progress reporter on stderr: call ``update(n)``; silent with ``--quiet``."""
        return _Progress(total, label, enabled=self.verbosity >= 0 and total > 1)

    def summary(self) -> dict:
        timings = dict(self.timings)
        timings["total"] = time.perf_counter() - self._start
        out = {"command": self.command, "outputs": self.outputs, "timings": timings}
        out.update(self.figures)
        return _jsonable(out)


class _Progress:
    """Minimal progress line on stderr (only when stderr is a terminal or verbose)."""

    def __init__(self, total: int, label: str, enabled: bool):
        self.total, self.label, self.done = max(int(total), 1), label, 0
        self.enabled = enabled and sys.stderr.isatty()
        self._last = 0.0

    def update(self, n: int = 1):
        self.done += n
        if not self.enabled:
            return
        now = time.perf_counter()
        if now - self._last > 0.2 or self.done >= self.total:
            self._last = now
            pct = 100.0 * self.done / self.total
            sys.stderr.write(f"\r{self.label}: {self.done}/{self.total} ({pct:.0f}%)")
            if self.done >= self.total:
                sys.stderr.write("\n")
            sys.stderr.flush()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        if self.enabled and self.done < self.total:
            sys.stderr.write("\n")


def command_options(func):
    """Add ``--json``, ``-v``, ``-q`` to a click command and run it inside a :class:`Run`.

    The decorated function takes ``run`` as its first argument and returns nothing (or an exit
    code). Errors are mapped here, once for every command.
    """

    @click.option("--json", "json_mode", is_flag=True, help="Print a JSON summary on stdout.")
    @click.option("-v", "--verbose", count=True, help="More messages on stderr (repeatable).")
    @click.option("-q", "--quiet", is_flag=True, help="No progress or messages, only errors.")
    @click.pass_context
    @functools.wraps(func)
    def wrapper(ctx, *args, json_mode=False, verbose=0, quiet=False, **kwargs):
        parent = ctx.find_root().obj or {}
        verbosity = -1 if (quiet or parent.get("quiet")) else verbose + parent.get("verbose", 0)
        run = Run(ctx.command_path.replace("sgbake ", "", 1), json_mode=json_mode, verbosity=verbosity)
        try:
            code = func(run, *args, **kwargs)
        except SgbakeError as exc:
            click.echo(f"sgbake: error: {exc}", err=True)
            ctx.exit(exc.exit_code)
        except click.exceptions.Exit:
            raise
        except click.ClickException:
            raise
        except KeyboardInterrupt:
            click.echo("sgbake: interrupted", err=True)
            ctx.exit(130)
        except Exception as exc:  # an internal error: still one line unless -vv
            if verbosity >= 2:
                traceback.print_exc()
            message = " ".join(str(exc).split()) or type(exc).__name__
            click.echo(f"sgbake: internal error: {type(exc).__name__}: {message} "
                       f"(run with -vv for a traceback)", err=True)
            ctx.exit(1)
        if json_mode:
            click.echo(json.dumps(run.summary(), indent=None, sort_keys=False))
        ctx.exit(int(code or 0))

    return wrapper
