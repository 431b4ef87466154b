"""``sgbake spheres``: the layer read back with pxr, the JSON report, and bad inputs that leave
nothing behind."""

import json
from pathlib import Path

import numpy as np
import pytest
from sgbake.io.meshes import write_mesh
from sgbake.scene.procedural import plane, torus

from .conftest import sgbake

FAST = ["--samples", "4000", "--fit-rays", "2000", "--iterations", "15", "--threads", "2"]


@pytest.fixture(scope="module")
def mesh_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("meshes")
    write_mesh(torus(rings=24, sides=12), d / "ring.ply")
    write_mesh(torus(major=0.8, minor=0.3, rings=24, sides=12), d / "small ring.obj")
    return d


def test_layer_read_back(mesh_files, tmp_path):
    from pxr import Sdf, Usd

    out = tmp_path / "out" / "occluders.usda"
    r = sgbake("spheres", mesh_files / "ring.ply", mesh_files / "small ring.obj", "-o", out, "--count", 8,
                "--json", "-q", *FAST)
    assert r.exit_code == 0, r
    summary = json.loads(r.stdout)
    assert summary["outputs"] == [str(out)]
    assert [m["mesh"] for m in summary["meshes"]] == [str(mesh_files / "ring.ply"), str(mesh_files / "small ring.obj")]
    for m in summary["meshes"]:
        for key in ("volume_outside", "volume_uncovered", "hausdorff_mesh_to_spheres",
                    "hausdorff_spheres_to_mesh", "visibility_error_mean", "visibility_error_p95",
                    "fit_seconds"):
            assert np.isfinite(m[key]), key
    stage = Usd.Stage.Open(str(out))
    assert stage.GetDefaultPrim().GetPath() == Sdf.Path("/Occluders")
    prims = stage.GetPrimAtPath("/Occluders").GetChildren()
    assert [p.GetName() for p in prims] == ["ring", "small_ring"]
    for prim, rep in zip(prims, summary["meshes"]):
        assert prim.GetTypeName() == "Xform"
        assert "SgbakeOccluderAPI" in prim.GetPrimTypeInfo().GetAppliedAPISchemas()
        spheres = np.asarray(prim.GetAttribute("sgbake:occluder:spheres").Get())
        assert spheres.shape == (8, 4) and np.all(spheres[:, 3] > 0)
        assert prim.GetAttribute("sgbake:occluder:count").Get() == 8
        assert prim.GetAttribute("sgbake:occluder:method").Get() == "optimized"
        assert prim.GetAttribute("sgbake:occluder:fitError").Get() == pytest.approx(
            rep["visibility_error_mean"], rel=1e-6)
        assert prim.GetAttribute("sgbake:occluder:fitErrorP95").Get() == pytest.approx(
            rep["visibility_error_p95"], rel=1e-6)
        source = prim.GetAttribute("sgbake:occluder:source").Get()
        assert (out.parent / source.path).resolve() == Path(rep["mesh"]).resolve()
    assert r.stderr == ""
    # an existing output is kept unless --overwrite
    r = sgbake("spheres", mesh_files / "ring.ply", "-o", out, "--count", 4, *FAST)
    assert r.exit_code == 2 and "--overwrite" in r.stderr


def _write_ply(path, vertices, faces=()):
    lines = ["ply", "format ascii 1.0", f"element vertex {len(vertices)}", "property float x",
             "property float y", "property float z", f"element face {len(faces)}",
             "property list uchar int vertex_indices", "end_header"]
    lines += [" ".join(str(c) for c in v) for v in vertices]
    lines += [f"3 {a} {b} {c}" for a, b, c in faces]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("case", ["plane", "points", "nan", "count0", "count_huge", "missing"])
def test_bad_input_is_one_line_and_writes_nothing(mesh_files, tmp_path, case):
    out = tmp_path / "o.usda"
    good = mesh_files / "ring.ply"
    count = 4
    if case == "plane":
        bad = tmp_path / "plane.ply"
        write_mesh(plane(2.0, 4), bad)
    elif case == "points":
        bad = _write_ply(tmp_path / "cloud.ply", np.random.default_rng(0).random((20, 3)).tolist())
    elif case == "nan":
        bad = _write_ply(tmp_path / "nan.ply", [[0, 0, 0], [1, 0, 0], [0, 1, 0], ["nan", 0, 1]],
                         [(0, 1, 2), (0, 2, 3), (0, 3, 1), (1, 3, 2)])
    elif case == "missing":
        bad = tmp_path / "nope.ply"
    else:
        bad = good
        count = 0 if case == "count0" else 1000000
    r = sgbake("spheres", bad, good, "-o", out, "--count", count, *FAST)
    assert r.exit_code == (2 if case.startswith("count") else 1), r
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("sgbake: error: ")
    if not case.startswith("count"):
        assert lines[0].startswith(f"sgbake: error: {bad}: ")
    else:
        assert "--count" in lines[0]
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir() if p.suffix == ".usda" or ".tmp" in p.name] == []
