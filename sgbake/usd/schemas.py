"""Registration of sgbake's codeless USD API schemas (``schemas/``, shipped as package data).

USD builds its schema registry once, when the first stage (or ``Usd.SchemaRegistry``) is used, so
the plug-in must be registered before that: :mod:`sgbake.usd` calls :func:`register_schemas` when
it is imported, and every sgbake module that opens a stage imports :mod:`sgbake.usd` first.
Assets still read without the plug-in: every sgbake property is authored explicitly on the prim,
so a reader that never registers the schemas finds the same values by name (only the fallbacks
and ``HasAPI`` need the registry).
"""

from __future__ import annotations

import importlib.resources
import threading
from pathlib import Path

from sgbake.errors import EnvironmentError_
from sgbake.usd._spec import SCHEMAS

#: The API schema names, in the order of docs/asset-contract.md.
SCHEMA_NAMES = tuple(SCHEMAS)

_lock = threading.Lock()
_registered: list[str] | None = None


def schema_dir() -> Path:
    """The folder holding ``plugInfo.json``, ``schema.usda`` and ``generatedSchema.usda``."""
    root = importlib.resources.files("sgbake") / "_data" / "schemas"
    path = Path(str(root))
    if not (path / "plugInfo.json").is_file():
        # An editable checkout whose symlink did not survive: fall back to the top-level folder.
        alt = Path(__file__).resolve().parents[2] / "schemas"
        if (alt / "plugInfo.json").is_file():
            return alt
        raise EnvironmentError_("sgbake's schema plug-in (plugInfo.json) is missing; reinstall sgbake",
                                path)
    return path


def register_schemas() -> list[str]:
    """Register the plug-in with USD (idempotent); return the schema names USD now knows.

    Raises
    ------
    EnvironmentError_
        If the plug-in files are missing or USD does not know the schemas after registration
        (for example because the schema registry was built before this call and the plug-in was
        not yet registered: then the schemas are missing from prim definitions).
    """
    global _registered
    with _lock:
        if _registered is not None:
            return list(_registered)
        from pxr import Plug, Usd

        path = schema_dir()
        Plug.Registry().RegisterPlugins(str(path))
        registry = Usd.SchemaRegistry()
        known = [name for name in SCHEMA_NAMES
                 if registry.FindAppliedAPIPrimDefinition(name) is not None]
        missing = sorted(set(SCHEMA_NAMES) - set(known))
        if missing:
            raise EnvironmentError_(
                f"USD did not load the sgbake schemas {', '.join(missing)} (was a stage opened before "
                f"sgbake.usd was imported?)", path / "plugInfo.json")
        _registered = known
        return list(known)
