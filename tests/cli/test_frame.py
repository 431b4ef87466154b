"""The shared frame on every command: ``--json`` on failure, ``-q``, ``-v``, ``--progress``, one
error line; the WxH parser; deprecated aliases; USD diagnostics as sgbake warnings."""

from __future__ import annotations

import subprocess
import sys

import click
import pytest
from click.testing import CliRunner
from hypothesis import given, settings, strategies as st

from sgbake.cli.options import (
    command_options, deprecated_alias, parse_size, size_option, threads_option)
from sgbake.errors import UsageError

from .conftest import COMMANDS, every_command, sgbake

#: A cheap invocation of each command that fails with a typed error: (arguments, exit code, code).
#: None: the command has no input that can be wrong (it runs instead).
FAILING = {
    "bake": (["bake", "missing.usda", "-o", "out"], 1, "input"),
    "brdf": (["brdf", "--lobes", "9", "-o", "x.exr"], 2, "usage"),
    "doctor": None,
    "example": (["example", "no-such-example", "-o", "out"], 2, "usage"),
    "glsl bundle": (["glsl", "bundle", "missing.glsl", "-o", "x.glsl"], 1, "input"),
    "glsl path": None,
    "package": (["package", "missing.usda", "-o", "x.usdz"], 1, "input"),
    "light": (["light", "missing.exr", "-o", "out"], 1, "input"),
    "render": (["render", "missing.usda", "-o", "x.png"], 1, "input"),
    "scene": (["scene", "--env", "missing.exr", "--mesh", "missing.ply", "-o", "x.usda"], 1, "input"),
    "ssdf": (["ssdf", "missing.ply", "-o", "out"], 1, "input"),
    "spheres": (["spheres", "missing.ply", "-o", "x.usda"], 1, "input"),
    "validate": (["validate", "missing.usda", "-o", "exists.txt"], 2, "usage"),
    "view": (["view", "missing.usda", "-o", "page"], 1, "input"),
}


def test_failing_table_lists_every_command():
    # a new command needs its row (None when nothing it reads can be wrong)
    assert set(FAILING) >= set(COMMANDS)


@every_command
def test_parse_error_is_one_line_and_a_json_error_object(command):
    r = sgbake(*command.split(), "--no-such-option", "--json")
    assert r.exit_code == 2
    doc = r.json
    assert doc["command"] == command and doc["exit_code"] == 2
    assert doc["error"]["code"] == "usage" and "--no-such-option" in doc["error"]["message"]
    assert doc["error"]["path"] is None
    lines = r.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"sgbake: error: {command}: ")


@every_command
def test_failure_under_json_quiet_prints_the_error_object(command, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "exists.txt").write_text("")
    case = FAILING.get(command)
    if case is None:  # nothing can be wrong: it succeeds, quietly, with its summary
        r = sgbake(*command.split(), "--json", "-q", "--progress", "json")
        assert r.exit_code in (0, 1) and r.json["command"] == command and r.stderr == ""
        assert {"outputs", "timings", "warnings"} <= set(r.json)
        return
    args, exit_code, code = case
    r = sgbake(*args, "--json", "-q", "--progress", "json")
    assert r.exit_code == exit_code, r
    doc = r.json
    assert doc == {"command": command, "error": doc["error"], "exit_code": exit_code}
    assert doc["error"]["code"] == code
    # the stderr line is the error, unchanged by --json: "sgbake: error: [path: ]message"
    (line,) = r.stderr.splitlines()
    assert line.startswith("sgbake: error: ") and doc["error"]["message"] in line
    if doc["error"]["path"] is not None:
        assert doc["error"]["path"] in line and "missing" in doc["error"]["path"]
    # without --json: the same line, nothing on stdout
    plain = sgbake(*args, "-q")
    assert plain.exit_code == exit_code and plain.stdout == "" and plain.stderr.splitlines() == [line]


@every_command
def test_verbose_and_long_quiet_keep_the_outcome(command, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "exists.txt").write_text("")
    case = FAILING.get(command) or (command.split() + ["--json"], None, None)
    args, exit_code, _ = case
    loud = sgbake(*args, "-v", "--verbose")
    quiet = sgbake(*args, "--quiet")
    assert loud.exit_code == quiet.exit_code
    if exit_code is not None:
        assert loud.exit_code == exit_code
        assert loud.stderr.splitlines()[-1] == quiet.stderr.splitlines()[-1]  # the error line
    assert len(loud.stderr) >= len(quiet.stderr)


# -- the WxH parser ----------------------------------------------------------------------------

@settings(max_examples=200, deadline=None)
@given(st.integers(1, 16384), st.integers(1, 16384), st.sampled_from(["x", "X"]))
def test_parse_size_round_trips(w, h, sep):
    assert parse_size(f"{w}{sep}{h}") == (w, h)
    assert parse_size(f" {w} ") == (w, w)
    assert parse_size(str(w), square=True) == w and parse_size(f"{w}x{w}", square=True) == w


@pytest.mark.parametrize("text, fragment", [
    ("abc", "must look like 256x256"), ("64x", "must look like"), ("1x2x3", "must look like"),
    ("0x4", "between 1 and 16384"), ("4x99999", "between 1 and 16384"), ("-4x4", "between 1 and 16384"),
    ("4.5x4", "must look like"),
])
def test_parse_size_rejects_with_the_flag(text, fragment):
    with pytest.raises(UsageError, match=fragment) as err:
        parse_size(text, "--size")
    assert err.value.message.startswith("--size ") and repr(text) in err.value.message
    with pytest.raises(UsageError, match="must be square"):
        parse_size("32x16", "--ssdf-resolution", square=True)


@click.command()
@size_option("--size", (64, 32), "Image size.")
@size_option("--tile", 16, "Tile side.", square=True)
@threads_option()
@click.option("--no-cache", is_flag=True)
@deprecated_alias("--force", "--no-cache", "no_cache")
@command_options
def _probe(run, size, tile, threads, no_cache):
    run.record(size=size, tile=tile, threads=threads, no_cache=no_cache)


def _probe_run(*args):
    import json

    r = CliRunner().invoke(_probe, [*args, "--json"])
    return r, (json.loads(r.stdout) if r.exit_code == 0 else None)


def test_shared_option_types_in_a_command():
    r, doc = _probe_run()
    assert (doc["size"], doc["tile"], doc["threads"], doc["no_cache"]) == ([64, 32], 16, None, False)
    r, doc = _probe_run("--size", "300x200", "--tile", "8x8", "-j", "3")
    assert (doc["size"], doc["tile"], doc["threads"]) == ([300, 200], 8, 3)
    r, _ = _probe_run("--size", "300by200")
    assert r.exit_code == 2 and "'--size'" in r.stderr and "must look like 256x256" in r.stderr
    r, _ = _probe_run("--threads", "0")
    assert r.exit_code == 2 and "--threads" in r.stderr
    r, _ = _probe_run("--tile", "8x4")
    assert r.exit_code == 2 and "square" in r.stderr


def test_deprecated_alias_sets_the_new_option_and_warns():
    r, doc = _probe_run("--force")
    assert doc["no_cache"] is True
    assert "sgbake: warning: --force is deprecated; use --no-cache" in r.stderr
    assert doc["warnings"] == [{"source": "sgbake", "message": "--force is deprecated; use --no-cache"}]
    r, doc = _probe_run("--no-cache")
    assert doc["no_cache"] is True and doc["warnings"] == [] and "deprecated" not in r.stderr
    assert "--force" not in CliRunner().invoke(_probe, ["--help"]).stdout  # hidden


# -- USD diagnostics ---------------------------------------------------------------------------

BROKEN_SUBLAYER = '#usda 1.0\n(\n    subLayers = [@./missing_sublayer.usda@]\n)\ndef Xform "World" {}\n'


def test_usd_warnings_are_sgbake_warnings_not_raw_stderr(tmp_path):
    layer = tmp_path / "scene.usda"
    layer.write_text(BROKEN_SUBLAYER)
    # a real process: USD writes its warnings to file descriptor 2, past Python's sys.stderr
    out = subprocess.run([sys.executable, "-m", "sgbake", "validate", str(layer), "--no-stale"],
                         capture_output=True, text=True)
    assert out.returncode == 1  # not a baked layer
    assert "Warning: in" not in out.stderr and "_ReportErrors" not in out.stderr
    (count,) = [x for x in out.stderr.splitlines() if x.startswith("sgbake: warning: USD reported")]
    loud = subprocess.run([sys.executable, "-m", "sgbake", "validate", str(layer), "--no-stale", "-v"],
                          capture_output=True, text=True)
    lines = [x for x in loud.stderr.splitlines() if x.startswith("sgbake: warning: usd: ")]
    assert count == f"sgbake: warning: USD reported {len(lines)} warning(s); -v shows them"
    assert any("Could not load sublayer" in x and "missing_sublayer.usda" in x for x in lines)
    assert len(set(lines)) == len(lines)  # each message once, though validate opens the stage twice
    assert "Warning: in" not in loud.stderr


def test_usd_warnings_in_the_json_summary(tmp_path):
    layer = tmp_path / "scene.usda"
    layer.write_text(BROKEN_SUBLAYER)
    r = sgbake("validate", layer, "--no-stale", "--json", "-q")
    warnings = r.json["warnings"]
    assert warnings and all(w["source"] == "usd" for w in warnings)
    assert any(w["message"].startswith("Could not load sublayer @") for w in warnings)
    assert all("<0x" not in w["message"] for w in warnings)  # the stage's address is dropped
    assert r.stderr == ""  # -q: not even the count


def test_group_level_quiet_and_verbose(tmp_path):
    # `sgbake -q CMD` and `sgbake -v CMD` mean what the command's own -q / -v mean
    layer = tmp_path / "scene.usda"
    layer.write_text(BROKEN_SUBLAYER)
    quiet = sgbake("-q", "validate", layer, "--no-stale")
    assert quiet.exit_code == 1 and quiet.stderr == ""
    loud = sgbake("-v", "validate", layer, "--no-stale")
    assert "[validate] validate ..." in loud.stderr and "sgbake: warning: usd: Could not load sublayer" in loud.stderr
    both = sgbake("--verbose", "--quiet", "validate", layer, "--no-stale")
    assert both.stderr == ""  # quiet wins


def test_a_bare_group_prints_its_help():
    r = sgbake("glsl")
    assert r.exit_code == 2 and r.stderr.startswith("Usage: sgbake glsl") and "bundle" in r.stderr
