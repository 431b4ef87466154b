"""Fixtures of the CLI tests: real inputs (a tiny example scene, its bake, meshes, an env map) made
once per session, the command tree read from the click objects, and one way to invoke sgbake.

Tests call ``sgbake("render", layer, "-o", out, "--size", "32x24")``: the literal command name and
option strings in the call are what ``test_option_coverage.py`` reads to find the options a test
uses. A test marked ``@every_command`` runs for every command (shared options).
"""

from __future__ import annotations

import json
import shutil

import click
import pytest
from click.testing import CliRunner

#: The smallest bake settings every stage accepts (seconds per bake at example detail 0.25).
TINY = ["--lobes", "2", "--base-size", "16", "--brdf-resolution", "4x4", "--brdf-lobes", "2",
        "--ssdf-resolution", "4", "--visibility", "vertex"]


def command_tree():
    """``{"bake": command, "glsl bundle": command, ...}``: every leaf command of ``sgbake``, from
    the click objects (a new command appears here once its module is listed in COMMANDS)."""
    from sgbake.cli import cli

    out = {}

    def walk(group, prefix):
        ctx = click.Context(group)
        for name in group.list_commands(ctx):
            cmd = group.get_command(ctx, name)
            path = f"{prefix} {name}".strip()
            if isinstance(cmd, click.Group):
                walk(cmd, path)
            else:
                out[path] = cmd

    walk(cli, "")
    return out


COMMANDS = sorted(command_tree())

#: Parametrize a test over every leaf command (``command`` is e.g. ``"glsl bundle"``).
every_command = pytest.mark.parametrize("command", COMMANDS)


class Result:
    """What one invocation gave: exit code, stdout, stderr, and stdout's JSON object if any."""

    def __init__(self, res):
        self.exit_code = res.exit_code
        self.stdout = res.stdout
        self.stderr = res.stderr
        self.exception = res.exception

    @property
    def json(self) -> dict:
        lines = [line for line in self.stdout.splitlines() if line.strip()]
        assert len(lines) == 1, f"expected one JSON line on stdout, got {self.stdout!r}"
        return json.loads(lines[0])

    def __repr__(self):
        return f"<exit {self.exit_code}; stdout {self.stdout[-400:]!r}; stderr {self.stderr[-800:]!r}>"


def sgbake(*args) -> Result:
    """Run ``sgbake ARGS...`` in this process (click's runner: stdout and stderr apart)."""
    from sgbake.cli import cli

    res = CliRunner().invoke(cli, [str(a) for a in args], prog_name="sgbake")
    if res.exception is not None and not isinstance(res.exception, SystemExit):
        raise res.exception
    return Result(res)


@pytest.fixture(scope="session")
def spheres(tmp_path_factory):
    """The spheres example at detail 0.25 (a folder: scene.usda, sky.exr). Copy before editing."""
    from sgbake.scene.examples import build_example

    root = tmp_path_factory.mktemp("spheres")
    return build_example("spheres", root, detail=0.25)


@pytest.fixture(scope="session")
def baked(spheres, tmp_path_factory):
    """The spheres example baked with :data:`TINY` options: the layer's path."""
    out = tmp_path_factory.mktemp("baked")
    r = sgbake("bake", spheres, "-o", out, *TINY, "-q")
    assert r.exit_code == 0, r
    return out / "scene.sgbake.usda"


def copy_tree(src, dst):
    shutil.copytree(src, dst)
    return dst


@pytest.fixture(scope="session")
def sky(spheres):
    """A real lat-long EXR (the spheres example's sky)."""
    return spheres.parent / "sky.exr"


@pytest.fixture(scope="session")
def meshes(tmp_path_factory):
    """``(ground.ply, block.obj)``: a plane with a box on it, as real mesh files."""
    from sgbake.io.meshes import write_mesh
    from sgbake.scene.procedural import plane_with_box

    root = tmp_path_factory.mktemp("meshes")
    ground, block = plane_with_box(4)
    return write_mesh(ground, root / "ground.ply"), write_mesh(block, root / "block.obj")
