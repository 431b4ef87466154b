"""``sgbake brdf`` end to end: a real EXR, the JSON summary, one-line errors with exit codes."""

from __future__ import annotations

import json

import numpy as np
from click.testing import CliRunner

from sgbake.brdf import load_lut
from sgbake.cli import cli


def test_brdf_writes_lut_and_json(tmp_path):
    out = tmp_path / "ggx.exr"
    res = CliRunner().invoke(cli, ["brdf", "--model", "ggx", "--lobes", "1", "--resolution", "4x3",
                                   "-o", str(out), "--json", "-q"], prog_name="sgbake")
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout.strip().splitlines()[-1])
    assert summary["command"] == "brdf" and summary["outputs"] == [str(out)]
    assert summary["lobes"] == 1 and summary["resolution"] == [4, 3]
    assert "fit" in summary["timings"]
    lut = load_lut(out)
    assert lut.data.shape == (3, 4, 1, 4) and np.isfinite(lut.data).all()
    # no overwrite without --overwrite
    again = CliRunner().invoke(cli, ["brdf", "--lobes", "1", "--resolution", "4x3", "-o", str(out)])
    assert again.exit_code == 2 and "--overwrite" in again.stderr


def _err(args):
    res = CliRunner().invoke(cli, ["brdf", *args], prog_name="sgbake")
    return res.exit_code, res.stderr.strip()


def test_bad_parameters_are_one_line_errors(tmp_path):
    out = str(tmp_path / "x.exr")
    code, msg = _err(["--lobes", "7", "-o", out])
    assert code == 2 and "lobes must be in [1, 6], got 7" in msg and "\n" not in msg
    code, msg = _err(["--lobes", "0", "-o", out])
    assert code == 2 and "lobes must be in" in msg
    code, msg = _err(["--resolution", "abc", "-o", out])
    assert code == 2 and "--resolution" in msg and "\n" not in msg


def test_malformed_merl_is_exit_1(tmp_path):
    bad = tmp_path / "bad.binary"
    bad.write_bytes(b"\x01\x02\x03")
    code, msg = _err(["--model", "merl", "--merl", str(bad), "-o", str(tmp_path / "m.exr")])
    assert code == 1 and str(bad) in msg and "\n" not in msg
    assert not (tmp_path / "m.exr").exists()
