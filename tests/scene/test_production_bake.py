"""The production scene of issue #26 end to end: it bakes (``sgbake bake``), validates
(``sgbake validate``) and renders; the GL preview agrees with the Monte Carlo reference.

Which prim each pixel shows comes from Embree rays through the pixel centres against the scene's
meshes (as read: instances, the roof), independent of both renderers. Checks, against the
reference (``sgbake render --reference``, two seeds, so the Monte Carlo noise is measured and
removed from the error as tests/render/test_tiers.py does):

- on the pixels inside each prim's silhouette (material edges left out, where two renderers'
  pixel footprints differ, as benchmarks/render.py does) the GL preview is within 5 % of the
  reference (measured 3.0 %, noise 3.2 %; the floor 2.9 %, the roof 1.2 %, the catmullClark box
  3.7 %);
- every instance (two instance proxies, three PointInstancer instances) and the roof (a
  ``UsdGeom.Cube``) is drawn where it stands: the pixels where rays meet it have its material's
  colour in the preview;
- they cast shadows: the floor under the roof is darker than the open floor by the factor the
  reference gives, within 5 % (measured 0.358 against 0.371); the floor around each instance is
  darker than the open floor in the preview, by the reference's factor within 5 % (measured
  0.3-4.0 % apart);
- ``--dry-run`` and ``validate`` list the BasisCurves prim and the guide mesh with their reasons,
  and the catmullClark mesh as baked as its cage.

The instances' own pixels are further off: 3.6-8.4 % (noise-corrected) on 4-66 pixels each,
3-5 % brighter in the preview than in the reference; they are bounded at 12 % here so that this
cannot grow unseen. (They were 8.8-14.7 % while the probe volume's bottom layer, on the floor,
read the floor as open, and while the PointInstancer's instances found no manifest entry and so
drew without the volume: tests/visibility/test_bake.py, docs/engine-output.md.)
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from .production_scene import OPEN_FLOOR, ROOF_CENTRE, SCATTER_ANGLES, write_production_scene

SIZE = (160, 120)
#: Small bake settings (13-25 s on 2 busy cores): 64-texel lightmaps, 16^2 ray maps, 8 lobes.
BAKE = ["--ssdf-resolution", "16", "--base-size", "16", "--lightmap-size", "64", "--lobes", "8"]
SPP = 64
PROPS = ["/World/Props/InstA/Geo/Box", "/World/Props/InstB/Geo/Box"]
PEBBLES = [f"/World/Scatter/instance_{i}/Pebble" for i in range(3)]


def _sgbake(*args):
    from sgbake.cli import cli

    result = CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)
    assert result.exit_code == 0, (result.stdout, result.stderr)
    return result


def _primary_hits(scene_path, size=SIZE):
    """``(prim path per mesh index, mesh index per pixel (H, W), -1 for none, hit points (H, W, 3),
    interior (H, W): the pixel and its 8 neighbours show the same mesh)``."""
    from scipy.ndimage import maximum_filter, minimum_filter

    from sgbake.render.camera import Camera
    from sgbake.render.reference import Materials, TriangleScene, intersect
    from sgbake.scene.read import read_scene

    scene = read_scene(scene_path)
    meshes = [(m.mesh.positions, m.mesh.normals, m.mesh.faces, i) for i, m in enumerate(scene.meshes)]
    k = len(meshes)
    tris = TriangleScene.from_meshes(meshes, Materials([np.ones(3)] * k, [np.zeros(3)] * k, [0.5] * k))
    info = scene.camera
    origins, directions = Camera.from_matrix(info.to_world, info.fov_y, info.near, info.far).rays(*size)
    hits = intersect(tris, origins.reshape(-1, 3), directions.reshape(-1, 3))
    index = np.full(size[0] * size[1], -1, np.int64)
    index[hits.mask] = hits.material
    points = np.full((size[0] * size[1], 3), np.nan)
    points[hits.mask] = hits.points
    index = index.reshape(size[1], size[0])
    interior = (minimum_filter(index, 3) == index) & (maximum_filter(index, 3) == index)
    return [m.path for m in scene.meshes], index, points.reshape(size[1], size[0], 3), interior


@pytest.fixture(scope="module")
def production_bake(tmp_path_factory, needs_lighting, gl):
    from sgbake.io.images import read_image

    root = tmp_path_factory.mktemp("production-bake")
    scene = write_production_scene(root / "scene", floor_divisions=16, map_width=64)
    dry = _sgbake("bake", scene, "-o", root / "baked", "--dry-run", *BAKE)
    dry_json = json.loads(_sgbake("bake", scene, "-o", root / "baked", "--dry-run", "--json", *BAKE).stdout)
    _sgbake("bake", scene, "-o", root / "baked", *BAKE, "-q")
    layer = root / "baked" / "scene.sgbake.usda"
    images = {}
    for name, extra in (("gl", []), ("ref0", ["--reference", "--spp", SPP, "--seed", 0]),
                        ("ref1", ["--reference", "--spp", SPP, "--seed", 1])):
        out = root / f"{name}.exr"
        _sgbake("render", layer, "-o", out, "--size", f"{SIZE[0]}x{SIZE[1]}", *extra, "-q")
        images[name] = np.asarray(read_image(out, channels=3)[0], np.float64)
    images["reference"] = 0.5 * (images["ref0"] + images["ref1"])
    paths, index, points, interior = _primary_hits(scene)
    return {"scene": scene, "layer": layer, "dry": dry.stdout, "dry_json": dry_json, "images": images,
            "paths": paths, "index": index, "points": points, "interior": interior}


def _error(images, mask):
    """Noise-corrected relative RMSE of the preview against the reference over ``mask``, and the
    Monte Carlo noise (two seeds' difference over sqrt 2)."""
    from sgbake.render.metrics import relative_rmse

    noise = relative_rmse(images["ref1"], images["ref0"], mask) / np.sqrt(2)
    err = relative_rmse(images["gl"], images["ref0"], mask)
    return float(np.sqrt(max(0.0, err * err - noise * noise))), noise


def _floor_near(bake, lo, hi, margin=(0.02, 0.15)):
    """Interior floor pixels whose hit point lies outside the box ``lo..hi`` (x, z) by between
    ``margin`` metres."""
    floor = bake["paths"].index("/World/Geometry/Floor")
    p = bake["points"]
    dx = np.maximum(np.maximum(lo[0] - p[..., 0], p[..., 0] - hi[0]), 0.0)
    dz = np.maximum(np.maximum(lo[1] - p[..., 2], p[..., 2] - hi[1]), 0.0)
    d = np.hypot(dx, dz)
    return (bake["index"] == floor) & bake["interior"] & (d > margin[0]) & (d < margin[1])


def test_dry_run_lists_what_is_not_drawn(production_bake):
    text = production_bake["dry"]
    assert "not drawn: /World/Hair: unsupported type BasisCurves" in text
    assert "not drawn: /World/Guide: purpose guide" in text
    assert "cage     : /World/Smooth: subdivisionScheme catmullClark (authored)" in text
    data = production_bake["dry_json"]
    reasons = {d["prim"]: d["reason"] for d in data["not_drawn"]}
    assert reasons["/World/Hair"].startswith("unsupported type BasisCurves")
    assert reasons["/World/Guide"].startswith("purpose guide")
    assert [d["prim"] for d in data["subdivision"]] == ["/World/Smooth"]


def test_validate_passes_and_lists_what_is_not_drawn(production_bake):
    text = _sgbake("validate", production_bake["layer"]).stdout
    assert "valid (" in text and "instances 5" in text
    assert "not drawn: /World/Hair: unsupported type BasisCurves" in text
    assert "not drawn: /World/Guide: purpose guide" in text
    data = json.loads(_sgbake("validate", production_bake["layer"], "--json").stdout)
    assert data["valid"] is True
    assert {d["prim"] for d in data["not_drawn"]} >= {"/World/Hair", "/World/Guide"}


def test_preview_matches_the_reference(production_bake):
    images, index, interior = production_bake["images"], production_bake["index"], production_bake["interior"]
    err, noise = _error(images, interior & (index >= 0))
    assert err <= 0.05, f"GL preview against the reference: {err:.4f} (Monte Carlo noise {noise:.4f})"
    for i, path in enumerate(production_bake["paths"]):
        mask = interior & (index == i)
        err, noise = _error(images, mask)
        bound = 0.12 if path in PROPS + PEBBLES else 0.05
        assert err <= bound, f"{path}: {err:.4f} on {int(mask.sum())} pixels (noise {noise:.4f})"


def test_every_instance_reads_the_scene_volume(production_bake):
    """Each instance proxy and each PointInstancer instance (which is no prim: it reads its
    prototype's manifest entry) is drawn with the static scene's probe volume."""
    from sgbake.render.scene_input import load_inputs, preview_visibility
    from sgbake.scene.read import read_scene

    paths = [m.path for m in read_scene(production_bake["layer"]).meshes]
    vis = dict(zip(paths, preview_visibility(load_inputs(production_bake["layer"]))))
    for path in PROPS + PEBBLES:
        assert vis[path] is not None and vis[path].scene is not None, path


def test_the_viewer_keys_each_instance_to_its_manifest_entry(production_bake):
    """The viewer's meshes name the manifest entry the page looks up (a PointInstancer instance:
    its prototype prim's) and turn a local-space SSDF's directions into the prim's frame: the
    rotation of the instance's transform (the pebbles are turned about +Y), identity for the
    world-space floor."""
    import json

    from sgbake.scene.read import read_scene
    from sgbake.usd.layer import open_stage
    from sgbake.view.geometry import view_meshes

    layer = production_bake["layer"]
    manifest = json.loads(layer.with_name("scene.sgbake.json").read_text())
    keys = {m["prim"] for m in manifest["meshes"]}
    stage = open_stage(layer)
    scene = read_scene(layer, stage=stage)
    meshes = {m.path: m for m in view_meshes(scene, stage, manifest)}
    for path, degrees in zip(PEBBLES, SCATTER_ANGLES):
        assert meshes[path].prim == "/World/Scatter/Prototypes/Pebble" and meshes[path].prim in keys
        a = np.radians(degrees)  # the instance's orientation: a turn about +Y
        turn = np.array([[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0, np.cos(a)]])
        np.testing.assert_allclose(meshes[path].frame, turn.T, atol=1e-3)
    for path in PROPS + ["/World/Geometry/Floor"]:
        assert meshes[path].prim == path and path in keys
    np.testing.assert_array_equal(meshes["/World/Geometry/Floor"].frame, np.eye(3))


def test_every_instance_and_the_roof_is_drawn_where_it_stands(production_bake):
    gl, index, interior = production_bake["images"]["gl"], production_bake["index"], production_bake["interior"]
    for path in PROPS + PEBBLES + ["/World/Roof"]:
        mask = index == production_bake["paths"].index(path)
        assert mask.sum() >= 4, path  # the camera sees it
        r, g, b = gl[mask].mean(axis=0)
        if path in PROPS:  # red (0.7, 0.15, 0.1)
            assert r > 2.5 * max(g, b), (path, (r, g, b))
        elif path in PEBBLES:  # blue (0.1, 0.2, 0.7)
            assert b > 2.0 * max(r, g), (path, (r, g, b))
        else:  # the grey roof, lit from above: brighter than the floor it shades
            floor = gl[interior & (index == production_bake["paths"].index("/World/Geometry/Floor"))]
            assert min(r, g, b) > 0.1 and g == pytest.approx(r, rel=0.5) and b > floor.mean()


def test_the_roof_and_the_instances_cast_shadows(production_bake):
    from sgbake.scene.read import read_scene

    images = production_bake["images"]
    floor = (production_bake["index"] == production_bake["paths"].index("/World/Geometry/Floor")) & production_bake["interior"]
    p = production_bake["points"]
    open_floor = floor & (np.hypot(p[..., 0] - OPEN_FLOOR[0], p[..., 2] - OPEN_FLOOR[1]) < 0.4)
    under = floor & (np.abs(p[..., 0] - ROOF_CENTRE[0]) < 0.4) & (np.abs(p[..., 2] - ROOF_CENTRE[1]) < 0.4)
    assert open_floor.sum() >= 20 and under.sum() >= 20

    def ratio(image, mask):
        return float(image[mask].mean() / image[open_floor].mean())

    assert ratio(images["reference"], under) < 0.5  # the roof shades the floor under it
    assert ratio(images["gl"], under) == pytest.approx(ratio(images["reference"], under), rel=0.05)
    meshes = {m.path: m.mesh for m in read_scene(production_bake["scene"]).meshes}
    for path in PROPS + PEBBLES:
        lo, hi = meshes[path].bounds()
        ring = _floor_near(production_bake, (lo[0], lo[2]), (hi[0], hi[2]))
        assert ring.sum() >= 10, path
        ref, gl = ratio(images["reference"], ring), ratio(images["gl"], ring)
        assert ref < 0.97 and gl == pytest.approx(ref, rel=0.05), (path, gl, ref)


def test_instance_proxies_compose_their_baked_properties(production_bake, tmp_path):
    """A reader of the composed stage (plain pxr, no sgbake) finds each instance's visibility on
    the instance proxies and on the PointInstancer's prototype, the two references still share
    one USD prototype, and ``sgbake validate`` checks the values composition gives the instances:
    a class whose scene volume names a missing file is reported at each instance proxy."""
    import re
    import shutil
    from pathlib import Path

    from pxr import Usd

    from sgbake.scene.validate import validate

    stage = Usd.Stage.Open(str(production_bake["layer"]))
    roots = [stage.GetPrimAtPath(p) for p in ("/World/Props/InstA", "/World/Props/InstB")]
    assert all(r.IsInstance() for r in roots) and roots[0].GetPrototype() == roots[1].GetPrototype()
    for path in PROPS + ["/World/Scatter/Prototypes/Pebble"]:
        prim = stage.GetPrimAtPath(path)
        assert prim.IsInstanceProxy() == (path in PROPS), path
        assert "SgbakeVisibilityAPI" in prim.GetAppliedSchemas(), path
        assert prim.GetAttribute("sgbake:visibility:space").Get() == "local", path
        scene_file = prim.GetAttribute("sgbake:visibility:sceneFile").Get()
        assert scene_file.resolvedPath and Path(scene_file.resolvedPath).is_file(), path
    assert "/_sgbake_prototypes" not in {str(p.GetPath()) for p in stage.Traverse()}  # a class: not drawn

    copy = tmp_path / "baked"  # the folder and the scene it sublayers (../scene/scene.usda)
    shutil.copytree(production_bake["layer"].parent, copy)
    shutil.copytree(production_bake["scene"].parent, tmp_path / production_bake["scene"].parent.name)
    layer = copy / production_bake["layer"].name
    text = layer.read_text()
    start = text.index('class "_sgbake_prototypes"')
    block = re.sub(r"ssdf-scene-volume-[0-9a-f]+/", "ssdf-gone/", text[start:])
    layer.write_text(text[:start] + block)
    report = validate(layer, usd=False, stale=False)
    where = {p.where for p in report.problems if p.code == "asset-missing"}
    assert set(PROPS) <= where, report.problems


def test_instances_whose_values_differ_share_no_class(tmp_path):
    """The class an instance root inherits carries what every instance of the prototype shares;
    two instances given different values (as when one moves) get no class and no arc, and the
    PointInstancer's prototype prim takes its instances' values only when they agree."""
    import types

    from sgbake.scene.bake import _instance_classes
    from sgbake.scene.read import read_scene

    scene = read_scene(write_production_scene(tmp_path / "scene", floor_divisions=2, map_width=16))
    plan = types.SimpleNamespace(scene=scene)
    same = {path: ("SgbakeVisibilityAPI", {"sgbake:visibility:domain": "none", "sgbake:visibility:space": "local"})
            for path in PROPS + PEBBLES}
    out = _instance_classes(plan, same)
    assert set(out.inherits) == {"/World/Props/InstA", "/World/Props/InstB"}
    assert len(set(out.inherits.values())) == 1
    assert out[next(iter(out.inherits.values())) + "/Geo/Box"] == same[PROPS[0]]
    assert out["/World/Scatter/Prototypes/Pebble"] == same[PEBBLES[0]]
    differ = dict(same)
    differ[PROPS[1]] = ("SgbakeVisibilityAPI", {"sgbake:visibility:domain": "none", "sgbake:visibility:space": "world"})
    differ[PEBBLES[2]] = differ[PROPS[1]]
    out = _instance_classes(plan, differ)
    assert not out.inherits and set(out) == set(differ)
