"""``sgbake glsl bundle`` and ``sgbake glsl path`` through the real entry point (click runner)."""

from __future__ import annotations

import json
import subprocess

import pytest
from click.testing import CliRunner

from sgbake.cli import cli
from sgbake.glsl.bundle import bundle, runtime_root


def invoke(*args):
    return CliRunner().invoke(cli, list(args), catch_exceptions=False)


def test_path_prints_the_include_root():
    res = invoke("glsl", "path")
    assert res.exit_code == 0
    assert res.output.strip() == str(runtime_root())
    res = invoke("glsl", "path", "--json")
    assert json.loads(res.output)["path"] == str(runtime_root())


@pytest.mark.parametrize("profile", ["330", "450", "es300"])
def test_bundle_default_entry(tmp_path, profile):
    out = tmp_path / "sub" / f"sgbake_{profile}.glsl"
    res = invoke("glsl", "bundle", "--profile", profile, "-o", str(out), "--json")
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert summary["outputs"] == [str(out)]
    assert set(summary["timings"]) >= {"bundle", "write", "total"}
    assert summary["profile"] == profile and "sgbake/sg.glsl" in summary["files"]
    # byte-identical to the library's bundle of the aggregator
    assert out.read_text() == bundle("sgbake.glsl", profile)


def test_bundle_entries_and_defines(tmp_path):
    mine = tmp_path / "mine.glsl"
    mine.write_text('#include "sgbake/sphere.glsl"\nfloat mine() { return 1.0; }\n')
    out = tmp_path / "b.glsl"
    res = invoke("glsl", "bundle", "-o", str(out), "-D", "SGBAKE_FOO=2", "-D", "SGBAKE_BAR",
                 str(mine))
    assert res.exit_code == 0, res.output
    text = out.read_text()
    assert "#define SGBAKE_FOO 2" in text and "#define SGBAKE_BAR" in text
    assert "sgOctahedralToDirection" in text and "float mine()" in text
    assert "struct SG {" not in text  # only what was asked for


def test_bundle_refuses_to_overwrite(tmp_path):
    out = tmp_path / "b.glsl"
    out.write_text("keep")
    res = invoke("glsl", "bundle", "-o", str(out))
    assert res.exit_code == 2 and "--overwrite" in res.output
    assert out.read_text() == "keep"
    assert invoke("glsl", "bundle", "-o", str(out), "--overwrite").exit_code == 0
    assert out.read_text().startswith("#version 450 core")


def test_bundle_bad_entry_and_profile(tmp_path):
    out = tmp_path / "b.glsl"
    res = invoke("glsl", "bundle", "-o", str(out), "missing/entry.glsl")
    assert res.exit_code == 1
    assert "entry.glsl" in res.output and "not found" in res.output
    assert "Traceback" not in res.output
    assert not out.exists()  # nothing partial left behind
    res = invoke("glsl", "bundle", "--profile", "460", "-o", str(out))
    assert res.exit_code == 2


def test_bundle_cycle_exit_1(tmp_path):
    a, b = tmp_path / "a.glsl", tmp_path / "b.glsl"
    a.write_text(f'#include "{b}"\n')
    b.write_text(f'#include "{a}"\n')
    res = invoke("glsl", "bundle", "-o", str(tmp_path / "o.glsl"), str(a))
    assert res.exit_code == 1 and "cycle" in res.output


@pytest.mark.glslang
def test_cli_bundle_compiles(glslang, tmp_path):
    out = tmp_path / "es.glsl"
    assert invoke("glsl", "bundle", "--profile", "es300", "-o", str(out)).exit_code == 0
    frag = tmp_path / "es.frag"
    frag.write_text(out.read_text() + "\nout vec4 c;\nvoid main() { c = vec4(sgErf(0.5)); }\n")
    proc = subprocess.run([glslang, "-S", "frag", str(frag)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout
