"""Progress of a command on stderr: a tqdm bar on a terminal, plain or JSON lines elsewhere.

``--progress`` picks the form (every command has it, see :mod:`sgbake.cli.options`):

* ``auto`` (default): ``bar`` when stderr is a terminal, else ``lines``;
* ``bar``: a tqdm bar with the label, the item being worked on (a bake's stage name), the count,
  elapsed time and ETA;
* ``lines``: one plain line at most every :data:`LINE_INTERVAL` seconds and one at the end,
  ``sgbake: bake: 2/4 stages (50%), last lighting, elapsed 3.1 s, eta 3.1 s`` (a log file or a CI console);
* ``json``: the same events as JSON objects, one a line, on stderr (stdout keeps the one summary
  object): ``{"progress": "bake", "done": 2, "total": 4, "item": "lighting", "elapsed": 3.1,
  "eta": 3.1}``;
* ``none``: nothing. ``-q`` means ``none`` whatever ``--progress`` says.

A reporter counts up to ``total`` with ``update(n, item=None)``; the ETA assumes the remaining units
take as long as the finished ones did on average (tqdm's estimate, smoothed by tqdm on a bar).
Used as a context manager, a reporter that exits without an error calls :meth:`Progress.finish`:
the last line then reads 100 % even where ``total`` was an estimate.
"""

from __future__ import annotations

import json
import sys
import time

MODES = ("auto", "bar", "lines", "json", "none")

#: Seconds between two plain or JSON lines (the first and the last event always print).
LINE_INTERVAL = 5.0


def resolve_mode(mode: str, verbosity: int, stream=None) -> str:
    """The form a reporter takes: ``none`` when quiet, ``auto`` decided by the stream."""
    stream = sys.stderr if stream is None else stream
    if verbosity < 0 or mode == "none":
        return "none"
    if mode == "auto":
        isatty = getattr(stream, "isatty", None)
        return "bar" if isatty is not None and isatty() else "lines"
    return mode


def _seconds(value: float) -> str:
    return f"{value:.1f} s" if value < 120 else f"{value / 60:.1f} min"


class Progress:
    """Counts units of work and reports them on ``stream`` in the chosen ``mode``.

    Parameters
    ----------
    total : int
        Units of the whole job (stages, rows, samples); the count never shows more than this.
    label : str
        What is counted, first on every line (``bake``, ``reference``).
    mode : str
        One of :data:`MODES` except ``auto`` (see :func:`resolve_mode`).
    """

    def __init__(self, total: int, label: str, mode: str = "lines", stream=None,
                 interval: float = LINE_INTERVAL, unit: str = ""):
        self.total = max(int(total), 0)
        self.label = label
        self.mode = mode
        self.unit = unit
        self.done = 0
        self.item = None
        self.stream = sys.stderr if stream is None else stream
        self.interval = interval
        self._start = time.perf_counter()
        self._last_line = None
        self._last_state = None
        self._closed = False
        self._bar = None
        if mode == "bar":
            from tqdm import tqdm

            self._bar = tqdm(total=self.total, desc=label, file=self.stream, unit=unit or "it",
                             dynamic_ncols=True, leave=True,
                             bar_format="{desc}: {percentage:3.0f}%|{bar}| {n_fmt}/{total_fmt} "
                                        "{postfix} [{elapsed}<{remaining}]")

    # -- counting ---------------------------------------------------------------------------
    def update(self, n: int = 1, item: str | None = None):
        """``n`` more units are done; ``item`` names what just finished or runs now."""
        self.done += int(n)
        if item is not None:
            self.item = str(item)
        if self._bar is not None:
            if item is not None:
                self._bar.set_postfix_str(self.item, refresh=False)
            self._bar.update(int(n))
            return
        if self.mode in ("lines", "json"):
            now = time.perf_counter()
            finished = bool(self.total) and self.done >= self.total
            if self._last_line is None or finished or now - self._last_line >= self.interval:
                self._emit(now)

    def __call__(self, n: int = 1):
        """A reporter is also a callable ``progress(n)`` (the library's other convention)."""
        self.update(n)

    # -- figures ----------------------------------------------------------------------------
    def elapsed(self) -> float:
        return time.perf_counter() - self._start

    def eta(self) -> float | None:
        """Seconds left at the mean rate so far; None before the first unit."""
        if not self.done or not self.total:
            return None
        return self.elapsed() / self.done * max(self.total - self.done, 0)

    def event(self) -> dict:
        """The current state as a JSON-ready dict (the ``json`` mode's line)."""
        eta = self.eta()
        return {"progress": self.label, "done": self.done, "total": self.total, "item": self.item,
                "elapsed": round(self.elapsed(), 3), "eta": None if eta is None else round(eta, 3)}

    def line(self) -> str:
        """The current state as a plain line (the ``lines`` mode)."""
        pct = 100.0 * self.done / self.total if self.total else 100.0
        eta = self.eta()
        unit = f" {self.unit}" if self.unit else ""
        text = f"sgbake: {self.label}: {self.done}/{self.total}{unit} ({min(pct, 100.0):.0f}%)"
        if self.item:
            text += f", last {self.item}"
        text += f", elapsed {_seconds(self.elapsed())}"
        if eta is not None and self.done < self.total:
            text += f", eta {_seconds(eta)}"
        return text

    def _emit(self, now: float):
        self._last_line = now
        self._last_state = (self.done, self.total)
        text = json.dumps(self.event()) if self.mode == "json" else self.line()
        self.stream.write(text + "\n")
        self.stream.flush()

    # -- lifetime ---------------------------------------------------------------------------
    def finish(self):
        """The work is complete: the total becomes the count (a total given in advance may be an
        estimate, e.g. an SSDF's rays before the horizon test) and the last state is shown."""
        self.total = self.done
        if self._bar is not None:
            self._bar.total = self.done
            self._bar.refresh()
        elif self.mode in ("lines", "json") and self._last_state != (self.done, self.total):
            self._emit(time.perf_counter())

    def close(self):
        if self._closed:
            return
        self._closed = True
        if self._bar is not None:
            self._bar.close()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, *exc):
        if exc_type is None and not self._closed:
            self.finish()
        self.close()
