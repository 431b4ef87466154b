"""The property-name constants of ``sgbake.usd._spec`` name properties of its tables, and code
outside ``_spec`` spells no ``sgbake:`` USD property name of its own on the read paths."""

from __future__ import annotations

import re
from pathlib import Path

from sgbake.usd import _spec

ROOT = Path(__file__).resolve().parents[2] / "sgbake"


def _constants():
    return {k: v for k, v in vars(_spec).items()
            if k.isupper() and isinstance(v, str) and v.startswith("sgbake:") and v not in _spec.USER_INPUTS}


def test_every_constant_names_a_property():
    properties = {name for _, props, _ in _spec.SCHEMAS.values() for name in props}
    constants = _constants()
    assert set(constants.values()) <= properties and len(set(constants.values())) == len(constants)
    for name in properties:
        assert _spec.fallback(name) == next(p[name][2] for _, p, _ in _spec.SCHEMAS.values() if name in p)


def test_readers_use_the_constants():
    # The baked-layer readers (render path, validate) take every USD property name from _spec.
    names = set(_constants().values())
    for rel in ("render/scene_input.py", "scene/validate.py", "usd/layer.py"):
        text = (ROOT / rel).read_text()
        code = re.sub(r'"""(?:.|\n)*?"""', "", text)  # docstrings may name properties
        code = "\n".join(line.split("#")[0] for line in code.splitlines())
        code = re.sub(r'header\.get\("[^"]*"\)', "", code)  # EXR header keys are the files' own names
        spelt = {m for m in re.findall(r'"(sgbake:[A-Za-z:]+)"', code) if m in names}
        assert not spelt, f"{rel} spells {sorted(spelt)}; use sgbake.usd._spec's constants"
