"""``sgbake doctor``: check the environment and say what is missing and how to install it."""

from __future__ import annotations

import importlib
import shutil
import subprocess

import click

from sgbake.cli.options import command_options
from sgbake.errors import EnvironmentError_

APT = "apt-get install -y libegl1 libgl1 libgl1-mesa-dri libopengl0 libfontconfig1 libx11-6 glslang-tools"


def _check_module(name: str, pip_name: str):
    try:
        module = importlib.import_module(name)
    except Exception as exc:  # ImportError, or a missing system library behind it
        return False, f"cannot import {name}: {exc}", f"pip install {pip_name}"
    version = getattr(module, "__version__", getattr(module, "VERSION", ""))
    return True, f"{name} {version}".strip(), ""


def _check_usd_schemas():
    try:
        from sgbake.usd.schemas import register_schemas, SCHEMA_NAMES
    except ImportError as exc:
        return False, f"sgbake USD schema module missing: {exc}", "reinstall sgbake"
    try:
        registered = register_schemas()
    except Exception as exc:
        return False, f"schema registration failed: {exc}", "pip install usd-core; reinstall sgbake"
    return True, f"schemas registered: {', '.join(registered or SCHEMA_NAMES)}", ""


def _check_egl():
    try:
        from sgbake.glsl.context import create_context
    except ImportError as exc:
        return False, f"sgbake GL module missing: {exc}", "reinstall sgbake"
    try:
        ctx = create_context()
    except EnvironmentError_ as exc:
        return False, str(exc), APT
    try:
        info = ctx.info
        return True, f"EGL: {info.get('GL_RENDERER', '?')} (GL {ctx.version_code})", ""
    finally:
        ctx.release()


def _check_glslang():
    exe = shutil.which("glslangValidator")
    if exe is None:
        return False, "glslangValidator not found", "apt-get install -y glslang-tools"
    out = subprocess.run([exe, "--version"], capture_output=True, text=True)
    first = (out.stdout.splitlines() or ["?"])[0]
    return True, f"glslangValidator: {first.strip()}", ""


def _check_embree():
    try:
        import numpy as np
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh
    except Exception as exc:
        return False, f"cannot import embreex: {exc}", "pip install embreex"
    scene = rtcore_scene.EmbreeScene()
    tri = np.array([[[0, 0, 1], [1, 0, 1], [0, 1, 1]]], dtype=np.float32)
    TriangleMesh(scene, tri)
    hit = scene.run(np.array([[0.2, 0.2, 0]], np.float32), np.array([[0, 0, 1]], np.float32))
    if hit[0] != 0:
        return False, "embreex: test ray missed", ""
    # the bake's own tracer: 16-ray packets through embreex's libembree4, else embreex's run
    from sgbake.visibility.rays import RayScene
    from sgbake.scene.procedural import grid_plane

    tracer = RayScene([grid_plane(1.0, 1)]).tracer
    return True, f"embreex: a test ray hit its triangle; bake tracer: {tracer}", ""


CHECKS = (
    ("numpy", lambda: _check_module("numpy", "numpy")),
    ("numba", lambda: _check_module("numba", "numba")),
    ("OpenImageIO", lambda: _check_module("OpenImageIO", "openimageio")),
    ("usd-core", lambda: _check_module("pxr.Usd", "usd-core")),
    ("nlopt", lambda: _check_module("nlopt", "nlopt")),
    ("pymeshlab", lambda: _check_module("pymeshlab", "pymeshlab  (and apt: libgl1 libopengl0 libfontconfig1 libx11-6)")),
    ("xatlas", lambda: _check_module("xatlas", "xatlas")),
    ("usd schemas", _check_usd_schemas),
    ("embree", _check_embree),
    ("egl", _check_egl),
    ("glslang", _check_glslang),
)


@click.command()
@command_options
def doctor(run):
    """Check OpenImageIO, USD schema registration, an EGL context, Embree and glslang."""
    results = {}
    missing = 0
    for name, check in CHECKS:
        try:
            ok, detail, fix = check()
        except Exception as exc:  # a check must never crash the doctor
            ok, detail, fix = False, f"{type(exc).__name__}: {exc}", ""
        results[name] = {"ok": ok, "detail": detail, "fix": fix}
        missing += not ok
        if not run.json_mode and run.verbosity >= 0:
            mark = "ok  " if ok else "MISSING"
            click.echo(f"{mark:8s}{name:14s}{detail}" + (f"\n        fix: {fix}" if fix and not ok else ""))
    run.record(checks=results, missing=missing)
    return 1 if missing else 0
