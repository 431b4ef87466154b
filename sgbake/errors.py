"""Typed errors. The CLI turns each into a one-line message and an exit code, never a traceback.

``UsageError`` (a bad option or value) exits 2; every other ``SgbakeError`` exits 1.
Messages name the file (when there is one) and the offending value.
"""

from __future__ import annotations

import os


class SgbakeError(Exception):
    """Base class of every error sgbake raises on purpose."""

    exit_code = 1

    def __init__(self, message: str, path: str | os.PathLike | None = None):
        self.path = None if path is None else os.fspath(path)
        self.message = message
        super().__init__(self.__str__())

    def __str__(self) -> str:
        if self.path:
            return f"{self.path}: {self.message}"
        return self.message


class UsageError(SgbakeError):
    """A bad option, parameter value or combination of them (exit code 2)."""

    exit_code = 2


class InputError(SgbakeError):
    """An input file that cannot be used: missing, truncated, wrong type, NaN values, ..."""


class AssetError(SgbakeError):
    """A baked asset that does not meet the asset contract (wrong header, sizes, version)."""


class EnvironmentError_(SgbakeError):
    """A missing runtime component (OpenGL driver, glslangValidator, a Python package)."""


def check_range(name: str, value, low=None, high=None, *, integer: bool = False):
    """Raise :class:`UsageError` unless ``low <= value <= high``; return the value.

    One place for the parameter checks of the library functions, so messages read alike:
    ``roughness must be in [0, 1], got 1.5``.
    """
    import math

    try:
        number = int(value) if integer else float(value)
    except (TypeError, ValueError):
        raise UsageError(f"{name} must be a number, got {value!r}") from None
    if integer and number != value:
        raise UsageError(f"{name} must be a whole number, got {value!r}")
    if not integer and not math.isfinite(number):
        raise UsageError(f"{name} must be finite, got {value!r}")
    lo = "-inf" if low is None else f"{low:g}"
    hi = "inf" if high is None else f"{high:g}"
    if (low is not None and number < low) or (high is not None and number > high):
        raise UsageError(f"{name} must be in [{lo}, {hi}], got {value!r}")
    return number


class SgbakeWarning(UserWarning):
    """A problem with an input that does not stop the command (an 8-bit map taken as radiance
    after decoding sRGB, ...). Library code raises it with :func:`warn`; every command shows it as
    ``sgbake: warning: PATH: message`` and lists it in the ``--json`` summary's ``warnings``."""

    def __init__(self, message: str, path: str | os.PathLike | None = None):
        self.path = None if path is None else os.fspath(path)
        self.message = message
        super().__init__(f"{self.path}: {message}" if self.path else message)


def warn(message: str, path: str | os.PathLike | None = None):
    """Issue a :class:`SgbakeWarning` (the command line collects it; library callers see a Python
    warning they can filter or turn into an error)."""
    import warnings

    warnings.warn(SgbakeWarning(message, path), stacklevel=2)
