"""Content hashes of the files a baked layer names: recorded when the layer is written, checked
by ``sgbake validate`` and before ``sgbake render`` reads anything.

The layer's ``customLayerData["sgbake"]["assets"]`` is a JSON object mapping each asset path as
the layer writes it (``./assets/<label>-<key16>/<file>``) to ``{"sha256": hex, "bytes": n}``. A file
that was flipped, cut, replaced or deleted no longer matches; since the layer is written after its
assets and renamed into place in one step, a complete bake always has matching hashes. Hashing
reads every byte once (about 2 ms per MB here), through USD's asset resolver, so a usdz member is
checked as a file is. A layer without the table (written before it existed) is not checked.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

#: ``customLayerData["sgbake"]`` key of the table.
KEY = "assets"

CHUNK_BYTES = 1 << 20


def file_digest(path) -> dict:
    """``{"sha256", "bytes"}`` of a local file."""
    h = hashlib.sha256()
    size = 0
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(CHUNK_BYTES), b""):
            h.update(block)
            size += len(block)
    return {"sha256": h.hexdigest(), "bytes": size}


def asset_paths(overs: dict) -> list:
    """Every non-empty asset value of a baked layer's overs (``prim path -> (schema, values)`` or a
    list of such pairs, as :func:`sgbake.usd.layer.write_baked_layer` takes them), sorted."""
    from sgbake.usd._spec import SCHEMAS

    found = set()
    for entry in overs.values():
        for schema, values in (entry if isinstance(entry, list) else [entry]):
            props = SCHEMAS[schema][1]
            for name, value in values.items():
                if name in props and props[name][0] == "asset" and value:
                    found.add(str(value))
    return sorted(found)


def digest_table(overs: dict, layer_path) -> str:
    """The JSON table of every asset the overs name, hashed from the files beside ``layer_path``."""
    folder = Path(layer_path).parent
    table = {}
    for written in asset_paths(overs):
        if "://" in written or Path(written).is_absolute():
            continue  # only files of the baked folder are the bake's own
        table[written] = file_digest(folder / written)
    return json.dumps(table, sort_keys=True)


def recorded(data: dict):
    """The table of a layer's ``customLayerData["sgbake"]`` (None when it has none); a table that
    is not a JSON object of ``{"sha256", "bytes"}`` entries raises ``ValueError``."""
    text = data.get(KEY)
    if text is None:
        return None
    table = json.loads(text) if isinstance(text, str) else text
    if not isinstance(table, dict) or not all(
            isinstance(v, dict) and isinstance(v.get("sha256"), str) and isinstance(v.get("bytes"), int)
            for v in table.values()):
        raise ValueError("the asset hash table is not an object of {sha256, bytes} entries")
    return table


def check(written: str, resolved, table: dict):
    """The problem with one asset against the table (a message), or None when it matches.

    ``written`` is the path as the layer names it, ``resolved`` what USD's resolver made of it.
    """
    from sgbake.errors import SgbakeError
    from sgbake.usd import assets

    entry = table.get(written)
    if entry is None:
        return "has no recorded content hash (the layer was edited after the bake?)"
    try:
        with assets.local_file(resolved) as local:
            found = file_digest(local)
    except (SgbakeError, OSError) as exc:
        return f"cannot be read to check its content hash: {getattr(exc, 'message', None) or exc}"
    if found["bytes"] != entry["bytes"]:
        return f"has {found['bytes']} bytes, the bake wrote {entry['bytes']} (damaged or replaced; bake again)"
    if found["sha256"] != entry["sha256"]:
        return "does not match the content hash the bake recorded (damaged or replaced; bake again)"
    return None
