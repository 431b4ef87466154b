"""Typed, frozen parameter records: one per stage, owned by the stage's package.

A record is the one place where a stage's defaults and limits live. Commands and the planner
build records, stage tasks take records, and the cache keys a stage by its record's
:meth:`StageParams.key_params`. Each field states, in its metadata, the command-line option that
sets it and the range it accepts, so every command that sets the field checks it the same way::

    @dataclasses.dataclass(frozen=True)
    class BrdfTableParams(StageParams):
        lobes: int = option(3, "--brdf-lobes", 1, 4, integer=True, help="lobes per texel")

``check()`` raises :class:`sgbake.errors.UsageError` naming the option (exit code 2 at the CLI).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math

from sgbake.errors import UsageError, check_range


def option(default, flag: str, low=None, high=None, *, integer: bool = False, choices=None,
           help: str = "", optional: bool = False):
    """A record field with its command-line ``flag`` and accepted range (or ``choices``).

    ``optional=True`` lets the value be ``None`` (meaning "let the stage choose"); a value that is
    set is still range-checked.
    """
    meta = {"flag": flag, "low": low, "high": high, "integer": integer,
            "choices": tuple(choices) if choices is not None else None, "help": help,
            "optional": optional}
    return dataclasses.field(default=default, metadata=meta)


def _check_field(f: dataclasses.Field, value):
    meta = f.metadata
    if not meta:
        return
    flag = meta["flag"]
    if value is None:
        if meta["optional"]:
            return
        raise UsageError(f"{flag} must be set")
    if meta["choices"] is not None:
        if value not in meta["choices"]:
            raise UsageError(f"{flag} must be one of {', '.join(map(str, meta['choices']))}, got {value!r}")
        return
    values = value if isinstance(value, (tuple, list)) else (value,)
    for v in values:
        if isinstance(v, bool) or (not meta["integer"] and isinstance(v, str)):
            raise UsageError(f"{flag} must be a number, got {v!r}")
        check_range(flag, v, meta["low"], meta["high"], integer=meta["integer"])


def _plain(value):
    """JSON-ready form of a field value (tuples become lists, floats stay floats)."""
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    if isinstance(value, float) and math.isfinite(value) and value == int(value) and abs(value) < 2**53:
        return float(value)
    return value


def check_as(record, flags: dict):
    """``record.check()``, with the option names of ``flags`` (``{"--lobes": "--brdf-lobes"}``)
    in the message: a command that sets a record's field under another flag reports that flag."""
    try:
        return record.check()
    except UsageError as exc:
        message = str(exc)
        for old, new in flags.items():
            if message.startswith(old + " ") or f" {old} " in message or message.endswith(f" {old}"):
                message = message.replace(old, new, 1)
                break
        raise UsageError(message) from None


@dataclasses.dataclass(frozen=True)
class StageParams:
    """Base of the stage records: range checks from field metadata, JSON and a stable hash.

    Subclasses add fields with :func:`option` (checked) or plain fields (not options), and may
    extend :meth:`check` for rules across fields (call ``super().check()`` first).
    """

    def check(self):
        """Raise :class:`UsageError` naming the option of the first bad field; return ``self``."""
        for f in dataclasses.fields(self):
            _check_field(f, getattr(self, f.name))
        return self

    def replace(self, **changes):
        """A checked copy with ``changes`` applied."""
        return dataclasses.replace(self, **changes).check()

    def to_json(self) -> dict:
        """Every field, JSON-ready (for ``--json`` summaries and the layer's recorded options)."""
        return {f.name: _plain(getattr(self, f.name)) for f in dataclasses.fields(self)}

    def key_params(self) -> dict:
        """The fields that decide the stage's output (the cache key's ``params``); by default
        all of them. A record overrides this to leave out fields that change nothing in the
        output (a worker count, say)."""
        return self.to_json()

    def digest(self) -> str:
        """sha256 of the record's class name and :meth:`key_params` (canonical JSON)."""
        doc = {"record": type(self).__name__, "params": self.key_params()}
        return hashlib.sha256(json.dumps(doc, sort_keys=True, separators=(",", ":")).encode()).hexdigest()

    @classmethod
    def field_help(cls, name: str) -> str:
        """``help`` of field ``name`` with its range and default, for ``--help`` texts."""
        f = {f.name: f for f in dataclasses.fields(cls)}[name]
        meta = f.metadata
        bits = [meta.get("help", "")]
        if meta.get("choices"):
            bits.append(f"one of {', '.join(map(str, meta['choices']))}")
        elif meta.get("low") is not None or meta.get("high") is not None:
            lo = "-inf" if meta["low"] is None else f"{meta['low']:g}"
            hi = "inf" if meta["high"] is None else f"{meta['high']:g}"
            bits.append(f"range [{lo}, {hi}]")
        if f.default is not None and f.default is not dataclasses.MISSING:
            default = f.default
            if isinstance(default, tuple):
                default = "x".join(map(str, default))
            bits.append(f"default {default}")
        return "; ".join(b for b in bits if b)

    @classmethod
    def default(cls, name: str):
        """The default of field ``name`` (for click options that take it from the record)."""
        return {f.name: f for f in dataclasses.fields(cls)}[name].default
