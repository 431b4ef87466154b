"""``sgbake ssdf`` end to end: real files in, EXR + NPZ (+ USD layer) out, exit codes and messages."""

from __future__ import annotations

import json

import numpy as np
from click.testing import CliRunner

from sgbake.cli import cli
from sgbake.io.meshes import write_mesh
from sgbake.visibility import load
from sgbake.scene.procedural import icosphere, plane_with_box


def _run(args):
    return CliRunner().invoke(cli, args, catch_exceptions=False, prog_name="sgbake")


def test_ply_and_obj_vertex_domain_json(tmp_path):
    ground, block = plane_with_box(6)
    g = write_mesh(ground, tmp_path / "ground.ply")
    b = write_mesh(block, tmp_path / "block.obj")
    out = tmp_path / "out"
    r = _run(["ssdf", str(g), str(b), "--resolution", "16", "-o", str(out), "--json", "-q"])
    assert r.exit_code == 0, r.output
    summary = json.loads(r.stdout)
    assert summary["command"] == "ssdf" and len(summary["results"]) == 2
    assert {x["domain"] for x in summary["results"]} == {"vertex"}
    # every bake reports a spot check against ray-traced references (64 lobes, 1024 rays each:
    # integration noise about 0.005, model error about 0.02 on this scene)
    assert all(0 <= x["errors"]["spot_mean"] < 0.05 for x in summary["results"])
    assert all(p.startswith(str(out)) for p in summary["outputs"]) and len(summary["outputs"]) == 4
    asset = load(out / "ground.ssdf.exr")
    assert asset.sample_count == ground.vertex_count
    # the block's OBJ has flat-face vertices; the report says how many merged for tracing
    assert summary["results"][1]["report"]["merged_vertices"] > 0
    # no overwrite without --overwrite
    r = _run(["ssdf", str(g), "-o", str(out), "-q"])
    assert r.exit_code == 2 and "--overwrite" in r.stderr


def test_lonely_sphere_is_domain_none_without_file(tmp_path):
    s = write_mesh(icosphere(2), tmp_path / "ball.ply")
    r = _run(["ssdf", str(s), "-o", str(tmp_path / "o"), "--json", "-q"])
    assert r.exit_code == 0
    res = json.loads(r.stdout)["results"][0]
    assert res["domain"] == "none" and res["path"] is None
    assert not (tmp_path / "o" / "ball.ssdf.exr").exists()


def test_errors_exit_codes(tmp_path):
    s = write_mesh(icosphere(1), tmp_path / "ball.ply")
    r = _run(["ssdf", str(s), "-o", str(tmp_path / "o"), "--resolution", "1000"])
    assert r.exit_code == 2 and "resolution" in r.stderr and r.stderr.count("\n") == 1
    r = _run(["ssdf", str(tmp_path / "missing.ply"), "-o", str(tmp_path / "o")])
    assert r.exit_code == 1 and "missing.ply" in r.stderr and "not found" in r.stderr
    bad = tmp_path / "bad.ply"
    bad.write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                   "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
                   "0 0 0\n1 0 0\n0 1 0\n3 0 1 9\n")
    r = _run(["ssdf", str(bad), "-o", str(tmp_path / "o")])
    assert r.exit_code == 1 and "bad.ply" in r.stderr
    r = _run(["ssdf", str(s), "-o", str(tmp_path / "o"), "--target", "nope"])
    assert r.exit_code == 2 and "nope" in r.stderr


def test_usd_input_gets_visibility_api(tmp_path):
    import sgbake.usd  # noqa: F401
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.CreateNew(str(tmp_path / "scene.usda"))
    for name, mesh in zip(("Ground", "Block"), plane_with_box(6)):
        m = UsdGeom.Mesh.Define(stage, f"/World/{name}")
        m.CreatePointsAttr(mesh.positions.tolist())
        m.CreateFaceVertexCountsAttr([3] * mesh.face_count)
        m.CreateFaceVertexIndicesAttr(mesh.faces.reshape(-1).tolist())
    ball = UsdGeom.Mesh.Define(stage, "/World/Far")
    sph = icosphere(1, 0.5, (50.0, 50.0, 50.0))
    ball.CreatePointsAttr(sph.positions.tolist())
    ball.CreateFaceVertexCountsAttr([3] * sph.face_count)
    ball.CreateFaceVertexIndicesAttr(sph.faces.reshape(-1).tolist())
    stage.Save()
    out = tmp_path / "out"
    r = _run(["ssdf", str(tmp_path / "scene.usda"), "-r", "16", "-o", str(out), "--json", "-q"])
    assert r.exit_code == 0, r.output
    layer = out / "scene.ssdf.usda"
    assert layer.exists()
    baked = Usd.Stage.Open(str(layer))
    ground = baked.GetPrimAtPath("/World/Ground")
    assert "SgbakeVisibilityAPI" in ground.GetAppliedSchemas()
    assert ground.GetAttribute("sgbake:visibility:domain").Get() == "vertex"
    asset_path = ground.GetAttribute("sgbake:visibility:file").Get().resolvedPath
    asset = load(asset_path)
    assert asset.sample_count == 49
    np.testing.assert_allclose(asset.positions, plane_with_box(6)[0].positions, atol=1e-6)
    far = baked.GetPrimAtPath("/World/Far")
    assert far.GetAttribute("sgbake:visibility:domain").Get() == "none"


def test_volume_and_texel_domains_from_the_cli(tmp_path):
    ground, block = plane_with_box(4)
    g = write_mesh(ground, tmp_path / "ground.ply")
    b = write_mesh(block, tmp_path / "block.ply")
    r = _run(["ssdf", str(g), str(b), "--domain", "volume", "--dims", "3", "3", "3", "-r", "8",
              "-o", str(tmp_path / "v"), "--json", "-q"])
    assert r.exit_code == 0, r.output
    res = json.loads(r.stdout)["results"]
    assert len(res) == 1 and res[0]["domain"] == "volume" and res[0]["counts"]["samples"] == 27
    asset = load(res[0]["path"])
    assert asset.extras["dims"].tolist() == [3, 3, 3]
    r = _run(["ssdf", str(g), str(b), "--domain", "texel", "--target", "ground", "--lightmap-size", "8",
              "-r", "8", "-o", str(tmp_path / "t"), "--json", "-q"])
    assert r.exit_code == 0, r.output
    res = json.loads(r.stdout)["results"]
    assert res[0]["domain"] == "texel" and res[0]["counts"]["samples"] == 64
