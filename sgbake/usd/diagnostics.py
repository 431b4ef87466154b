"""Capture USD's diagnostics (``TF_WARN``, ``TF_STATUS``, unhandled ``TF_ERROR``) as data.

USD prints its warnings straight to stderr (``Warning: in _ReportErrors at line ... of stage.cpp
-- Could not open asset ...``). The command line wants them as its own messages instead: counted,
shown as ``sgbake: warning: ...`` with ``-v`` and listed in the ``--json`` summary. ::

    with capture() as diagnostics:
        stage = Usd.Stage.Open(path)
    for d in diagnostics:
        print(d.kind, d.message)

The capture is a ``pxr.Tf.DiagnosticTrap`` (USD 25.05 and later): diagnostics posted on the
calling thread while it is open are held, read and dismissed when it closes, so nothing is
reposted to stderr. Errors that USD's Python bindings turn into ``Tf.ErrorException`` still raise
as before (the binding's own error mark sees them first); the trap only holds what would otherwise
be printed. Diagnostics posted on other threads are outside the trap and print as USD prints them.
When ``pxr`` cannot be imported or has no ``DiagnosticTrap``, :func:`capture` records nothing.
"""

from __future__ import annotations

import contextlib
import dataclasses
import re

#: USD appends the stage's address to stage-open warnings (``<0x55af3fd28110>``): not useful in a
#: message and different on every run.
_ADDRESS = re.compile(r"\s*<0x[0-9a-fA-F]+>")


@dataclasses.dataclass(frozen=True)
class Diagnostic:
    """One USD diagnostic: ``kind`` is ``warning``, ``status`` or ``error``."""

    kind: str
    message: str
    source: str = ""

    def to_json(self) -> dict:
        return {"kind": self.kind, "message": self.message, "source": self.source}


def _message(diagnostic) -> str:
    return _ADDRESS.sub("", " ".join(str(diagnostic.commentary).split()))


def _source(diagnostic) -> str:
    # "pxrInternal_v0_26_11__pxrReserved__::UsdStage::_ReportErrors" -> "UsdStage::_ReportErrors"
    return re.sub(r"^pxrInternal_[^:]*::", "", str(diagnostic.sourceFunction or ""))


class Diagnostics(list):
    """The diagnostics a :func:`capture` held, in the order USD posted them (a list)."""

    def warnings(self) -> list:
        return [d for d in self if d.kind in ("warning", "error")]


@contextlib.contextmanager
def capture(into: Diagnostics | None = None):
    """Hold USD's diagnostics posted on this thread while open; yields a :class:`Diagnostics`
    list, filled when the block exits (also when it raises). ``into`` appends to a list of the
    caller's (several captures feeding one report)."""
    found = Diagnostics() if into is None else into
    try:
        from pxr import Tf

        trap_type = Tf.DiagnosticTrap
    except (ImportError, AttributeError):
        yield found
        return
    with trap_type() as trap:
        try:
            yield found
        finally:
            for kind, items in (("error", trap.GetErrors()), ("warning", trap.GetWarnings()),
                                ("status", trap.GetStatuses())):
                found.extend(Diagnostic(kind, _message(d), _source(d)) for d in items)
            trap.Clear()
