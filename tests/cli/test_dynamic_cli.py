"""Dynamic meshes on the command line: ``scene --dynamic`` marks them, ``bake --dynamic`` and
``--occluder-spheres`` reach the plan (``sgbake spheres`` itself: test_spheres.py)."""

from __future__ import annotations

from .conftest import sgbake


def test_scene_dynamic_marks_the_mesh(sky, meshes, tmp_path):
    from pxr import Usd, UsdGeom

    ground, block = meshes
    out = tmp_path / "scene.usda"
    r = sgbake("scene", "--env", sky, "--mesh", ground, "--dynamic", block, "-o", out, "-q")
    assert r.exit_code == 0, r
    stage = Usd.Stage.Open(str(out))
    flags = {p.GetName(): p.GetAttribute("sgbake:dynamic").Get() for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)}
    assert flags["block"] is True and not flags["ground"]


def test_bake_dynamic_and_occluder_spheres_reach_the_plan(spheres, tmp_path):
    prim = "/World/Geometry/Sphere0"
    r = sgbake("bake", spheres, "-o", tmp_path / "out", "--dry-run", "--json", "--dynamic", prim,
               "--occluder-spheres", "8")
    assert r.exit_code == 0, r
    plan = {s["name"]: s for s in r.json["plan"]}
    occ = plan[f"occluders:{prim}"]
    assert occ["action"] == "bake" and occ["params"]["count"] == 8
    static = sgbake("bake", spheres, "-o", tmp_path / "out", "--dry-run", "--json")
    assert not any(s["name"].startswith("occluders:") and s["action"] == "bake" for s in static.json["plan"])
    bad = sgbake("bake", spheres, "-o", tmp_path / "out", "--dry-run", "--dynamic", "/World/Nothing")
    assert bad.exit_code == 2 and "--dynamic /World/Nothing" in bad.stderr


def test_spheres_method_seed_overwrite(tmp_path):
    from pxr import Usd

    from sgbake.io.meshes import write_mesh
    from sgbake.scene.procedural import torus

    ring = write_mesh(torus(rings=24, sides=12), tmp_path / "ring.ply")
    out = tmp_path / "occluders.usda"
    out.write_text("not a layer\n")
    refused = sgbake("spheres", ring, "-o", out, "--count", "4")
    assert refused.exit_code == 2 and "--overwrite" in refused.stderr and out.read_text() == "not a layer\n"
    # one fit (the slow part): the greedy method, a seed, over the existing file
    r = sgbake("spheres", ring, "-o", out, "--count", "4", "--method", "coverage", "--seed", "3", "--overwrite",
               "--samples", "4000", "--fit-rays", "2000", "--iterations", "15", "--json", "-q")
    assert r.exit_code == 0, r
    assert r.json["params"]["method"] == "coverage" and r.json["params"]["seed"] == 3
    assert r.json["meshes"][0]["method"] == "coverage"
    stage = Usd.Stage.Open(str(out))
    spheres = [p.GetAttribute("sgbake:occluder:spheres").Get() for p in stage.Traverse()
               if p.GetAttribute("sgbake:occluder:spheres")]
    assert len(spheres) == 1 and 1 <= len(spheres[0]) <= 4
