"""The CLI frame: version, help, JSON summaries, error mapping, and the README/CI contract."""

import json
import re
import subprocess
import sys

import click
import numpy as np
import pytest
from click.testing import CliRunner

from sgbake import __version__
from sgbake.cli import cli
from sgbake.cli.options import command_options
from sgbake.errors import InputError, UsageError

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def run_cli(*args):
    return CliRunner().invoke(cli, list(args), catch_exceptions=False)


def test_version_and_help():
    r = run_cli("--version")
    assert r.exit_code == 0 and __version__ in r.output
    r = run_cli("--help")
    assert r.exit_code == 0 and "doctor" in r.output


def test_unknown_command_is_usage_error():
    r = run_cli("no-such-command")
    assert r.exit_code == 2


# A throwaway command built with the shared frame, to test the mapping in one place.
@click.command()
@click.option("--fail", type=click.Choice(["none", "usage", "input", "internal"]), default="none")
@command_options
def probe(run, fail):
    with run.stage("work"):
        run.info("working")
    run.output("/tmp/x.exr")
    run.record(count=3, nan=float("nan"))
    if fail == "usage":
        raise UsageError("roughness must be in [0, 1], got 1.5")
    if fail == "input":
        raise InputError("truncated EXR", path="map.exr")
    if fail == "internal":
        raise RuntimeError("boom\nsecond line")


def test_json_summary_shape():
    r = CliRunner().invoke(probe, ["--json", "-q"])
    assert r.exit_code == 0
    data = json.loads(r.stdout)
    assert data["outputs"] == ["/tmp/x.exr"]
    assert set(data["timings"]) == {"work", "total"}
    assert data["timings"]["total"] >= data["timings"]["work"] >= 0
    assert data["count"] == 3 and data["nan"] is None  # NaN is not valid JSON: becomes null


@pytest.mark.parametrize("fail,code,text", [
    ("usage", 2, "roughness must be in [0, 1], got 1.5"),
    ("input", 1, "map.exr: truncated EXR"),
    ("internal", 1, "internal error: RuntimeError: boom second line"),
])
def test_errors_are_one_line_with_exit_code(fail, code, text):
    r = CliRunner().invoke(probe, ["--fail", fail])
    assert r.exit_code == code
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    assert lines[-1].startswith("sgbake:") and text in lines[-1]
    assert "Traceback" not in r.output + r.stderr


def test_quiet_silences_messages():
    r = CliRunner().invoke(probe, ["-q"])
    assert r.exit_code == 0 and "working" not in r.stderr
    r = CliRunner().invoke(probe, [])
    assert "working" in r.stderr


def test_console_script_runs():
    out = subprocess.run([sys.executable, "-m", "sgbake", "--version"], capture_output=True, text=True)
    assert out.returncode == 0 and __version__ in out.stdout


def test_doctor_json():
    r = CliRunner().invoke(cli, ["doctor", "--json"])
    data = json.loads(r.stdout)
    assert {"outputs", "timings", "checks", "missing"} <= set(data)
    assert data["checks"]["numpy"]["ok"]
    assert r.exit_code == (1 if data["missing"] else 0)


def test_readme_test_command_is_what_ci_runs():
    readme = (ROOT / "README.md").read_text()
    ci = (ROOT / ".ci" / "run").read_text()
    blocks = re.findall(r"```\n(.*?)\n```", readme, re.S)
    test_cmd = [b for b in blocks if "pytest" in b]
    assert len(test_cmd) == 1
    assert test_cmd[0].strip() in ci


@pytest.fixture
def read_only_dir(tmp_path):
    """A read-only tmpfs (root can write through file modes, so a mode bit would not do)."""
    target = tmp_path / "ro"
    target.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "ro,size=64k", "tmpfs", str(target)],
                             capture_output=True).returncode == 0
    if not mounted:
        pytest.skip("cannot mount a read-only tmpfs here (not root, or no mount)")
    yield target
    subprocess.run(["umount", str(target)], check=False)


def test_a_read_only_output_is_an_error_naming_it(read_only_dir, tmp_path):
    """The file system's refusal is the user's to fix: one line naming the path, exit 1, and
    --json says so with code "io" (it was an "internal error")."""
    from sgbake.io.images import write_exr

    env = tmp_path / "sky.exr"
    write_exr(env, np.full((16, 32, 3), 1.0, np.float32))
    out = read_only_dir / "light"
    r = CliRunner().invoke(cli, ["light", str(env), "-o", str(out), "--lobes", "2", "--json", "-q"])
    assert r.exit_code == 1
    line = [x for x in r.stderr.splitlines() if x.strip()][-1]
    assert line == f"sgbake: error: {out}: Read-only file system"
    assert json.loads(r.stdout)["error"] == {"code": "io", "message": "Read-only file system", "path": str(out)}
    assert not any(read_only_dir.iterdir())
