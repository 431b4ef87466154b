"""Shared fixtures: the shared test data beside the checkout, and a real OpenGL harness."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def shared_data_dir() -> Path | None:
    """``../shared/data`` beside the checkout (or ``$SGBAKE_SHARED_DATA``), if present."""
    env = os.environ.get("SGBAKE_SHARED_DATA")
    path = Path(env) if env else ROOT.parent / "shared" / "data"
    return path if path.is_dir() else None


def in_ci() -> bool:
    return os.environ.get("CI", "").lower() in ("1", "true", "yes")


@pytest.fixture(scope="session")
def shared_data() -> Path:
    path = shared_data_dir()
    if path is None:
        pytest.skip("../shared/data is not present")
    return path


def envmap_paths():
    """The shared environment maps (empty list when the data is absent)."""
    path = shared_data_dir()
    return sorted((path / "envmaps").glob("*.hdr")) if path else []


def require_or_skip(reason: str):
    """Skip, except under CI=true where a missing GL driver or glslang is a failure."""
    if in_ci():
        pytest.fail(f"required under CI: {reason}")
    pytest.skip(reason)


@pytest.fixture(scope="session")
def gl():
    """A :class:`sgbake.glsl.harness.Harness` on a real OpenGL 4.5 context (Mesa llvmpipe, EGL)."""
    from sgbake.errors import EnvironmentError_
    from sgbake.glsl.harness import Harness

    try:
        harness = Harness()
    except EnvironmentError_ as exc:
        require_or_skip(f"no OpenGL context: {exc}")
    yield harness
    harness.release()


@pytest.fixture(scope="session")
def glslang() -> str:
    import shutil

    exe = shutil.which("glslangValidator")
    if exe is None:
        require_or_skip("glslangValidator not found (apt-get install glslang-tools)")
    return exe


def bake_example(name: str, root: Path, options: dict):
    """``sgbake example NAME`` at detail 0.25 baked in process under ``root`` with the
    ``BakeOptions`` fields ``options``; the bake's report (its ``layer`` the baked layer)."""
    from sgbake.scene.bake import bake_scene
    from sgbake.scene.examples import build_example
    from sgbake.scene.plan import BakeOptions

    scene = build_example(name, root / "scenes" / name, detail=0.25)
    return bake_scene(scene, root / "baked" / name, BakeOptions(**options), jobs=1)
