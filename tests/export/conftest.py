"""Fixtures of the engine-output tests: the independent KTX2 reader (ktx-parse under node) and
two tiny bakes (the studio example in the texel domain, the spheres example in the vertex domain)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

NODE_DIR = Path(__file__).resolve().parent / "node"

#: The smallest settings every stage accepts (as tests/scene's TINY), so each bake takes seconds.
TINY = dict(lobes=2, base_size=16, brdf_resolution=(4, 4), brdf_lobes=2, ssdf_resolution=4)


def _missing(reason: str):
    """Skip, except under CI=true, where a missing reader is a failure (as the GL tests do)."""
    if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
        pytest.fail(f"required under CI: {reason}")
    pytest.skip(reason)


class NodeReader:
    """``read(path, out_dir) -> (container JSON, [level bytes])`` through tests/export/node/readback.mjs."""

    def __init__(self, node: str):
        self.node = node

    def read(self, path, out_dir):
        out_dir = Path(out_dir)
        proc = subprocess.run([self.node, str(NODE_DIR / "readback.mjs"), str(path), str(out_dir)],
                              capture_output=True, text=True, timeout=120)
        assert proc.returncode == 0, proc.stderr
        info = json.loads(proc.stdout)
        levels = [(out_dir / f"level{m}.bin").read_bytes() for m in range(info["levelCount"])]
        return info, levels


@pytest.fixture(scope="session")
def ktx_parse() -> NodeReader:
    node = shutil.which("node")
    if node is None:
        _missing("node not found (scripts/setup installs nodejs)")
    if not (NODE_DIR / "node_modules" / "ktx-parse" / "package.json").exists():
        _missing("ktx-parse not installed (scripts/setup runs npm ci in tests/export/node)")
    return NodeReader(node)


def spec_levels(info, levels, dtype, channels):
    """Level bytes laid out as the KTX 2.0 specification stores them (section 3.9: layers, then
    faces, then rows from y = 0, no padding) -> ``(layers, faces, height, width, channels)``."""
    out = []
    for m, raw in enumerate(levels):
        w, h = max(1, info["pixelWidth"] >> m), max(1, info["pixelHeight"] >> m)
        shape = (max(1, info["layerCount"]), info["faceCount"], h, w, channels)
        out.append(np.frombuffer(raw, dtype).reshape(shape))
    return out


def _bake(name, root, **options):
    from tests.conftest import bake_example

    return bake_example(name, root, dict(TINY, **options))


@pytest.fixture(scope="session")
def studio_texel(tmp_path_factory):
    """The studio example baked with texel-domain SSDFs (its floor and torus are Meshes)."""
    return _bake("studio", tmp_path_factory.mktemp("export"), visibility="texel")


@pytest.fixture(scope="session")
def spheres_vertex(tmp_path_factory):
    """The spheres example baked with vertex-domain SSDFs."""
    return _bake("spheres", tmp_path_factory.mktemp("export"), visibility="vertex")
